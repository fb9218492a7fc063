/*
 * The dense MPC solver: Varga and Lantos (2005), section 2.3, written literally. It stacks the
 * prediction matrices P and Q of eq. 23-25, forms the normal equations
 * L = Q^T W Q + lambda I, and for the terminal constraint the multiplier
 * mu = (Q_N L^-1 Q_N^T)^-1 (P_N dx0 - Q_N L^-1 Q^T W P dx0). It is the reference the structured
 * solver is checked against; O(N^3) and O(N^2 n) memory, all of it laid out by mpc_create().
 *
 * Every matrix is an Eigen::Map over the work area and every product a lazy (coefficient-wise)
 * product, so that Eigen's blocked GEMM never asks the heap for a packing buffer.
 */
#include <cmath>

#include <Eigen/Core>

#include "mpc_internal.hpp"

namespace {

using MapM = Eigen::Map<Eigen::MatrixXd>;
using RowMajor4 = Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>;
using ConstVec4 = Eigen::Map<const Eigen::Vector4d>;

/* Where each buffer lives in the work area, in doubles from its start. */
struct layout {
    size_t Ak, Bk, P, Q, Qw, L, G, X, Y, S, R, K, end;
};

layout make_layout(int N, int nx)
{
    const size_t n = static_cast<size_t>(nx);
    const size_t h = static_cast<size_t>(N);
    layout l;
    size_t at = 0;
    auto take = [&at](size_t len) {
        const size_t here = at;
        at += mpc_round8(len);
        return here;
    };
    l.Ak = take(h * n * n);
    l.Bk = take(h * n);
    l.P = take(h * n * n);
    l.Q = take(h * n * h);
    l.Qw = take(h * n * h);
    l.L = take(h * h);
    l.G = take(h * n);
    l.X = take(h * n);
    l.Y = take(h * n);
    l.S = take(n * n);
    l.R = take(n * n);
    l.K = take(h * n);
    l.end = at;
    return l;
}

/*
 * In-place lower Cholesky factor of the symmetric @p M (only its lower triangle is read).
 * @return false if a pivot falls under MPC_PIVOT_REL of its diagonal entry
 */
bool cholesky(MapM M)
{
    const Eigen::Index n = M.rows();
    for (Eigen::Index j = 0; j < n; j++) {
        double d = M(j, j);
        const double pivot_floor = MPC_PIVOT_REL * d;
        for (Eigen::Index k = 0; k < j; k++) {
            d -= M(j, k) * M(j, k);
        }
        if (!(d > pivot_floor) || !(d > 0.0)) {
            return false;
        }
        d = std::sqrt(d);
        M(j, j) = d;
        for (Eigen::Index i = j + 1; i < n; i++) {
            double v = M(i, j);
            for (Eigen::Index k = 0; k < j; k++) {
                v -= M(i, k) * M(j, k);
            }
            M(i, j) = v / d;
        }
    }
    return true;
}

/* Overwrites @p X with (C C^T)^-1 X for the factor C that cholesky() left in @p C. */
void cholesky_solve(const MapM &C, MapM X)
{
    const Eigen::Index n = C.rows();
    for (Eigen::Index c = 0; c < X.cols(); c++) {
        for (Eigen::Index i = 0; i < n; i++) {
            double v = X(i, c);
            for (Eigen::Index k = 0; k < i; k++) {
                v -= C(i, k) * X(k, c);
            }
            X(i, c) = v / C(i, i);
        }
        for (Eigen::Index i = n - 1; i >= 0; i--) {
            double v = X(i, c);
            for (Eigen::Index k = i + 1; k < n; k++) {
                v -= C(k, i) * X(k, c);
            }
            X(i, c) = v / C(i, i);
        }
    }
}

} // namespace

size_t mpc_dense_work(int N, int nx)
{
    return make_layout(N, nx).end;
}

