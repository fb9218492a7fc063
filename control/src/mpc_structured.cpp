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
#include <cstring>

#if defined(MPC_STRUCTURED_AVX512)
/* The AVX-512 build (mpc_structured_avx512.cpp), with a namespace of its own like AVX2's. */
#define Eigen pendulum_eigen_avx512
#define MPC_STRUCTURED_SOLVE mpc_structured_solve_avx512
#elif defined(MPC_STRUCTURED_AVX2)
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
    /* NX divisions instead of two per entry of X. */
    double dinv[NX];
    for (int i = 0; i < NX; i++) {
        dinv[i] = 1.0 / C(i, i);
    }
    for (int c = 0; c < X.cols(); c++) {
        for (int i = 0; i < NX; i++) {
            double v = X(i, c);
            for (int k = 0; k < i; k++) {
                v -= C(i, k) * X(k, c);
            }
            X(i, c) = v * dinv[i];
        }
        for (int i = NX - 1; i >= 0; i--) {
            double v = X(i, c);
            for (int k = i + 1; k < NX; k++) {
                v -= C(k, i) * X(k, c);
            }
            X(i, c) = v * dinv[i];
        }
    }
}

/*
 * Columns of the backward pass as GCC vectors of 4 doubles, and 4 + 4 (5 used, the rest kept
 * zero) with the integrator. The compiler maps them onto the target's registers (two SSE2
 * registers or one AVX register for 4 doubles), so that all builds share this source.
 */
typedef double col4 __attribute__((vector_size(32)));

/*
 * A column of 5 as two packets of 4 (the second holds the integrator's row and three zeros):
 * a vector of 8 doubles would do the same with AVX-512, but GCC lowers it badly for AVX2.
 */
struct col5 {
    col4 lo, hi;
    double operator[](int i) const { return i < 4 ? lo[i] : hi[i - 4]; }
    void set(int i, double v)
    {
        if (i < 4) {
            lo[i] = v;
        } else {
            hi[i - 4] = v;
        }
    }
};
inline col5 operator+(const col5 &x, const col5 &y) { return {x.lo + y.lo, x.hi + y.hi}; }
inline col5 operator-(const col5 &x, const col5 &y) { return {x.lo - y.lo, x.hi - y.hi}; }
inline col5 operator*(const col5 &x, const col5 &y) { return {x.lo * y.lo, x.hi * y.hi}; }
inline col5 operator*(const col5 &x, double s) { return {x.lo * s, x.hi * s}; }
inline col5 operator*(double s, const col5 &x) { return {x.lo * s, x.hi * s}; }
inline col5 &operator+=(col5 &x, const col5 &y)
{
    x = x + y;
    return x;
}

template <int NX> struct column;
template <> struct column<4> {
    typedef col4 type;
};
template <> struct column<5> {
    typedef col5 type;
};
template <int NX> using col = typename column<NX>::type;

template <int NX> inline __attribute__((always_inline)) col<NX> col_load(const double *v)
{
    col<NX> c = {};
    std::memcpy(&c, v, NX * sizeof(double));
    return c;
}

template <int NX> inline __attribute__((always_inline)) void col_store(double *v, const col<NX> &c)
{
    std::memcpy(v, &c, NX * sizeof(double));
}

inline void col_set(col4 &c, int i, double v) { c[i] = v; }
inline void col_set(col5 &c, int i, double v) { c.set(i, v); }
template <typename C> C widen(const col4 &v, double t);
/* (v, t) */
template <> inline __attribute__((always_inline)) col5 widen<col5>(const col4 &v, double t)
{
    return {v, col4{t, 0.0, 0.0, 0.0}};
}

/* sum_l C[l] s[l] over 4 terms, added pairwise so that the chain through C is two deep. */
template <typename C> inline __attribute__((always_inline)) C combine4(const C *c, const double *s)
{
    return (c[0] * s[0] + c[1] * s[1]) + (c[2] * s[2] + c[3] * s[3]);
}

