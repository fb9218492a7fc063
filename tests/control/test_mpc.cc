/*
 * The MPC solvers: dense (the paper's formulas) against structured (the Riccati recursion) on
 * random stable and unstable LTV sequences and on the pendulum at the upright equilibrium, the
 * properties each case promises (terminal constraint met, case 1 optimal, Khat consistent with
 * dU, the integrator augmentation of case 4), no heap allocation inside mpc_solve(), and the
 * error statuses.
 */
#include <gtest/gtest.h>

/* The test target links only the C API; Eigen is found through its Debian path. */
#include <eigen3/Eigen/Dense>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <new>
#include <random>
#include <vector>

#include "pendulum/model.h"
#include "pendulum/mpc.h"

#include "pendulum/alloc_count.h"

namespace {

constexpr double kTol = 1e-9;

/* An LTV sequence with the 4-state layout mpc_solve() takes. */
struct ltv {
    int N;
    std::vector<double> A; /* row-major 4x4 each */
    std::vector<double> B;
};

enum class kind { stable, unstable, mixed };

/*
 * A_k = I + T Ac_k with Ac_k = S + E_k - shift I, a common random S, a per-stage variation E_k,
 * and the shift chosen so that the continuous spectrum is in the left (stable) or right
 * (unstable) half plane; B_k = T b_k.
 */
ltv random_ltv(std::mt19937 &rng, int N, kind kd, double T = 0.04)
{
    std::uniform_real_distribution<double> U(-1.0, 1.0);
    Eigen::Matrix4d S;
    for (int i = 0; i < 16; i++) {
        S(i / 4, i % 4) = 2.0 * U(rng);
    }
    const double rho = S.eigenvalues().real().maxCoeff();
    const double shift = kd == kind::stable ? rho + 1.0 : kd == kind::unstable ? rho - 2.0 : 0.0;
    Eigen::Vector4d b0;
    for (int i = 0; i < 4; i++) {
        b0(i) = 1.0 + U(rng);
    }
    ltv l;
    l.N = N;
    l.A.resize(16 * N);
    l.B.resize(4 * N);
    for (int k = 0; k < N; k++) {
        Eigen::Matrix4d Ac = S - shift * Eigen::Matrix4d::Identity();
        for (int i = 0; i < 16; i++) {
            Ac(i / 4, i % 4) += 0.3 * U(rng);
        }
        const Eigen::Matrix4d Ak = Eigen::Matrix4d::Identity() + T * Ac;
        for (int i = 0; i < 16; i++) {
            l.A[16 * k + i] = Ak(i / 4, i % 4);
        }
        for (int i = 0; i < 4; i++) {
            l.B[4 * k + i] = T * (b0(i) + 0.2 * U(rng));
        }
    }
    return l;
}

/* The daemon's balancing problem: the pendulum linearised at the upright equilibrium. */
ltv pendulum_upright(int N, double T)
{
    struct model_params p;
    model_params_default(&p);
    const double x[MODEL_NX] = {0.0, 0.0, 0.0, 0.0};
    double Ac[16], Bc[4];
    model_jacobians(&p, x, 0.0, Ac, Bc, nullptr);
    ltv l;
    l.N = N;
    l.A.resize(16 * N);
    l.B.resize(4 * N);
    for (int k = 0; k < N; k++) {
        for (int i = 0; i < 16; i++) {
            l.A[16 * k + i] = (i % 5 == 0 ? 1.0 : 0.0) + T * Ac[i];
        }
        for (int i = 0; i < 4; i++) {
            l.B[4 * k + i] = T * Bc[i];
        }
    }
    return l;
}

/* The pendulum along a swinging trajectory (simulated under a sinusoidal force): truly LTV. */
ltv pendulum_swinging(int N, double T, double phase)
{
    struct model_params p;
    model_params_default(&p);
    double x[MODEL_NX] = {0.1, 2.5, 0.0, 1.0};
    ltv l;
    l.N = N;
    l.A.resize(16 * N);
    l.B.resize(4 * N);
    for (int k = 0; k < N; k++) {
        const double u = 10.0 * std::sin(3.0 * k * T + phase);
        double Ac[16], Bc[4];
        model_jacobians(&p, x, u, Ac, Bc, nullptr);
        for (int i = 0; i < 16; i++) {
            l.A[16 * k + i] = (i % 5 == 0 ? 1.0 : 0.0) + T * Ac[i];
        }
        for (int i = 0; i < 4; i++) {
            l.B[4 * k + i] = T * Bc[i];
        }
        model_rk4_step(&p, x, u, T);
    }
    return l;
}

/* One solver instance in its own (aligned) memory. */
struct solver {
    std::vector<unsigned char> buf;
    struct mpc *m = nullptr;

