/*
 * The C API of the MPC solvers (pendulum/mpc.h): dimensions, memory layout, argument checks,
 * and the dispatch to the dense and structured back ends.
 */
#include <cmath>
#include <cstdint>
#include <cstring>

#include "mpc_internal.hpp"

const char *mpc_status_name(enum mpc_status s)
{
    switch (s) {
    case MPC_OK:
        return "ok";
    case MPC_ERR_ARGUMENT:
        return "argument";
    case MPC_ERR_SINGULAR:
        return "singular";
    case MPC_ERR_NONFINITE:
        return "nonfinite";
    }
    return "unknown";
}

const char *mpc_kernel_name(enum mpc_kernel k)
{
    switch (k) {
    case MPC_KERNEL_PORTABLE:
        return "portable";
    case MPC_KERNEL_AVX2:
        return "avx2";
    case MPC_KERNEL_AVX512:
        return "avx512";
    }
    return "unknown";
}

static bool kernel_available(enum mpc_kernel k)
{
    switch (k) {
    case MPC_KERNEL_PORTABLE:
        return true;
    case MPC_KERNEL_AVX2:
#if PENDULUM_MPC_AVX2
        return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
        return false;
#endif
    case MPC_KERNEL_AVX512:
#if PENDULUM_MPC_AVX2
        return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
               __builtin_cpu_supports("fma");
#else
        return false;
#endif
    }
    return false;
}

enum mpc_kernel mpc_kernel_of(const struct mpc *m)
{
    return m->kernel;
}

enum mpc_status mpc_set_kernel(struct mpc *m, enum mpc_kernel k)
{
    if (!m || !kernel_available(k)) {
        return MPC_ERR_ARGUMENT;
    }
    m->kernel = k;
    return MPC_OK;
}

int mpc_nx(enum mpc_case c)
{
    return c == MPC_CASE_INTEGRATOR ? MPC_NX_MAX : MPC_NX;
}

/*
 * The integer a C caller stored in an enum field. C++ may assume an enum holds only values in
 * the range of its enumerators, so an out-of-range value from C is read as the int it is.
 */
template <typename E> static int enum_value(const E *e)
{
    static_assert(sizeof(E) == sizeof(int), "C enums are ints here");
    int v;
    std::memcpy(&v, e, sizeof v);
    return v;
}

static bool dims_valid(const struct mpc_dims *d)
{
    if (!d || d->horizon < 1 || d->horizon > MPC_HORIZON_MAX) {
        return false;
    }
    const int c = enum_value(&d->mpc_case);
    const int kind = enum_value(&d->solver);
    if (c < MPC_CASE_FREE_END || c > MPC_CASE_INTEGRATOR) {
        return false;
    }
    return kind == MPC_SOLVER_DENSE || kind == MPC_SOLVER_STRUCTURED;
}

static size_t header_bytes()
{
    return (sizeof(struct mpc) + 63) & ~static_cast<size_t>(63);
}

/* Back-end buffers, then scratch for dU and dx_N when the caller does not want them. */
static size_t work_doubles(const struct mpc_dims *d)
{
    const int nx = mpc_nx(d->mpc_case);
    const size_t be = d->solver == MPC_SOLVER_DENSE ? mpc_dense_work(d->horizon, nx)
                                                    : mpc_structured_work(d->horizon, nx);
    return mpc_round8(be) + mpc_round8(d->horizon) + mpc_round8(nx);
}

size_t mpc_memsize(const struct mpc_dims *dims)
{
    if (!dims_valid(dims)) {
        return 0;
    }
    return header_bytes() + work_doubles(dims) * sizeof(double);
}

enum mpc_status mpc_create(const struct mpc_dims *dims, void *mem, struct mpc **out)
{
    if (!out) {
        return MPC_ERR_ARGUMENT;
    }
    *out = nullptr;
    /* 16 bytes is what the SSE packets of the fixed-size Eigen types need at least. */
    if (!dims_valid(dims) || !mem || reinterpret_cast<uintptr_t>(mem) % 16 != 0) {
        return MPC_ERR_ARGUMENT;
    }
    struct mpc *m = static_cast<struct mpc *>(mem);
    m->N = dims->horizon;
    m->nx = mpc_nx(dims->mpc_case);
    m->mpc_case = dims->mpc_case;
    m->solver = dims->solver;
    m->kernel = kernel_available(MPC_KERNEL_AVX512) ? MPC_KERNEL_AVX512
                : kernel_available(MPC_KERNEL_AVX2) ? MPC_KERNEL_AVX2
                                                    : MPC_KERNEL_PORTABLE;
    m->work = reinterpret_cast<double *>(static_cast<unsigned char *>(mem) + header_bytes());
    m->work_doubles = work_doubles(dims);
    for (size_t i = 0; i < m->work_doubles; i++) {
        m->work[i] = 0.0;
    }
    *out = m;
    return MPC_OK;
}

