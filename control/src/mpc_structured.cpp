/*
 * The structured MPC solver: the same problem as the dense one, solved stage by stage with a
 * Riccati recursion for the equality-constrained LQ problem, O(N n^3) with fixed-size Eigen
 * types (4x4, or 5x5 with the integrator of case 4).
 *
 * With the terminal constraint adjoined by a multiplier mu, the cost to go from stage k is
 *   V_k(x; mu) = 1/2 x^T P_k x + mu^T F_k x - 1/2 mu^T G_k mu,
 * P_N = W, F_N = I, G_N = 0. Minimising over u_k (a scalar: one input) gives
 *   r_k = lambda + B^T P_{k+1} B,   k_k = B^T P_{k+1} A / r_k,   h_k = F_{k+1} B / r_k,
 *   u_k = -k_k x_k - h_k^T mu,
 *   P_k = W + A^T P_{k+1} A - r_k k_k^T k_k,   F_k = F_{k+1} (A - B k_k),
 *   G_k = G_{k+1} + r_k h_k h_k^T.
 * F_k maps x_k to the terminal state under the feedback and G_k is the Gramian of mu, so
 * x_N = F_0 dx0 - G_0 mu and the constraint fixes mu = G_0^-1 F_0 dx0 (an n x n system; G_0 is
 * the dense solver's Q_N L^-1 Q_N^T), refined once against the forward simulation of the
 * closed loop (see solve()). Keeping W in P_N costs nothing under x_N = 0 and keeps
 * r_{N-1} = B^T W B > 0 when lambda = 0 (cases 1 and 2).
 */
#include <cmath>

#ifdef MPC_STRUCTURED_AVX2
/* The AVX2 build (mpc_structured_avx2.cpp): Eigen's inline templates get a namespace of their
 * own there, so that the linker cannot take one of their AVX2 copies for the portable code. */
#define Eigen pendulum_eigen_avx2
#define MPC_STRUCTURED_SOLVE mpc_structured_solve_avx2
#else
#define MPC_STRUCTURED_SOLVE mpc_structured_solve
#endif

#include <Eigen/Core>

#include "mpc_internal.hpp"