    solver(int N, enum mpc_case c, enum mpc_solver_kind kd)
    {
        const struct mpc_dims d = {N, c, kd};
        const size_t sz = mpc_memsize(&d);
        EXPECT_GT(sz, 0u);
        buf.resize(sz + 64);
        void *mem = buf.data() + (64 - reinterpret_cast<uintptr_t>(buf.data()) % 64) % 64;
        EXPECT_EQ(mpc_create(&d, mem, &m), MPC_OK);
        /* ctest runs this file as the CPU chooses, on the portable kernel, and on the AVX2 one
         * (which a CPU with AVX-512 does not choose by itself; without AVX2, the CPU's choice). */
        const char *k = std::getenv("PENDULUM_TEST_MPC_KERNEL");
        if (m && k && std::strcmp(k, "portable") == 0) {
            EXPECT_EQ(mpc_set_kernel(m, MPC_KERNEL_PORTABLE), MPC_OK);
        } else if (m && k && std::strcmp(k, "avx2") == 0) {
#if defined(__x86_64__)
            if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
                EXPECT_EQ(mpc_set_kernel(m, MPC_KERNEL_AVX2), MPC_OK);
            }
#endif
        }
    }
};

struct result {
    enum mpc_status st;
    std::vector<double> khat, dU, dxN;
};

result run(int N, enum mpc_case c, enum mpc_solver_kind kd, const ltv &l,
           const std::vector<double> &dx0, double lambda, double T, const double *weights)
{
    solver s(N, c, kd);
    const struct mpc_settings set = {lambda, T, weights};
    const int nx = mpc_nx(c);
    result r;
    r.khat.assign(nx, 0.0);
    r.dU.assign(N, 0.0);
    r.dxN.assign(nx, 0.0);
    r.st = mpc_solve(s.m, &set, l.A.data(), l.B.data(), dx0.data(), r.khat.data(), r.dU.data(),
                     r.dxN.data());
    return r;
}

double max_abs(const std::vector<double> &v)
{
    double m = 0.0;
    for (double x : v) {
        m = std::fmax(m, std::fabs(x));
    }
    return m;
}

double rel_diff(const std::vector<double> &a, const std::vector<double> &b)
{
    double d = 0.0;
    for (size_t i = 0; i < a.size(); i++) {
        d = std::fmax(d, std::fabs(a[i] - b[i]));
    }
    return d / std::fmax(max_abs(b), 1e-300);
}

/* The 5-state augmented stage of eq. 29, built by hand from the 4-state one. */
void augmented(const ltv &l, int k, double T, int nx, Eigen::MatrixXd &A, Eigen::VectorXd &B)
{
    A = Eigen::MatrixXd::Zero(nx, nx);
    B = Eigen::VectorXd::Zero(nx);
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            A(i, j) = l.A[16 * k + 4 * i + j];
        }
        B(i) = l.B[4 * k + i];
    }
    if (nx == 5) {
        for (int j = 0; j < 4; j++) {
            A(4, j) = T * l.A[16 * k + j];
        }
        A(4, 4) = 1.0;
        B(4) = T * l.B[4 * k];
    }
}

/* dx_1..dx_N under dU, on the hand-built (augmented) system. */
std::vector<Eigen::VectorXd> simulate(const ltv &l, const std::vector<double> &dx0,
                                      const std::vector<double> &dU, double T, int nx)
{
    std::vector<Eigen::VectorXd> xs;
    Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXd>(dx0.data(), nx);
    for (int k = 0; k < l.N; k++) {
        Eigen::MatrixXd A;
        Eigen::VectorXd B;
        augmented(l, k, T, nx, A, B);
        x = A * x + B * dU[k];
        xs.push_back(x);
    }
    return xs;
}

double cost(const ltv &l, const std::vector<double> &dx0, const std::vector<double> &dU,
            double lambda, const std::vector<double> &w)
{
    double J = 0.0;
    for (const Eigen::VectorXd &x : simulate(l, dx0, dU, 0.0, 4)) {
        for (int i = 0; i < 4; i++) {
            J += 0.5 * w[i] * x(i) * x(i);
        }
    }
    for (double u : dU) {
        J += 0.5 * lambda * u * u;
    }
    return J;
}

/*
 * An independent reference in the test: the KKT system of the equality-constrained QP in dU,
 * built from hand-made (augmented) stage matrices and solved by a dense LU.
 */