/*
 * x - x is +0 for a finite x and NaN for an infinity or a NaN, so a sum of such terms is
 * exactly zero if and only if all are finite. Eight independent sums, which the compiler keeps
 * in vector registers: the inputs are 20 N + 5 doubles a period, checked every period.
 */
static bool all_finite(const double *v, size_t n)
{
    double acc[8] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
        for (int j = 0; j < 8; j++) {
            acc[j] += v[i + j] - v[i + j];
        }
    }
    for (; i < n; i++) {
        acc[0] += v[i] - v[i];
    }
    double sum = 0.0;
    for (int j = 0; j < 8; j++) {
        sum += acc[j];
    }
    return sum == 0.0;
}

static bool inputs_finite(const double *A, const double *B, int N)
{
    return all_finite(A, 16 * static_cast<size_t>(N)) && all_finite(B, 4 * static_cast<size_t>(N));
}

enum mpc_status mpc_solve(struct mpc *m, const struct mpc_settings *s, const double *A,
                          const double *B, const double *dx0, double *khat, double *dU,
                          double *dx_N)
{
    static const double unit[MPC_NX_MAX] = {1.0, 1.0, 1.0, 1.0, 1.0};

    if (!m || !s || !A || !B || !dx0 || !khat) {
        return MPC_ERR_ARGUMENT;
    }
    const int N = m->N;
    const int nx = m->nx;
    const bool weighted = m->mpc_case >= MPC_CASE_TERMINAL_WEIGHTED;
    const bool integ = m->mpc_case == MPC_CASE_INTEGRATOR;

    /* Settings a case ignores are not checked, so a caller may leave them at zero. */
    if ((weighted && !std::isfinite(s->lambda)) || (integ && !std::isfinite(s->T))) {
        return MPC_ERR_NONFINITE;
    }
    if ((weighted && s->lambda < 0.0) || (integ && !(s->T > 0.0))) {
        return MPC_ERR_ARGUMENT;
    }
    if (s->weights) {
        if (!all_finite(s->weights, static_cast<size_t>(nx))) {
            return MPC_ERR_NONFINITE;
        }
        for (int i = 0; i < nx; i++) {
            if (s->weights[i] < 0.0) {
                return MPC_ERR_ARGUMENT;
            }
        }
    }
    /* The structured back end checks A and B in its backward pass, which reads them anyway. */
    const bool dense = m->solver == MPC_SOLVER_DENSE;
    if ((dense && !inputs_finite(A, B, N)) || !all_finite(dx0, static_cast<size_t>(nx))) {
        return MPC_ERR_NONFINITE;
    }

    struct mpc_problem p;
    p.A = A;
    p.B = B;
    p.dx0 = dx0;
    p.w = s->weights ? s->weights : unit;
    p.lambda = weighted ? s->lambda : 0.0;
    p.T = integ ? s->T : 0.0;
    p.trajectory = dU || dx_N;

    /* The scratch at the end of the work area stands in for outputs the caller leaves NULL. */
    double *scratch = m->work + m->work_doubles - mpc_round8(N) - mpc_round8(nx);
    double *u = dU ? dU : scratch;
    double *xn = dx_N ? dx_N : scratch + mpc_round8(N);

    enum mpc_status st;
    if (m->solver == MPC_SOLVER_DENSE) {
        st = mpc_dense_solve(m, &p, khat, u, xn);
    } else {
#if PENDULUM_MPC_AVX2
        switch (m->kernel) {
        case MPC_KERNEL_AVX512:
            st = mpc_structured_solve_avx512(m, &p, khat, u, xn);
            break;
        case MPC_KERNEL_AVX2:
            st = mpc_structured_solve_avx2(m, &p, khat, u, xn);
            break;
        default:
            st = mpc_structured_solve(m, &p, khat, u, xn);
            break;
        }
#else
        st = mpc_structured_solve(m, &p, khat, u, xn);
#endif
    }
    if (st != MPC_OK) {
        /* A NaN in A or B may stop the backward pass early, as a pivot that fails its test. */
        return !dense && !inputs_finite(A, B, N) ? MPC_ERR_NONFINITE : st;
    }
    if (!all_finite(khat, static_cast<size_t>(nx)) ||
        (p.trajectory && (!all_finite(u, static_cast<size_t>(N)) || !all_finite(xn, static_cast<size_t>(nx))))) {
        return MPC_ERR_NONFINITE;
    }
    return MPC_OK;
}