namespace {

template <int NX> using Mat = Eigen::Matrix<double, NX, NX>;
template <int NX> using Vec = Eigen::Matrix<double, NX, 1>;
template <int NX> using RowV = Eigen::Matrix<double, 1, NX>;

/*
 * Rows of the left operands of the products, padded with zero rows so that their columns are
 * whole vector packets (of 2 or 4 doubles): P and F in S, and A^T.
 */
template <int NX> constexpr int block_rows() { return NX; }
template <int NX> constexpr int at_rows() { return NX == 5 ? 6 : NX; }

/* Doubles of one stage in the cache: Phi^T (column-major) then B, padded to 16 bytes. */
constexpr size_t stage_stride(int nx)
{
    return (static_cast<size_t>(nx) * nx + nx + 1) & ~static_cast<size_t>(1);
}

/*
 * What the backward pass leaves for the vector passes: per stage the closed loop
 * Phi_k = A_k - B_k k_k, stored transposed (the adjoint, which Khat needs, multiplies by
 * Phi^T), and B_k (the response to mu).
 */
template <int NX> struct stage_cache {
    double *base;
    explicit stage_cache(const mpc *m) : base(m->work + mpc_round8(2 * NX * static_cast<size_t>(m->N))) {}
    Eigen::Map<Mat<NX>> PhiT(int k) const { return Eigen::Map<Mat<NX>>(base + stage_stride(NX) * k); }
    Eigen::Map<Vec<NX>> B(int k) const
    {
        return Eigen::Map<Vec<NX>>(base + stage_stride(NX) * k + NX * NX);
    }
};

/*
 * The model of stage k, augmented for case 4 (eq. 29): A_k, B_k, and A_k^T with zero rows up
 * to whole packets, so that A^T X runs in packets down its columns.
 */
template <int NX> struct stage_model;

template <> struct stage_model<4> {
    /* The row-major 4x4 is A; read column-major, the same memory is A^T. */
    Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> A;
    Eigen::Map<const Mat<4>> At;
    Eigen::Map<const Vec<4>> B;
    stage_model(const mpc_problem *p, int k) : A(p->A + 16 * k), At(p->A + 16 * k), B(p->B + 4 * k) {}
};

template <> struct stage_model<5> {
    Mat<5> A;
    Eigen::Matrix<double, at_rows<5>(), 5> At;
    Vec<5> B;
    stage_model(const mpc_problem *p, int k)
    {
        const Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> A4(p->A + 16 * k);
        const Eigen::Map<const Eigen::Vector4d> B4(p->B + 4 * k);
        A.topLeftCorner<4, 4>() = A4;
        A.topRightCorner<4, 1>().setZero();
        A.block<1, 4>(4, 0) = p->T * A4.row(0);
        A(4, 4) = 1.0;
        B.head<4>() = B4;
        B(4) = p->T * B4(0);
        At.topRows<5>() = A.transpose();
        At.bottomRows<at_rows<5>() - 5>().setZero();
    }
};

/*
 * Lower Cholesky of a small SPD matrix with the same relative pivot floor as the dense solver.
 * @return false if singular to working precision
 */
template <int NX> bool cholesky(Mat<NX> &M)
{
    for (int j = 0; j < NX; j++) {
        double d = M(j, j);
        const double pivot_floor = MPC_PIVOT_REL * d;
        for (int k = 0; k < j; k++) {
            d -= M(j, k) * M(j, k);
        }
        if (!(d > pivot_floor) || !(d > 0.0)) {
            return false;
        }
        d = std::sqrt(d);
        M(j, j) = d;
        for (int i = j + 1; i < NX; i++) {
            double v = M(i, j);
            for (int k = 0; k < j; k++) {
                v -= M(i, k) * M(j, k);
            }
            M(i, j) = v / d;
        }
    }
    return true;
}

/* Overwrites the columns of @p X with (C C^T)^-1 X for the factor C left by cholesky(). */
template <int NX, typename Derived> void cholesky_solve(const Mat<NX> &C, Eigen::MatrixBase<Derived> &X)
{
    for (int c = 0; c < X.cols(); c++) {
        for (int i = 0; i < NX; i++) {
            double v = X(i, c);
            for (int k = 0; k < i; k++) {
                v -= C(i, k) * X(k, c);
            }
            X(i, c) = v / C(i, i);
        }
        for (int i = NX - 1; i >= 0; i--) {
            double v = X(i, c);
            for (int k = i + 1; k < NX; k++) {
                v -= C(k, i) * X(k, c);
            }
            X(i, c) = v / C(i, i);
        }
    }
}

/*
 * The backward pass. P and F are stacked into one (2n) x n matrix S = [P; F], and a stage is
 *   SA = S A, SB = S B, r = lambda + B^T P B, k = (A^T P B)^T / r, h = F B / r,
 *   P <- W + A^T (P A) - (A^T P B) k,   F <- F A - (F B) k,   G += (F B) h^T,
 * which is the recursion of the file comment with the rank-one updates moved after the
 * products with A: the products no longer wait for the division by r, so a stage's chain of
 * dependent operations is two products deep instead of four.
 */
template <int NX, bool CONSTRAINED>
mpc_status backward(mpc *m, const mpc_problem *p, Mat<NX> &F, Mat<NX> &G)
{
    constexpr int BR = block_rows<NX>();
    constexpr int R = CONSTRAINED ? 2 * BR : BR;
    constexpr int NP = at_rows<NX>();
    double *gains = m->work;
    const Eigen::Map<const Vec<NX>> w(p->w);
    /* S = [P; F], each block padded to BR rows whose padding stays zero. */
    Eigen::Matrix<double, R, NX> S = Eigen::Matrix<double, R, NX>::Zero();
    auto P = S.template block<NX, NX>(0, 0);
    P.diagonal() = w;
    if constexpr (CONSTRAINED) {
        S.template block<NX, NX>(BR, 0).setIdentity();
        G.setZero();
    }
    const stage_cache<NX> cache(m);
    for (int k = m->N - 1; k >= 0; k--) {
        const stage_model<NX> st(p, k);
        const Eigen::Matrix<double, R, NX> SA = S.lazyProduct(st.A);
        const Eigen::Matrix<double, R, 1> SB = S.lazyProduct(st.B);
        const Eigen::Matrix<double, NP, NX> AtPA = st.At.lazyProduct(SA.template topRows<NX>());
        const Vec<NX> PB = SB.template head<NX>();
        const Eigen::Matrix<double, NP, 1> AtPB = st.At.lazyProduct(PB);
        const double r = p->lambda + st.B.dot(PB);
        /* r is a sum of non-negative terms; relative to them it must not vanish. */
        if (!(r > MPC_PIVOT_REL * (p->lambda + st.B.squaredNorm() * P.diagonal().maxCoeff()))) {
            return MPC_ERR_SINGULAR;
        }
        const double rinv = 1.0 / r;
        Eigen::Map<Vec<NX>> k_out(gains + 2 * NX * k);
        k_out = rinv * AtPB.template head<NX>();
        cache.PhiT(k).noalias() = st.At.template topRows<NX>() - k_out * st.B.transpose();
        cache.B(k) = st.B;
        if constexpr (CONSTRAINED) {
            const Vec<NX> FB = SB.template segment<NX>(BR);
            Eigen::Map<Vec<NX>> h_out(gains + 2 * NX * k + NX);
            h_out = rinv * FB;
            G.noalias() += FB * h_out.transpose();
            F.noalias() = SA.template block<NX, NX>(BR, 0) - FB * k_out.transpose();
        }
        if (k > 0) {
            /* P_0 is never used: the cost of dx0 is fixed. */
            P.noalias() = AtPA.template topRows<NX>() - AtPB.template head<NX>() * k_out.transpose();
            P.diagonal() += w;
            if constexpr (CONSTRAINED) {
                S.template block<NX, NX>(BR, 0) = F;
            }
        }
    }
    return MPC_OK;
}

/* The closed loop u_k = -k_k x_k - h_k^T mu from dx0: fills dU, returns x_N. */
template <int NX>
Vec<NX> forward(const stage_cache<NX> &cache, const double *gains, int N, bool constrained,
                const Vec<NX> &x0, const Vec<NX> &mu, double *dU)
{
    Vec<NX> x = x0;
    for (int k = 0; k < N; k++) {
        const double hmu = constrained ? Eigen::Map<const Vec<NX>>(gains + 2 * NX * k + NX).dot(mu) : 0.0;
        dU[k] = -Eigen::Map<const Vec<NX>>(gains + 2 * NX * k).dot(x) - hmu;
        const Vec<NX> xn = cache.PhiT(k).transpose() * x - hmu * cache.B(k);
        x = xn;
    }
    return x;
}

/*
 * The residuals of the refinement: z^T X_N by the adjoint of the closed loop (returned), and
 * when FWD also x_N of the closed loop from dx0 under mu (into @p xN). The two chains do not
 * depend on each other, so running them in one loop hides the latency of each; the adjoint's
 * arithmetic is the same either way, so Khat does not depend on whether dU was asked for.
 */
template <int NX, bool FWD>
RowV<NX> refine(const stage_cache<NX> &cache, const double *gains, int N, const Vec<NX> &x0,
                const Vec<NX> &mu, const Vec<NX> &z, const Mat<NX> &M, Vec<NX> &xN)
{
    Vec<NX> x = x0;
    Vec<NX> l = z;
    Vec<NX> acc = Vec<NX>::Zero();
    for (int j = 0; j < N; j++) {
        const int k = N - 1 - j;
        const double bl = cache.B(k).dot(l);
        acc += bl * Eigen::Map<const Vec<NX>>(gains + 2 * NX * k + NX);
        const Vec<NX> ln = cache.PhiT(k) * l;
        if constexpr (FWD) {
            const double hmu = Eigen::Map<const Vec<NX>>(gains + 2 * NX * j + NX).dot(mu);
            const Vec<NX> xn = cache.PhiT(j).transpose() * x - hmu * cache.B(j);
            x = xn;
        }
        l = ln;
    }
    xN = x;
    return l.transpose() - acc.transpose() * M;
}

template <int NX>
mpc_status solve(mpc *m, const mpc_problem *p, double *khat, double *dU, double *dx_N)
{
    const int N = m->N;
    const bool constrained = m->mpc_case != MPC_CASE_FREE_END;
    /* Per stage: the feedback row k_k, then h_k (the response to mu). */
    const double *gains = m->work;
    const Eigen::Map<const Vec<NX>> x0(p->dx0);
    const stage_cache<NX> cache(m);
    Mat<NX> F, G;
    const mpc_status st = constrained ? backward<NX, true>(m, p, F, G) : backward<NX, false>(m, p, F, G);
    if (st != MPC_OK) {
        return st;
    }
    Vec<NX> mu = Vec<NX>::Zero();
    RowV<NX> kh = Eigen::Map<const RowV<NX>>(gains);
    if (constrained) {
        if (!cholesky<NX>(G)) {
            return MPC_ERR_SINGULAR;
        }
        /*
         * mu = M dx0 with M = G_0^-1 F_0. G_0 is as ill-conditioned as the dense solver's
         * Q_N L^-1 Q_N^T (1e8 for the pendulum with the integrator and N = 8), and summed by the
         * recursion it loses more digits than the dense products do (1e-9 against 1e-10 of the
         * exact dU). So mu and Khat get one step of iterative refinement against the closed
         * loop itself: mu += G_0^-1 x_N(mu), with x_N simulated forward, and for Khat, whose
         * mu-part is h_0^T M, M += G_0^-1 X_N(M) seen through z = G_0^-1 h_0 only, so that
         * z^T X_N is one adjoint (vector) pass instead of n forward ones. Both vector passes
         * run interleaved in refine(); the error drops to 1e-13. Khat alone (the controller
         * asks for nothing else) needs only the adjoint.
         */
        Mat<NX> M = F;
        cholesky_solve<NX>(G, M);
        Vec<NX> z = Eigen::Map<const Vec<NX>>(gains + NX);
        cholesky_solve<NX>(G, z);
        kh.noalias() += Eigen::Map<const Vec<NX>>(gains + NX).transpose() * M;
        mu.noalias() = M * x0;
        Vec<NX> r;
        if (p->trajectory) {
            kh += refine<NX, true>(cache, gains, N, x0, mu, z, M, r);
            cholesky_solve<NX>(G, r);
            mu += r;
        } else {
            kh += refine<NX, false>(cache, gains, N, x0, mu, z, M, r);
        }
    }
    Eigen::Map<RowV<NX>> khat_out(khat);
    khat_out = kh;

    if (p->trajectory) {
        const Vec<NX> x = forward<NX>(cache, gains, N, constrained, x0, mu, dU);
        Eigen::Map<Vec<NX>> xN_out(dx_N);
        xN_out = x;
    }
    return MPC_OK;
}

} // namespace

#ifndef MPC_STRUCTURED_AVX2
size_t mpc_structured_work(int N, int nx)
{
    return mpc_round8(2 * static_cast<size_t>(nx) * static_cast<size_t>(N)) +
           stage_stride(nx) * static_cast<size_t>(N);
}

#endif

enum mpc_status MPC_STRUCTURED_SOLVE(struct mpc *m, const struct mpc_problem *p, double *khat,
                                     double *dU, double *dx_N)
{
    return m->nx == MPC_NX_MAX ? solve<5>(m, p, khat, dU, dx_N) : solve<4>(m, p, khat, dU, dx_N);
}