std::vector<double> kkt_reference(const ltv &l, const std::vector<double> &dx0, double lambda,
                                  double T, int nx, const std::vector<double> &w, bool constrained)
{
    const int N = l.N;
    Eigen::MatrixXd P = Eigen::MatrixXd::Zero(N * nx, nx);
    Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(N * nx, N);
    Eigen::MatrixXd Phi = Eigen::MatrixXd::Identity(nx, nx);
    for (int k = 0; k < N; k++) {
        Eigen::MatrixXd A;
        Eigen::VectorXd B;
        augmented(l, k, T, nx, A, B);
        if (k > 0) {
            Q.block(k * nx, 0, nx, k) = A * Q.block((k - 1) * nx, 0, nx, k);
        }
        Q.block(k * nx, k, nx, 1) = B;
        Phi = A * Phi;
        P.middleRows(k * nx, nx) = Phi;
    }
    Eigen::VectorXd Wd(N * nx);
    for (int i = 0; i < N * nx; i++) {
        Wd(i) = w[i % nx];
    }
    const Eigen::VectorXd x0 = Eigen::Map<const Eigen::VectorXd>(dx0.data(), nx);
    const int nc = constrained ? nx : 0;
    Eigen::MatrixXd KKT = Eigen::MatrixXd::Zero(N + nc, N + nc);
    Eigen::VectorXd rhs(N + nc);
    KKT.topLeftCorner(N, N) = Q.transpose() * Wd.asDiagonal() * Q +
                              lambda * Eigen::MatrixXd::Identity(N, N);
    rhs.head(N) = -Q.transpose() * Wd.asDiagonal() * P * x0;
    if (constrained) {
        KKT.topRightCorner(N, nx) = Q.bottomRows(nx).transpose();
        KKT.bottomLeftCorner(nx, N) = Q.bottomRows(nx);
        rhs.tail(nx) = -P.bottomRows(nx) * x0;
    }
    const Eigen::VectorXd sol = KKT.fullPivLu().solve(rhs);
    return std::vector<double>(sol.data(), sol.data() + N);
}

std::vector<double> random_vec(std::mt19937 &rng, int n, double lo, double hi)
{
    std::uniform_real_distribution<double> U(lo, hi);
    std::vector<double> v(n);
    for (double &x : v) {
        x = U(rng);
    }
    return v;
}

double lambda_for(enum mpc_case c)
{
    return c >= MPC_CASE_TERMINAL_WEIGHTED ? 0.05 : 0.0;
}

/*
 * Everything one problem can tell: dense and structured agree, Khat reproduces dU[0], the
 * terminal state of the prediction (simulated here, on the hand-built system) is zero for the
 * constrained cases and matches dx_N, and both agree with the test's own KKT solve.
 */
void check_problem(const ltv &l, enum mpc_case c, const std::vector<double> &dx0, double lambda,
                   double T, const double *weights, double tol = kTol, double kkt_tol = 1e-7)
{
    const int N = l.N;
    const int nx = mpc_nx(c);
    const result d = run(N, c, MPC_SOLVER_DENSE, l, dx0, lambda, T, weights);
    const result s = run(N, c, MPC_SOLVER_STRUCTURED, l, dx0, lambda, T, weights);
    ASSERT_EQ(d.st, MPC_OK) << mpc_status_name(d.st);
    ASSERT_EQ(s.st, MPC_OK) << mpc_status_name(s.st);

    EXPECT_LT(rel_diff(s.khat, d.khat), tol) << "case " << c << " N " << N;
    EXPECT_LT(rel_diff(s.dU, d.dU), tol) << "case " << c << " N " << N;

    for (const result *r : {&d, &s}) {
        double kx = 0.0;
        for (int i = 0; i < nx; i++) {
            kx += r->khat[i] * dx0[i];
        }
        EXPECT_NEAR(r->dU[0], -kx, kTol * std::fmax(std::fabs(r->dU[0]), max_abs(r->dU)));

        const std::vector<Eigen::VectorXd> xs = simulate(l, dx0, r->dU, T, nx);
        double scale = max_abs(dx0);
        for (const Eigen::VectorXd &x : xs) {
            scale = std::fmax(scale, x.cwiseAbs().maxCoeff());
        }
        for (int i = 0; i < nx; i++) {
            EXPECT_NEAR(r->dxN[i], xs.back()(i), kTol * scale);
            if (c != MPC_CASE_FREE_END) {
                EXPECT_NEAR(xs.back()(i), 0.0, kTol * scale) << "terminal state " << i;
            }
        }
    }
    /* Under the terminal constraint dx_N is rounding noise: compare it on the trajectory's scale. */
    if (c == MPC_CASE_FREE_END) {
        EXPECT_LT(rel_diff(s.dxN, d.dxN), kTol) << "dx_N, case " << c;
    } else {
        double scale = max_abs(dx0);
        for (const Eigen::VectorXd &x : simulate(l, dx0, d.dU, T, nx)) {
            scale = std::fmax(scale, x.cwiseAbs().maxCoeff());
        }
        for (int i = 0; i < nx; i++) {
            EXPECT_NEAR(s.dxN[i], d.dxN[i], kTol * scale) << "dx_N, case " << c;
        }
    }

    std::vector<double> w(nx, 1.0);
    if (weights) {
        w.assign(weights, weights + nx);
    }
    /* Cases 1 and 2 ignore lambda by contract. */
    const double lam = c >= MPC_CASE_TERMINAL_WEIGHTED ? lambda : 0.0;
    const std::vector<double> ref = kkt_reference(l, dx0, lam, T, nx, w, c != MPC_CASE_FREE_END);
    EXPECT_LT(rel_diff(s.dU, ref), kkt_tol) << "KKT reference, case " << c;
}

