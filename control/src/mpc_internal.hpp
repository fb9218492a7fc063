/*
 * Private to the MPC shim: the solver object and the two back ends. Not for the C side.
 */
#ifndef PENDULUM_MPC_INTERNAL_HPP
#define PENDULUM_MPC_INTERNAL_HPP

#include <cstddef>

#include "pendulum/mpc.h"

/*
 * Relative pivot floor of the Cholesky factorisations: pivot j must exceed this times the
 * original diagonal entry j, a test on the diagonally scaled matrix, so that it does not depend
 * on the units of the states (metres against radians per second, the integrator in m s). A
 * rank-deficient Gramian (a horizon shorter than the state dimension) leaves pivots of 1e-12
 * and below; the worst well-posed problem the tests know (the pendulum, case 4, N = 5) leaves
 * 1e-6. Below the floor the solve stops with MPC_ERR_SINGULAR instead of returning noise.
 */
#define MPC_PIVOT_REL 1e-10

struct mpc {
    int N;
    int nx;
    enum mpc_case mpc_case;
    enum mpc_solver_kind solver;
    enum mpc_kernel kernel;
    double *work;          /* the back end's buffers, inside the caller's memory */
    size_t work_doubles;
};

/* Inputs already checked by mpc_solve(): pointers set, values finite, settings in range. */
struct mpc_problem {
    const double *A;       /* N row-major 4x4 */
    const double *B;       /* N 4-vectors */
    const double *dx0;     /* nx */
    const double *w;       /* nx weights, never NULL here */
    double lambda;         /* 0 for cases 1 and 2 */
    double T;
    bool trajectory;       /* dU or dx_N asked for; when not, a back end may leave them unset */
};

/** Doubles of work memory the dense back end needs. */
size_t mpc_dense_work(int N, int nx);

/** Doubles of work memory the structured back end needs. */
size_t mpc_structured_work(int N, int nx);

/**
 * The dense back end; @p dU and @p dx_N are never NULL here (mpc_solve() gives scratch), and
 * it fills them whether or not p->trajectory asks.
 */
enum mpc_status mpc_dense_solve(struct mpc *m, const struct mpc_problem *p, double *khat,
                                double *dU, double *dx_N);

/**
 * The structured back end; same contract as mpc_dense_solve(), except that without
 * p->trajectory it computes Khat alone and leaves @p dU and @p dx_N as they were.
 */
enum mpc_status mpc_structured_solve(struct mpc *m, const struct mpc_problem *p, double *khat,
                                     double *dU, double *dx_N);

#if PENDULUM_MPC_AVX2
/** The structured back end compiled for AVX2 and FMA (mpc_structured_avx2.cpp). */
enum mpc_status mpc_structured_solve_avx2(struct mpc *m, const struct mpc_problem *p, double *khat,
                                          double *dU, double *dx_N);
/** The structured back end compiled for AVX-512 F and VL (mpc_structured_avx512.cpp). */
enum mpc_status mpc_structured_solve_avx512(struct mpc *m, const struct mpc_problem *p,
                                            double *khat, double *dU, double *dx_N);
#endif

/* Rounds a count of doubles up to whole 64-byte lines, so every buffer starts aligned. */
static inline size_t mpc_round8(size_t n)
{
    return (n + 7) & ~static_cast<size_t>(7);
}

#endif
