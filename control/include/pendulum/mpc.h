/*
 * Closed-form linear-time-varying predictive control of Varga and Lantos (2005), section 2.3,
 * after Mosca and Zhang: cases 1-4, with two solvers that must agree to 1e-9 relative:
 *  - MPC_SOLVER_DENSE: the paper's formulas written literally (P, Q, Q_N, the normal equations
 *    and the Lagrange multiplier of the terminal constraint), the reference implementation;
 *  - MPC_SOLVER_STRUCTURED: a stage-wise recursion exploiting the banded structure.
 *
 * Memory: mpc_memsize() says how much, mpc_create() lays the solver into caller memory,
 * mpc_solve() never allocates (the 200 Hz loop calls it).
 *
 * Prediction model (eq. 22): dx_{k+1} = A_k dx_k + B_k du_k, k = 0..N-1, with the 4-state
 * discrete A_k (row-major 4x4) and B_k (4) of eq. 21. For case 4 the solver appends the
 * integrator of the cart position itself (eq. 29):
 *   x_I,{k+1} = x_I,k + T (row q1 of (A_k dx_k + B_k du_k)), state order (q1, q2, q1d, q2d, x_I).
 * Costs, with W = diag(weights) (identity: the paper):
 *   case 1: 1/2 sum_{i=1..N} |dx_i|_W^2                                   (free end)
 *   case 2: case 1 subject to dx_N = 0                                    (terminal constraint)
 *   case 3: case 2 + lambda/2 sum_{i=0..N-1} du_i^2
 *   case 4: case 3 on the 5-state augmented system, dx_N = 0 on all five states.
 */
#ifndef PENDULUM_MPC_H
#define PENDULUM_MPC_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define MPC_NX 4         /* states of the pendulum model */
#define MPC_NX_MAX 5     /* with the integrator of case 4 */
#define MPC_HORIZON_MAX 200

enum mpc_case {
    MPC_CASE_FREE_END = 1,
    MPC_CASE_TERMINAL = 2,
    MPC_CASE_TERMINAL_WEIGHTED = 3,
    MPC_CASE_INTEGRATOR = 4,
};

enum mpc_solver_kind {
    MPC_SOLVER_DENSE = 0,
    MPC_SOLVER_STRUCTURED = 1,
};

enum mpc_status {
    MPC_OK = 0,
    MPC_ERR_ARGUMENT,    /* a dimension, case or setting out of range */
    MPC_ERR_SINGULAR,    /* a matrix to invert is singular or too ill-conditioned */
    MPC_ERR_NONFINITE,   /* NaN or infinity in the input or the result */
};

/*
 * The build of the structured back end that a solver runs: the portable one, or on x86-64 CPUs
 * with AVX2 and FMA one compiled for them, or with AVX-512 (F and VL) one compiled for that
 * (the same source, in 256-bit registers: AVX-512 gives it 32 of them instead of 16, so the
 * columns of the recursion stay in registers). All meet the same 1e-9 agreement with the dense
 * solver; the dense solver has one build.
 */
enum mpc_kernel {
    MPC_KERNEL_PORTABLE = 0,
    MPC_KERNEL_AVX2 = 1,
    MPC_KERNEL_AVX512 = 2,
};

/** Name of a status, for logs and messages ("ok", "argument", "singular", "nonfinite"). */
const char *mpc_status_name(enum mpc_status s);

struct mpc_dims {
    int horizon;                  /* N, 1..MPC_HORIZON_MAX */
    enum mpc_case mpc_case;
    enum mpc_solver_kind solver;
};

struct mpc_settings {
    double lambda;                /* input weight, cases 3 and 4 (ignored by 1 and 2), >= 0 */
    double T;                     /* prediction step, s (the integrator of case 4 uses it) */
    const double *weights;        /* diagonal state weights, mpc_nx() of them; NULL: identity */
};

struct mpc;

/** States of the problem for a case: 4, or 5 for case 4. */
int mpc_nx(enum mpc_case c);

/** Bytes mpc_create() needs for these dimensions (0 if the dimensions are invalid). */
size_t mpc_memsize(const struct mpc_dims *dims);

/**
 * Lays a solver into @p mem (mpc_memsize() bytes, 64-byte aligned is best, 16 at least).
 * @param out receives the solver, which lives inside @p mem (nothing to free).
 */
enum mpc_status mpc_create(const struct mpc_dims *dims, void *mem, struct mpc **out);

/**
 * Solves one horizon.
 * @param A    N discrete 4x4 matrices A_k, row-major, back to back (16 N doubles)
 * @param B    N discrete input vectors B_k (4 N doubles)
 * @param dx0  initial state error, mpc_nx() doubles
 * @param khat receives the first gain row (mpc_nx() doubles): du_0 = -khat . dx0
 * @param dU   receives the optimal du_0..du_{N-1} for this dx0 (N doubles), may be NULL
 * @param dx_N receives the predicted terminal state (mpc_nx() doubles), may be NULL
 * With both NULL the structured solver computes khat alone, which saves it the forward passes
 * over the horizon; khat is the same to the last bit either way.
 */
/** Name of a kernel ("portable", "avx2", "avx512"). */
const char *mpc_kernel_name(enum mpc_kernel k);

/** The kernel @p m runs: mpc_create() picks the fastest this build and CPU have. */
enum mpc_kernel mpc_kernel_of(const struct mpc *m);

/**
 * Makes @p m run kernel @p k (for tests and comparisons; not needed otherwise).
 * @return MPC_ERR_ARGUMENT, @p m unchanged, if this build or this CPU has no such kernel
 */
enum mpc_status mpc_set_kernel(struct mpc *m, enum mpc_kernel k);

enum mpc_status mpc_solve(struct mpc *m, const struct mpc_settings *s, const double *A,
                          const double *B, const double *dx0, double *khat, double *dU,
                          double *dx_N);

#ifdef __cplusplus
}
#endif

#endif