const enum mpc_case kCases[] = {MPC_CASE_FREE_END, MPC_CASE_TERMINAL, MPC_CASE_TERMINAL_WEIGHTED,
                                MPC_CASE_INTEGRATOR};

} // namespace

TEST(MpcStatus, EveryStatusHasAName)
{
    EXPECT_STREQ(mpc_status_name(MPC_OK), "ok");
    EXPECT_STREQ(mpc_status_name(MPC_ERR_ARGUMENT), "argument");
    EXPECT_STREQ(mpc_status_name(MPC_ERR_SINGULAR), "singular");
    EXPECT_STREQ(mpc_status_name(MPC_ERR_NONFINITE), "nonfinite");
}

TEST(Mpc, KernelsHaveNamesAndThePortableOneIsAlwaysThere)
{
    EXPECT_STREQ(mpc_kernel_name(MPC_KERNEL_PORTABLE), "portable");
    EXPECT_STREQ(mpc_kernel_name(MPC_KERNEL_AVX2), "avx2");
    EXPECT_STREQ(mpc_kernel_name(MPC_KERNEL_AVX512), "avx512");
    solver s(10, MPC_CASE_INTEGRATOR, MPC_SOLVER_STRUCTURED);
    EXPECT_EQ(mpc_set_kernel(s.m, MPC_KERNEL_PORTABLE), MPC_OK);
    EXPECT_EQ(mpc_kernel_of(s.m), MPC_KERNEL_PORTABLE);
    EXPECT_EQ(mpc_set_kernel(s.m, static_cast<enum mpc_kernel>(7)), MPC_ERR_ARGUMENT);
    EXPECT_EQ(mpc_kernel_of(s.m), MPC_KERNEL_PORTABLE);
#if defined(__x86_64__)
    /* On x86-64 the AVX2 and AVX-512 builds exist, each available exactly where the CPU has
     * what it was compiled for, and a new solver runs the best of them. */
    const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    const bool avx512 = avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl");
    EXPECT_EQ(mpc_set_kernel(s.m, MPC_KERNEL_AVX2), avx2 ? MPC_OK : MPC_ERR_ARGUMENT);
    EXPECT_EQ(mpc_set_kernel(s.m, MPC_KERNEL_AVX512), avx512 ? MPC_OK : MPC_ERR_ARGUMENT);
    solver fresh(10, MPC_CASE_INTEGRATOR, MPC_SOLVER_STRUCTURED);
    if (!std::getenv("PENDULUM_TEST_MPC_KERNEL")) {
        EXPECT_EQ(mpc_kernel_of(fresh.m), avx512 ? MPC_KERNEL_AVX512
                                          : avx2 ? MPC_KERNEL_AVX2
                                                 : MPC_KERNEL_PORTABLE);
    }
#endif
}

/* The kernels this CPU has agree with the portable one well inside the 1e-9 all keep to the
 * dense solver. */
TEST(Mpc, KernelsAgree)
{
    std::mt19937 rng(31);
    const ltv l = pendulum_swinging(30, 0.04, 0.7);
    int compared = 0;
    for (enum mpc_case c : kCases) {
        const int nx = mpc_nx(c);
        const std::vector<double> dx0 = random_vec(rng, nx, -0.2, 0.2);
        result r[3];
        bool have[3] = {false, false, false};
        for (int k = 0; k < 3; k++) {
            solver s(30, c, MPC_SOLVER_STRUCTURED);
            if (mpc_set_kernel(s.m, static_cast<enum mpc_kernel>(k)) != MPC_OK) {
                continue;
            }
            have[k] = true;
            const struct mpc_settings set = {0.1, 0.04, nullptr};
            r[k].khat.assign(nx, 0.0);
            r[k].dU.assign(30, 0.0);
            r[k].dxN.assign(nx, 0.0);
            r[k].st = mpc_solve(s.m, &set, l.A.data(), l.B.data(), dx0.data(), r[k].khat.data(),
                                r[k].dU.data(), r[k].dxN.data());
            ASSERT_EQ(r[k].st, MPC_OK);
        }
        ASSERT_TRUE(have[0]);
        for (int k = 1; k < 3; k++) {
            if (have[k]) {
                EXPECT_LT(rel_diff(r[0].khat, r[k].khat), 1e-11) << "case " << c << " " << k;
                EXPECT_LT(rel_diff(r[0].dU, r[k].dU), 1e-11) << "case " << c << " " << k;
                compared++;
            }
        }
    }
#if defined(__x86_64__)
    /* Every x86-64 CPU this project runs on has AVX2: at least that pair was compared. */
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
        EXPECT_GE(compared, 4);
    }