/* sum_l C[l] x[l] with the multipliers taken from the lanes of x. */
template <int NX> inline __attribute__((always_inline)) col<NX> combine_lanes(const col<NX> *C, const col<NX> &x)
{
    if constexpr (NX == 4) {
        return (C[0] * x[0] + C[1] * x[1]) + (C[2] * x[2] + C[3] * x[3]);
    } else {
        return ((C[0] * x[0] + C[1] * x[1]) + (C[2] * x[2] + C[3] * x[3])) + C[4] * x[4];
    }
}

/*
 * Stage k of the model as the backward pass reads it: the rows of A_k as the columns of A_k^T,
 * and B_k, augmented for case 4 (eq. 29), and the products S A_k and S B_k for columns S. The
 * augmented A_k is L diag(A_k, 1) with L = I + T e_5 e_1^T, so S A_k is (S L) diag(A_k, 1), where
 * S L only adds T times the fifth column of S to the first, and S B_k is (S L) (B_k, 0).
 */
template <int NX> struct stage_cols {
    typedef col<NX> C;
    const double *A4;
    const double *B4;
    double T;
    C at[NX];
    C bc;
    col4 raw; /* the sum of A_k's rows and B_k: finite if and only if all of them are (or overflow) */
    inline __attribute__((always_inline)) stage_cols(const mpc_problem *p, int k)
        : A4(p->A + 16 * k), B4(p->B + 4 * k), T(p->T)
    {
        if constexpr (NX == 4) {
#pragma GCC unroll 4
            for (int i = 0; i < 4; i++) {
                at[i] = col_load<4>(A4 + 4 * i);
            }
            bc = col_load<4>(B4);
            raw = ((at[0] + at[1]) + (at[2] + at[3])) + bc;
        } else {
            col4 r4[4];
#pragma GCC unroll 4
            for (int i = 0; i < 4; i++) {
                r4[i] = col_load<4>(A4 + 4 * i);
                at[i] = widen<C>(r4[i], 0.0);
            }
            at[4] = widen<C>(T * r4[0], 1.0);
            const col4 b4 = col_load<4>(B4);
            bc = widen<C>(b4, T * B4[0]);
            raw = ((r4[0] + r4[1]) + (r4[2] + r4[3])) + b4;
        }
    }
    /* out = S A_k, column by column. */
    inline __attribute__((always_inline)) void times_A(const C *S, C *out) const
    {
        const C *Sx = S;
        C SL[4];
        if constexpr (NX == 5) {
            SL[0] = S[0] + S[4] * T;
            SL[1] = S[1];
            SL[2] = S[2];
            SL[3] = S[3];
            Sx = SL;
            out[4] = S[4];
        }
#pragma GCC unroll 4
        for (int j = 0; j < 4; j++) {
            const double m[4] = {A4[j], A4[4 + j], A4[8 + j], A4[12 + j]};
            out[j] = combine4(Sx, m);
        }
    }
    /* S B_k. */
    inline __attribute__((always_inline)) C times_B(const C *S) const
    {
        if constexpr (NX == 5) {
            const C SL[4] = {S[0] + S[4] * T, S[1], S[2], S[3]};
            return combine4(SL, B4);
        } else {
            return combine4(S, B4);
        }
    }
};

/* The sum of the lanes, added pairwise. */
inline __attribute__((always_inline)) double hsum(const col4 &v) { return (v[0] + v[1]) + (v[2] + v[3]); }
inline __attribute__((always_inline)) double hsum(const col5 &v) { return hsum(v.lo) + v.hi[0]; }

/*
 * The backward pass, column by column. With X = W + A^T P A and g = A^T P B of the stage
 * after, P = X - g g^T / r', and a stage is
 *   r = lambda + B^T X B - (B^T g)^2 / r',   PA = P A, FA = F A, PB = P B, FB = F B,
 *   k = (A^T P B)^T / r, h = F B / r, X <- W + A^T (P A), g <- A^T P B,
 *   F <- F A - (F B) k,   G += (F B) h^T,
 * which is the recursion of the file comment with the rank-one update of P deferred to the
 * next stage: r waits for r' and for X, never for the P made from r', so the divisions of two
 * stages overlap with the products between them. The products whose right operand is A_k
 * take its entries from memory; A^T (P A) takes the lanes of P A.
 */
