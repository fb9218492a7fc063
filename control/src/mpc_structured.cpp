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
 * the dense solver's Q_N L^-1 Q_N^T). Keeping W in P_N costs nothing under x_N = 0 and keeps
 * r_{N-1} = B^T W B > 0 when lambda = 0 (cases 1 and 2).
 */
#include <cmath>

#include <Eigen/Core>
#include <Eigen/Cholesky>

#include "mpc_internal.hpp"

namespace {

template <int NX> using Mat = Eigen::Matrix<double, NX, NX>;
template <int NX> using Vec = Eigen::Matrix<double, NX, 1>;
template <int NX> using RowV = Eigen::Matrix<double, 1, NX>;

/* The model of stage k, augmented for case 4 (eq. 29). */
template <int NX> inline void stage(const mpc_problem *p, int k, Mat<NX> &A, Vec<NX> &B);

template <> inline void stage<4>(const mpc_problem *p, int k, Mat<4> &A, Vec<4> &B)
{
    A = Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(p->A + 16 * k);
    B = Eigen::Map<const Eigen::Vector4d>(p->B + 4 * k);
}

template <> inline void stage<5>(const mpc_problem *p, int k, Mat<5> &A, Vec<5> &B)
{
    const Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> A4(p->A + 16 * k);
    const Eigen::Map<const Eigen::Vector4d> B4(p->B + 4 * k);
    A.template topLeftCorner<4, 4>() = A4;
    A.template topRightCorner<4, 1>().setZero();
    A.template block<1, 4>(4, 0) = p->T * A4.row(0);
    A(4, 4) = 1.0;
    B.template head<4>() = B4;
    B(4) = p->T * B4(0);
}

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

template <int NX> void cholesky_solve(const Mat<NX> &C, Vec<NX> &x)
{
    for (int i = 0; i < NX; i++) {
        double v = x(i);
        for (int k = 0; k < i; k++) {
            v -= C(i, k) * x(k);
        }
        x(i) = v / C(i, i);
    }
    for (int i = NX - 1; i >= 0; i--) {
        double v = x(i);
        for (int k = i + 1; k < NX; k++) {
            v -= C(k, i) * x(k);
        }
        x(i) = v / C(i, i);
    }
}

template <int NX>
mpc_status solve(mpc *m, const mpc_problem *p, double *khat, double *dU, double *dx_N)
{
    const int N = m->N;
    const bool constrained = m->mpc_case != MPC_CASE_FREE_END;
    /* Per stage: the feedback row k_k, then h_k (the response to mu). */
    double *gains = m->work;
    const Eigen::Map<const Vec<NX>> w(p->w);
    const Eigen::Map<const Vec<NX>> x0(p->dx0);

    Mat<NX> P = w.asDiagonal();
    Mat<NX> F = Mat<NX>::Identity();
    Mat<NX> G = Mat<NX>::Zero();
    Mat<NX> A;
    Vec<NX> B;
    for (int k = N - 1; k >= 0; k--) {
        stage<NX>(p, k, A, B);
        const Vec<NX> PB = P * B;
        const double bpb = B.dot(PB);
        const double r = p->lambda + bpb;
        /* r is a sum of non-negative terms; relative to them it must not vanish. */
        if (!(r > MPC_PIVOT_REL * (p->lambda + B.squaredNorm() * P.diagonal().maxCoeff()))) {
            return MPC_ERR_SINGULAR;
        }
        const double rinv = 1.0 / r;
        const RowV<NX> bpa = PB.transpose() * A;
        const RowV<NX> kk = rinv * bpa;
        Eigen::Map<RowV<NX>> k_out(gains + 2 * NX * k);
        k_out = kk;
        if (constrained) {
            const Vec<NX> FB = F * B;
            const Vec<NX> h = rinv * FB;
            Eigen::Map<Vec<NX>> h_out(gains + 2 * NX * k + NX);
            h_out = h;
            G.noalias() += FB * h.transpose();
            const Mat<NX> FA = F * A;
            F.noalias() = FA - FB * kk;
        }
        if (k > 0) {
            /* P_0 is never used: the cost of dx0 is fixed. */
            const Mat<NX> PA = P * A;
            P.noalias() = A.transpose() * PA;
            P.noalias() -= bpa.transpose() * kk;
            P.diagonal() += w;
        }
    }

    Vec<NX> mu = Vec<NX>::Zero();
    RowV<NX> kh = Eigen::Map<const RowV<NX>>(gains);
    if (constrained) {
        if (!cholesky<NX>(G)) {
            return MPC_ERR_SINGULAR;
        }
        mu.noalias() = F * x0;
        cholesky_solve<NX>(G, mu);
        /* du_0 = -(k_0 + h_0^T G_0^-1 F_0) dx0. */
        Vec<NX> g = Eigen::Map<const Vec<NX>>(gains + NX);
        cholesky_solve<NX>(G, g);
        kh.noalias() += g.transpose() * F;
    }
    Eigen::Map<RowV<NX>> khat_out(khat);
    khat_out = kh;

    Vec<NX> x = x0;
    for (int k = 0; k < N; k++) {
        stage<NX>(p, k, A, B);
        const double u = -Eigen::Map<const RowV<NX>>(gains + 2 * NX * k).dot(x) -
                         (constrained ? Eigen::Map<const Vec<NX>>(gains + 2 * NX * k + NX).dot(mu)
                                      : 0.0);
        dU[k] = u;
        const Vec<NX> xn = A * x + B * u;
        x = xn;
    }
    Eigen::Map<Vec<NX>> xN_out(dx_N);
    xN_out = x;
    return MPC_OK;
}

} // namespace

size_t mpc_structured_work(int N, int nx)
{
    return 2 * static_cast<size_t>(nx) * static_cast<size_t>(N);
}

enum mpc_status mpc_structured_solve(struct mpc *m, const struct mpc_problem *p, double *khat,
                                     double *dU, double *dx_N)
{
    return m->nx == MPC_NX_MAX ? solve<5>(m, p, khat, dU, dx_N) : solve<4>(m, p, khat, dU, dx_N);
}