#endif
}

TEST(Mpc, DenseAgreesWithStructuredOnRandomLtv)
{
    std::mt19937 rng(12345);
    for (int N : {5, 8, 13, 30}) {
        for (kind kd : {kind::stable, kind::unstable, kind::mixed}) {
            for (int rep = 0; rep < 6; rep++) {
                const ltv l = random_ltv(rng, N, kd);
                for (enum mpc_case c : kCases) {
                    const int nx = mpc_nx(c);
                    if (N == nx) {
                        /* Exactly determined (N inputs for N terminal conditions): see below. */
                        continue;
                    }
                    const std::vector<double> dx0 = random_vec(rng, nx, -1.0, 1.0);
                    const std::vector<double> w = random_vec(rng, nx, 0.2, 5.0);
                    check_problem(l, c, dx0, lambda_for(c), 0.04, nullptr);
                    check_problem(l, c, dx0, lambda_for(c) * 3.0, 0.04, w.data());
                }
            }
        }
    }
}

/*
 * With N = n the terminal constraint alone fixes dU = -Q_N^-1 P_N dx0 and Q_N of a 40 ms step
 * is ill-conditioned (its columns differ by one step of the dynamics); the dense normal
 * equations square that, so the two solvers agree only to about 1e-8 there.
 */
TEST(Mpc, ExactlyDeterminedHorizon)
{
    std::mt19937 rng(777);
    for (kind kd : {kind::stable, kind::unstable, kind::mixed}) {
        for (int rep = 0; rep < 6; rep++) {
            for (enum mpc_case c : {MPC_CASE_TERMINAL, MPC_CASE_TERMINAL_WEIGHTED, MPC_CASE_INTEGRATOR}) {
                const int nx = mpc_nx(c);
                const ltv l = random_ltv(rng, nx, kd);
                const std::vector<double> dx0 = random_vec(rng, nx, -1.0, 1.0);
                check_problem(l, c, dx0, lambda_for(c), 0.04, nullptr, 1e-7, 1e-6);
            }
        }
    }
}

TEST(Mpc, DenseAgreesWithStructuredOnThePendulum)
{
    std::mt19937 rng(7);
    for (double T : {0.04, 0.05}) {
        for (int N : {8, 30}) {
            const ltv up = pendulum_upright(N, T);
            const ltv sw = pendulum_swinging(N, T, 0.3);
            for (enum mpc_case c : kCases) {
                const int nx = mpc_nx(c);
                const std::vector<double> dx0 = random_vec(rng, nx, -0.2, 0.2);
                check_problem(up, c, dx0, lambda_for(c), T, nullptr);
                check_problem(sw, c, dx0, lambda_for(c), T, nullptr);
                const std::vector<double> w = {10.0, 100.0, 1.0, 1.0, 50.0};
                check_problem(up, c, dx0, 1e-3, T, w.data());
            }
        }
    }
}

TEST(Mpc, LambdaZeroInCasesThreeAndFourIsCaseTwo)
{
    std::mt19937 rng(99);
    const ltv l = random_ltv(rng, 12, kind::unstable);
    const std::vector<double> dx0 = random_vec(rng, 4, -1.0, 1.0);
    check_problem(l, MPC_CASE_TERMINAL_WEIGHTED, dx0, 0.0, 0.04, nullptr);
    const result c2 = run(12, MPC_CASE_TERMINAL, MPC_SOLVER_STRUCTURED, l, dx0, 0.0, 0.04, nullptr);
    const result c3 =
        run(12, MPC_CASE_TERMINAL_WEIGHTED, MPC_SOLVER_STRUCTURED, l, dx0, 0.0, 0.04, nullptr);
    EXPECT_LT(rel_diff(c3.dU, c2.dU), kTol);
    /* Case 2 ignores lambda, by contract. */
    const result c2l = run(12, MPC_CASE_TERMINAL, MPC_SOLVER_DENSE, l, dx0, 7.0, 0.04, nullptr);
    EXPECT_LT(rel_diff(c2l.dU, c2.dU), kTol);
}