template <int NX, bool CONSTRAINED>
mpc_status backward(mpc *m, const mpc_problem *p, Mat<NX> &Fout, Mat<NX> &Gout)
{
    typedef col<NX> C;
    double *gains = m->work;
    const stage_cache<NX> cache(m);
    C W[NX], X[NX], F[NX], G[NX];
    C g = {};
    double rinv_next = 0.0;
    col4 seen = {0.0, 0.0, 0.0, 0.0};
#pragma GCC unroll 5
    for (int j = 0; j < NX; j++) {
        W[j] = C{};
        col_set(W[j], j, p->w[j]);
        X[j] = W[j];
        F[j] = C{};
        col_set(F[j], j, 1.0);
        G[j] = C{};
    }
    for (int k = m->N - 1; k >= 0; k--) {
        const stage_cols<NX> st(p, k);
        seen += st.raw;
        C P[NX];
#pragma GCC unroll 5
        for (int j = 0; j < NX; j++) {
            P[j] = X[j] - (g * g[j]) * rinv_next;
        }
        const C Xb = st.times_B(X);
        const double gb = hsum(st.bc * g);
        const double r = (p->lambda + hsum(st.bc * Xb)) - gb * (gb * rinv_next);
        double pmax = P[0][0];
#pragma GCC unroll 5
        for (int i = 1; i < NX; i++) {
            pmax = P[i][i] > pmax ? P[i][i] : pmax;
        }
        /* r is a sum of non-negative terms; relative to them it must not vanish. */
        if (!(r > MPC_PIVOT_REL * (p->lambda + hsum(st.bc * st.bc) * pmax))) {
            return MPC_ERR_SINGULAR;
        }
        const double rinv = 1.0 / r;
        C PA[NX], FA[NX];
        st.times_A(P, PA);
        if constexpr (CONSTRAINED) {
            st.times_A(F, FA);
        }
        const C AtPB = combine_lanes<NX>(st.at, st.times_B(P));
        const C kv = rinv * AtPB;
        col_store<NX>(gains + 2 * NX * k, kv);
#pragma GCC unroll 5
        for (int i = 0; i < NX; i++) {
            col_store<NX>(cache.base + stage_stride(NX) * k + NX * i, st.at[i] - kv * st.bc[i]);
        }
        col_store<NX>(cache.base + stage_stride(NX) * k + NX * NX, st.bc);
        if constexpr (CONSTRAINED) {
            const C FB = st.times_B(F);
            const C h = rinv * FB;
            col_store<NX>(gains + 2 * NX * k + NX, h);
#pragma GCC unroll 5
            for (int j = 0; j < NX; j++) {
                G[j] += FB * h[j];
                F[j] = FA[j] - FB * kv[j];
            }
        }
        /* P_0 is never used: the cost of dx0 is fixed. */
#pragma GCC unroll 5
        for (int j = 0; j < NX; j++) {
            X[j] = combine_lanes<NX>(st.at, PA[j]) + W[j];
        }
        g = AtPB;
        rinv_next = rinv;
    }
    /* mpc_solve() leaves the check of A and B to this pass, which reads them anyway; x - x is
     * zero exactly for a finite x. An overflowing sum of finite inputs is reported too: their
     * products overflow as well. */
    const col4 z = seen - seen;
    if (!(z[0] == 0.0 && z[1] == 0.0 && z[2] == 0.0 && z[3] == 0.0)) {
        return MPC_ERR_NONFINITE;
    }
    if constexpr (CONSTRAINED) {
#pragma GCC unroll 5
        for (int j = 0; j < NX; j++) {
            col_store<NX>(Fout.data() + NX * j, F[j]);
            col_store<NX>(Gout.data() + NX * j, G[j]);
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

#if !defined(MPC_STRUCTURED_AVX2) && !defined(MPC_STRUCTURED_AVX512)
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