enum mpc_status mpc_dense_solve(struct mpc *m, const struct mpc_problem *p, double *khat,
                                double *dU, double *dx_N)
{
    const int N = m->N;
    const int n = m->nx;
    const layout l = make_layout(N, n);
    double *w = m->work;
    const bool constrained = m->mpc_case != MPC_CASE_FREE_END;

    /* The (augmented) model of each stage, column-major n x n, eq. 21 and 29. */
    for (int k = 0; k < N; k++) {
        MapM Ak(w + l.Ak + static_cast<size_t>(k) * n * n, n, n);
        MapM Bk(w + l.Bk + static_cast<size_t>(k) * n, n, 1);
        RowMajor4 A4(p->A + 16 * k);
        ConstVec4 B4(p->B + 4 * k);
        Ak.setZero();
        Ak.topLeftCorner<4, 4>() = A4;
        Bk.topRows<4>() = B4;
        if (n == MPC_NX_MAX) {
            Ak.block<1, 4>(4, 0) = p->T * A4.row(0);
            Ak(4, 4) = 1.0;
            Bk(4, 0) = p->T * B4(0);
        }
    }

    /*
     * Block row i (i = 1..N) of P is A_{i-1}..A_0; block (i, j) of Q is A_{i-1}..A_{j+1} B_j
     * for j < i and zero above the block diagonal (eq. 23).
     */
    MapM P(w + l.P, N * n, n);
    MapM Q(w + l.Q, N * n, N);
    Q.setZero();
    for (int i = 0; i < N; i++) {
        MapM Ai(w + l.Ak + static_cast<size_t>(i) * n * n, n, n);
        MapM Bi(w + l.Bk + static_cast<size_t>(i) * n, n, 1);
        if (i == 0) {
            P.topRows(n) = Ai;
        } else {
            P.middleRows(i * n, n).noalias() = Ai.lazyProduct(P.middleRows((i - 1) * n, n));
            Q.block(i * n, 0, n, i).noalias() = Ai.lazyProduct(Q.block((i - 1) * n, 0, n, i));
        }
        Q.block(i * n, i, n, 1) = Bi;
    }

    /* Qw = W Q with W = diag(weights) repeated over the horizon. */
    MapM Qw(w + l.Qw, N * n, N);
    for (int i = 0; i < N * n; i++) {
        Qw.row(i) = p->w[i % n] * Q.row(i);
    }
    MapM L(w + l.L, N, N);
    L.noalias() = Q.transpose().lazyProduct(Qw);
    L.diagonal().array() += p->lambda;
    MapM G(w + l.G, N, n);
    G.noalias() = Qw.transpose().lazyProduct(P);

    if (!cholesky(L)) {
        return MPC_ERR_SINGULAR;
    }
    /* X = L^-1 Q^T W P: the free-end gain (case 1, eq. 26) and a part of the others. */
    MapM X(w + l.X, N, n);
    X = G;
    cholesky_solve(L, X);
    MapM K(w + l.K, N, n);
    if (!constrained) {
        K = X;
    } else {
        const auto QN = Q.bottomRows(n);
        const auto PN = P.bottomRows(n);
        MapM Y(w + l.Y, N, n);
        Y = QN.transpose();
        cholesky_solve(L, Y);
        MapM S(w + l.S, n, n);
        S.noalias() = QN.lazyProduct(Y);
        MapM R(w + l.R, n, n);
        R.noalias() = PN - QN.lazyProduct(X);
        if (!cholesky(S)) {
            return MPC_ERR_SINGULAR;
        }
        /* mu = S^-1 R dx0 (eq. 27-28), so dU = -(X + Y S^-1 R) dx0. */
        cholesky_solve(S, R);
        K.noalias() = X + Y.lazyProduct(R);
    }

    Eigen::Map<const Eigen::VectorXd> x0(p->dx0, n);
    Eigen::Map<Eigen::VectorXd> u(dU, N);
    Eigen::Map<Eigen::VectorXd> xN(dx_N, n);
    u.noalias() = -K.lazyProduct(x0);
    Eigen::Map<Eigen::VectorXd> kh(khat, n);
    kh = K.row(0).transpose();
    xN.noalias() = P.bottomRows(n).lazyProduct(x0) + Q.bottomRows(n).lazyProduct(u);
    return MPC_OK;
}