TEST(Mpc, CaseOneMinimisesTheCost)
{
    std::mt19937 rng(3);
    std::normal_distribution<double> n01;
    for (kind kd : {kind::stable, kind::unstable}) {
        const int N = 10;
        const ltv l = random_ltv(rng, N, kd);
        const std::vector<double> dx0 = random_vec(rng, 4, -1.0, 1.0);
        const std::vector<double> w = {1.0, 2.0, 0.5, 3.0};
        for (const double *wp : {static_cast<const double *>(nullptr), w.data()}) {
            const std::vector<double> we = wp ? w : std::vector<double>(4, 1.0);
            for (enum mpc_solver_kind sk : {MPC_SOLVER_DENSE, MPC_SOLVER_STRUCTURED}) {
                const result r = run(N, MPC_CASE_FREE_END, sk, l, dx0, 0.0, 0.04, wp);
                ASSERT_EQ(r.st, MPC_OK);
                const double J0 = cost(l, dx0, r.dU, 0.0, we);
                /* Quadratic cost: J(dU + e) - J(dU) = 1/2 e^T H e > 0 for every e, with no
                 * first-order term when dU is the minimiser. */
                for (int t = 0; t < 50; t++) {
                    std::vector<double> e(N), up = r.dU, dn = r.dU;
                    for (int i = 0; i < N; i++) {
                        e[i] = 1e-3 * n01(rng);
                        up[i] += e[i];
                        dn[i] -= e[i];
                    }
                    const double Jp = cost(l, dx0, up, 0.0, we);
                    const double Jm = cost(l, dx0, dn, 0.0, we);
                    EXPECT_GT(Jp, J0);
                    EXPECT_GT(Jm, J0);
                    /* The first-order term (Jp - Jm) / 2 is rounding next to the second. */
                    EXPECT_LT(std::fabs(Jp - Jm), 1e-6 * (Jp + Jm - 2.0 * J0) + 1e-14 * J0);
                }
            }
        }
    }
}

TEST(Mpc, CaseFourIsCaseThreeOnTheHandBuiltAugmentedSystem)
{
    std::mt19937 rng(11);
    for (int N : {6, 30}) {
        const double T = 0.04;
        const ltv l = pendulum_swinging(N, T, 1.0);
        const std::vector<double> dx0 = {0.05, -0.1, 0.2, 0.3, 0.01};
        const double lambda = 0.02;
        const result s = run(N, MPC_CASE_INTEGRATOR, MPC_SOLVER_STRUCTURED, l, dx0, lambda, T, nullptr);
        const result d = run(N, MPC_CASE_INTEGRATOR, MPC_SOLVER_DENSE, l, dx0, lambda, T, nullptr);
        ASSERT_EQ(s.st, MPC_OK);
        ASSERT_EQ(d.st, MPC_OK);
        const std::vector<double> ref = kkt_reference(l, dx0, lambda, T, 5, std::vector<double>(5, 1.0), true);
        EXPECT_LT(rel_diff(s.dU, ref), 1e-7);
        EXPECT_LT(rel_diff(d.dU, ref), 1e-7);
        /* The integrator row accumulates T q1 of each next state, by hand. */
        const std::vector<Eigen::VectorXd> xs = simulate(l, dx0, s.dU, T, 5);
        double xi = dx0[4];
        for (const Eigen::VectorXd &x : xs) {
            xi += T * x(0);
            EXPECT_NEAR(x(4), xi, 1e-12);
        }
        EXPECT_NEAR(s.dxN[4], xi, 1e-9);
        (void)rng;
    }
}

TEST(Mpc, NoHeapAllocationInsideSolve)
{
    if (alloc_count_get() < 0) {
        GTEST_SKIP() << "missing: allocation-counter (sanitizer build: malloc is the sanitizer's)";
    }
    /* The counter itself must be live, or a zero below proves nothing. */
    int64_t base = alloc_count_get();
    alloc_count_watch(1);
    void *volatile probe = std::malloc(32);
    double *volatile probe2 = new double[4];
    alloc_count_watch(0);
    std::free(probe);
    delete[] probe2;
    ASSERT_EQ(alloc_count_get() - base, 2);

    std::mt19937 rng(5);
    for (int N : {5, 30, MPC_HORIZON_MAX}) {
        const ltv l = random_ltv(rng, N, kind::unstable, 0.01);
        for (enum mpc_case c : kCases) {
            for (enum mpc_solver_kind sk : {MPC_SOLVER_DENSE, MPC_SOLVER_STRUCTURED}) {
                solver s(N, c, sk);
                const int nx = mpc_nx(c);
                const std::vector<double> dx0 = random_vec(rng, nx, -1.0, 1.0);
                const std::vector<double> w(nx, 2.0);
                std::vector<double> khat(nx), dU(N), dxN(nx);
                const struct mpc_settings set = {0.1, 0.04, w.data()};
                base = alloc_count_get();
                alloc_count_watch(1);
                const enum mpc_status st = mpc_solve(s.m, &set, l.A.data(), l.B.data(), dx0.data(),
                                                     khat.data(), dU.data(), dxN.data());
                const enum mpc_status st2 = mpc_solve(s.m, &set, l.A.data(), l.B.data(),
                                                      dx0.data(), khat.data(), nullptr, nullptr);
                alloc_count_watch(0);
                EXPECT_EQ(st, MPC_OK) << "N " << N << " case " << c << " solver " << sk;
                EXPECT_EQ(st2, MPC_OK);
                EXPECT_EQ(alloc_count_get() - base, 0) << "N " << N << " case " << c << " solver " << sk;
            }
        }
    }
}

TEST(Mpc, OptionalOutputsMayBeNull)
{
    std::mt19937 rng(8);
    const ltv l = random_ltv(rng, 30, kind::unstable);
    const std::vector<double> dx0 = {0.1, 0.2, -0.1, 0.0, 0.05};
    for (enum mpc_solver_kind sk : {MPC_SOLVER_DENSE, MPC_SOLVER_STRUCTURED}) {
        solver s(30, MPC_CASE_INTEGRATOR, sk);
        const struct mpc_settings set = {0.1, 0.04, nullptr};
        double k1[5], k2[5], dU[30], xN[5];
        ASSERT_EQ(mpc_solve(s.m, &set, l.A.data(), l.B.data(), dx0.data(), k1, dU, xN), MPC_OK);
        ASSERT_EQ(mpc_solve(s.m, &set, l.A.data(), l.B.data(), dx0.data(), k2, nullptr, nullptr),
                  MPC_OK);
        for (int i = 0; i < 5; i++) {
            EXPECT_EQ(k1[i], k2[i]);
        }
    }
}

TEST(Mpc, CreateRejectsBadDimensions)
{
    alignas(64) static unsigned char mem[1 << 16];
    struct mpc *m = reinterpret_cast<struct mpc *>(&mem[0]);
    const struct mpc_dims good = {10, MPC_CASE_TERMINAL, MPC_SOLVER_STRUCTURED};
    EXPECT_GT(mpc_memsize(&good), 0u);
    EXPECT_EQ(mpc_create(&good, mem, &m), MPC_OK);
    EXPECT_EQ(mpc_create(&good, mem + 8, &m), MPC_ERR_ARGUMENT);
    EXPECT_EQ(m, nullptr);
    EXPECT_EQ(mpc_create(&good, nullptr, &m), MPC_ERR_ARGUMENT);
    EXPECT_EQ(mpc_create(&good, mem, nullptr), MPC_ERR_ARGUMENT);
    EXPECT_EQ(mpc_create(nullptr, mem, &m), MPC_ERR_ARGUMENT);
    EXPECT_EQ(mpc_memsize(nullptr), 0u);
    const struct mpc_dims bad[] = {
        {0, MPC_CASE_TERMINAL, MPC_SOLVER_STRUCTURED},
        {MPC_HORIZON_MAX + 1, MPC_CASE_TERMINAL, MPC_SOLVER_DENSE},
        {10, static_cast<enum mpc_case>(0), MPC_SOLVER_DENSE},
        {10, static_cast<enum mpc_case>(5), MPC_SOLVER_DENSE},
        {10, MPC_CASE_TERMINAL, MPC_SOLVER_DENSE},
    };
    /* A solver kind of 2 is out of the enum's range in C++: store it as the int a C caller
     * would. */
    struct mpc_dims bad_kind = bad[4];
    const int two = 2;
    std::memcpy(&bad_kind.solver, &two, sizeof two);
    EXPECT_EQ(mpc_memsize(&bad_kind), 0u);
    EXPECT_EQ(mpc_create(&bad_kind, mem, &m), MPC_ERR_ARGUMENT);
    for (const struct mpc_dims &d : bad) {
        if (&d == &bad[4]) {
            continue;
        }
        EXPECT_EQ(mpc_memsize(&d), 0u);
        EXPECT_EQ(mpc_create(&d, mem, &m), MPC_ERR_ARGUMENT);
    }
    EXPECT_EQ(mpc_nx(MPC_CASE_FREE_END), 4);
    EXPECT_EQ(mpc_nx(MPC_CASE_INTEGRATOR), 5);
}

TEST(Mpc, SolveRejectsBadArguments)
{
    std::mt19937 rng(21);
    const int N = 10;
    const ltv l = random_ltv(rng, N, kind::stable);
    for (enum mpc_solver_kind sk : {MPC_SOLVER_DENSE, MPC_SOLVER_STRUCTURED}) {
        solver s(N, MPC_CASE_INTEGRATOR, sk);
        const double dx0[5] = {0.1, 0.1, 0.1, 0.1, 0.1};
        double khat[5], dU[N], xN[5];
        const double *A = l.A.data(), *B = l.B.data();
        struct mpc_settings set = {0.1, 0.04, nullptr};
        EXPECT_EQ(mpc_solve(nullptr, &set, A, B, dx0, khat, dU, xN), MPC_ERR_ARGUMENT);
        EXPECT_EQ(mpc_solve(s.m, nullptr, A, B, dx0, khat, dU, xN), MPC_ERR_ARGUMENT);
        EXPECT_EQ(mpc_solve(s.m, &set, nullptr, B, dx0, khat, dU, xN), MPC_ERR_ARGUMENT);
        EXPECT_EQ(mpc_solve(s.m, &set, A, nullptr, dx0, khat, dU, xN), MPC_ERR_ARGUMENT);
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, nullptr, khat, dU, xN), MPC_ERR_ARGUMENT);
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, nullptr, dU, xN), MPC_ERR_ARGUMENT);

        set.lambda = -1.0;
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, khat, dU, xN), MPC_ERR_ARGUMENT);
        set.lambda = NAN;
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, khat, dU, xN), MPC_ERR_NONFINITE);
        set.lambda = 0.1;
        set.T = 0.0;
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, khat, dU, xN), MPC_ERR_ARGUMENT);
        set.T = INFINITY;
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, khat, dU, xN), MPC_ERR_NONFINITE);
        set.T = 0.04;
        const double wneg[5] = {1, 1, -1, 1, 1};
        const double wnan[5] = {1, 1, 1, 1, NAN};
        set.weights = wneg;
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, khat, dU, xN), MPC_ERR_ARGUMENT);
        set.weights = wnan;
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, khat, dU, xN), MPC_ERR_NONFINITE);
        set.weights = nullptr;

        std::vector<double> An = l.A, Bn = l.B;
        An[16 * 7 + 3] = NAN;
        EXPECT_EQ(mpc_solve(s.m, &set, An.data(), B, dx0, khat, dU, xN), MPC_ERR_NONFINITE);
        Bn[4 * 9 + 1] = INFINITY;
        EXPECT_EQ(mpc_solve(s.m, &set, A, Bn.data(), dx0, khat, dU, xN), MPC_ERR_NONFINITE);
        const double x0nan[5] = {0, 0, NAN, 0, 0};
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, x0nan, khat, dU, xN), MPC_ERR_NONFINITE);
        EXPECT_EQ(mpc_solve(s.m, &set, A, B, dx0, khat, dU, xN), MPC_OK);
    }
}

TEST(Mpc, SingularProblemsSayWhy)
{
    std::mt19937 rng(4);
    for (enum mpc_solver_kind sk : {MPC_SOLVER_DENSE, MPC_SOLVER_STRUCTURED}) {
        /* Three inputs cannot zero four states: Q_N L^-1 Q_N^T is singular. */
        const ltv l3 = random_ltv(rng, 3, kind::unstable);
        const std::vector<double> dx0 = {0.1, 0.2, 0.3, 0.4, 0.5};
        for (enum mpc_case c : {MPC_CASE_TERMINAL, MPC_CASE_TERMINAL_WEIGHTED}) {
            const result r = run(3, c, sk, l3, dx0, lambda_for(c), 0.04, nullptr);
            EXPECT_EQ(r.st, MPC_ERR_SINGULAR) << "case " << c << " solver " << sk;
        }
        const ltv l4 = random_ltv(rng, 4, kind::unstable);
        EXPECT_EQ(run(4, MPC_CASE_INTEGRATOR, sk, l4, dx0, 0.1, 0.04, nullptr).st,
                  MPC_ERR_SINGULAR);
        /* The same on the pendulum, whose states differ in scale by orders of magnitude: the
         * pivot test must not be fooled by the units (it was, relative to the largest one). */
        for (double T : {0.04, 0.05}) {
            const ltv p3 = pendulum_upright(3, T);
            EXPECT_EQ(run(3, MPC_CASE_TERMINAL, sk, p3, dx0, 0.0, T, nullptr).st, MPC_ERR_SINGULAR);
            const ltv p4 = pendulum_upright(4, T);
            EXPECT_EQ(run(4, MPC_CASE_INTEGRATOR, sk, p4, dx0, 0.1, T, nullptr).st,
                      MPC_ERR_SINGULAR);
            EXPECT_EQ(run(4, MPC_CASE_TERMINAL, sk, p4, dx0, 0.0, T, nullptr).st, MPC_OK);
            const ltv p5 = pendulum_upright(5, T);
            EXPECT_EQ(run(5, MPC_CASE_INTEGRATOR, sk, p5, dx0, 0.1, T, nullptr).st, MPC_OK);
        }
        /* No input at all: nothing to invert in any case. */
        ltv l0 = random_ltv(rng, 8, kind::stable);
        for (double &b : l0.B) {
            b = 0.0;
        }
        for (enum mpc_case c : {MPC_CASE_FREE_END, MPC_CASE_TERMINAL}) {
            EXPECT_EQ(run(8, c, sk, l0, dx0, 0.0, 0.04, nullptr).st, MPC_ERR_SINGULAR);
        }
        /* Zero weights and no input weight: the cost does not see dU. */
        const ltv l = random_ltv(rng, 8, kind::stable);
        const double w0[4] = {0, 0, 0, 0};
        EXPECT_EQ(run(8, MPC_CASE_FREE_END, sk, l, dx0, 0.0, 0.04, w0).st, MPC_ERR_SINGULAR);
    }
}
