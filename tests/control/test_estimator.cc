// The estimator against a simulated plant with quantised encoders: the EKF's velocities are
// much better than one-period differences of the counts, also on a mismatched plant.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "pendulum/estimator.h"

namespace {

const double kCart = 22.75e-6;
const double kRod = 2.0 * M_PI / 4096.0;

// The PS600's Q8 card, whose encoders the test plant quantises with kCart and kRod.
const q8_config *default_q8()
{
    static q8_config q8;
    q8_config_default(&q8);
    return &q8;
}

double quantise(double v, double count) { return std::floor(v / count) * count; }

struct Errors {
    double rms_v1, rms_v2, rms_diff_v1, rms_diff_v2, rms_q2;
};

// A swinging rod driven by a force of a few frequencies, plant at 1 kHz, estimator at 200 Hz.
Errors run(const model_params &plant, const est_config &c, double seconds)
{
    model_params nominal;
    model_params_default(&nominal);
    est e;
    EXPECT_EQ(est_init(&e, &c, &nominal), nullptr);
    double x[4] = {0.0, M_PI, 0.0, 0.0};
    est_reset(&e, x);
    double u = 0.0, prev_q1 = quantise(x[0], kCart), prev_q2 = quantise(x[1], kRod);
    double s1 = 0, s2 = 0, d1 = 0, d2 = 0, sq = 0;
    int n = 0;
    const int steps = (int)std::lround(seconds / c.Tc);
    for (int k = 0; k < steps; k++) {
        const double t = k * c.Tc;
        for (int i = 0; i < 5; i++) {
            model_rk4_step(&plant, x, u, c.Tc / 5);
        }
        const double q1 = quantise(x[0], kCart), q2 = quantise(x[1], kRod);
        double xh[4];
        est_update(&e, q1, q2, u, xh);
        if (t > 1.0) {  // after the initial transient
            s1 += (xh[2] - x[2]) * (xh[2] - x[2]);
            s2 += (xh[3] - x[3]) * (xh[3] - x[3]);
            const double v1 = (q1 - prev_q1) / c.Tc, v2 = (q2 - prev_q2) / c.Tc;
            d1 += (v1 - x[2]) * (v1 - x[2]);
            d2 += (v2 - x[3]) * (v2 - x[3]);
            sq += (xh[1] - x[1]) * (xh[1] - x[1]);
            n++;
        }
        prev_q1 = q1;
        prev_q2 = q2;
        // The next period's force, with a centring term so the cart stays near the middle.
        u = 12.0 * std::sin(2.0 * M_PI * 0.7 * t) + 6.0 * std::sin(2.0 * M_PI * 2.3 * t) -
            20.0 * x[0] - 10.0 * x[2];
    }
    return {std::sqrt(s1 / n), std::sqrt(s2 / n), std::sqrt(d1 / n), std::sqrt(d2 / n),
            std::sqrt(sq / n)};
}

}  // namespace

TEST(Estimator, KalmanBeatsDifferencesOnNominalPlant)
{
    model_params p;
    model_params_default(&p);
    est_config c;
    est_config_default(&c, default_q8());
    const Errors er = run(p, c, 10.0);
    std::printf("EKF nominal: rms q1dot %.4f m/s q2dot %.4f rad/s (differences %.4f, %.4f)\n",
                er.rms_v1, er.rms_v2, er.rms_diff_v1, er.rms_diff_v2);
    EXPECT_LT(er.rms_v2, 0.05);
    EXPECT_LT(er.rms_v1, 0.005);
    EXPECT_LT(er.rms_v2, 0.3 * er.rms_diff_v2);
    EXPECT_LT(er.rms_v1, 0.5 * er.rms_diff_v1);
    EXPECT_LT(er.rms_q2, 2.0 * kRod);
}

TEST(Estimator, KalmanOnMismatchedPlant)
{
    model_params p;
    model_params_default(&p);
    p.m1 *= 1.2;
    p.fc = 2.0;
    p.fc_vel = 0.01;
    est_config c;
    est_config_default(&c, default_q8());
    const Errors er = run(p, c, 10.0);
    std::printf("EKF mismatched: rms q1dot %.4f m/s q2dot %.4f rad/s (differences %.4f, %.4f)\n",
                er.rms_v1, er.rms_v2, er.rms_diff_v1, er.rms_diff_v2);
    EXPECT_LT(er.rms_v2, 0.5 * er.rms_diff_v2);
    EXPECT_LT(er.rms_v2, 0.15);
}

TEST(Estimator, DifferentiatorBeatsRawDifferences)
{
    model_params p;
    model_params_default(&p);
    est_config c;
    est_config_default(&c, default_q8());
    c.kind = EST_DIFFERENTIATOR;
    const Errors er = run(p, c, 10.0);
    std::printf("differentiator: rms q1dot %.4f m/s q2dot %.4f rad/s (differences %.4f, %.4f)\n",
                er.rms_v1, er.rms_v2, er.rms_diff_v1, er.rms_diff_v2);
    EXPECT_LT(er.rms_v2, er.rms_diff_v2);
}

TEST(Estimator, ConfigCheck)
{
    model_params p;
    model_params_default(&p);
    est_config c;
    est_config_default(&c, default_q8());
    est e;
    EXPECT_EQ(est_init(&e, &c, &p), nullptr);
    est_config bad = c;
    bad.Tc = -1.0;
    EXPECT_NE(est_init(&e, &bad, &p), nullptr);
    bad = c;
    bad.diff_cutoff_hz = 500.0;
    EXPECT_NE(est_init(&e, &bad, &p), nullptr);
    bad = c;
    bad.meas_std_q2 = 0.0;
    EXPECT_NE(est_init(&e, &bad, &p), nullptr);
}

// An estimator of the given kind with the default settings, on the default model.
struct DefaultEst {
    model_params p;
    est_config c;
    est e;
    explicit DefaultEst(est_kind kind = EST_KALMAN)
    {
        model_params_default(&p);
        est_config_default(&c, default_q8());
        c.kind = kind;
        EXPECT_EQ(est_init(&e, &c, &p), nullptr);
    }
};

TEST(Estimator, ResetAndNoNan)
{
    DefaultEst d;
    est &e = d.e;
    const double x0[4] = {0.1, 0.2, 0.0, 0.0};
    est_reset(&e, x0);
    double xh[4];
    est_update(&e, 0.1, 0.2, 0.0, xh);
    EXPECT_NEAR(xh[0], 0.1, 1e-4);
    EXPECT_NEAR(xh[1], 0.2, 1e-3);
    est_update(&e, 0.1, NAN, 0.0, xh);
    for (double v : xh) {
        EXPECT_TRUE(std::isfinite(v));
    }
}

// A gap of 20 periods (a stalled loop, or lost samples) while the plant swings under a force
// the filter does not see: the filter's uncertainty must grow across the gap, so that the
// first samples after it pull the velocities back quickly.
TEST(Estimator, KalmanRecoversAfterAGap)
{
    DefaultEst d;
    est &e = d.e;
    const est_config &c = d.c;
    const model_params &p = d.p;
    double x[4] = {0.0, M_PI - 1.0, 0.0, 0.0};  // released 1 rad from hanging
    est_reset(&e, x);
    double xh[4];
    double p_before = 0.0, err_after = 0.0;
    for (int k = 0; k < 260; k++) {
        const double t = k * c.Tc;
        const double u_true = k >= 200 && k < 220 ? 8.0 * std::sin(2.0 * M_PI * 3.0 * t) : 0.0;
        for (int i = 0; i < 5; i++) {
            model_rk4_step(&p, x, u_true, c.Tc / 5);
        }
        if (k == 199) {
            p_before = EST_P(&e, 1, 1);
        }
        if (k >= 200 && k < 220) {
            est_update(&e, NAN, NAN, 0.0, xh);  // the filter believes the force stayed 0
        } else {
            est_update(&e, quantise(x[0], kCart), quantise(x[1], kRod), 0.0, xh);
        }
        if (k == 219) {
            EXPECT_GT(EST_P(&e, 1, 1), 10.0 * p_before) << "the angle's variance did not grow in the gap";
        }
        if (k >= 230) {  // from 50 ms after the gap
            err_after = std::fmax(err_after, std::fabs(xh[3] - x[3]) + std::fabs(xh[2] - x[2]));
        }
    }
    std::printf("velocity error from 50 ms after a 100 ms gap: %.4f (q1dot + q2dot)\n", err_after);
    EXPECT_LT(err_after, 0.025);  // 0.029 when the covariance stood still in the gap
}

// The filtered differentiator over a gap: the difference spans the whole gap, not one period.
TEST(Estimator, DifferentiatorAcrossAGap)
{
    DefaultEst d(EST_DIFFERENTIATOR);
    est &e = d.e;
    const est_config &c = d.c;
    const double w = 2.0, v = 0.3;  // rod turning at 2 rad/s, cart moving at 0.3 m/s
    double x0[4] = {0.0, 0.0, 0.0, 0.0};
    est_reset(&e, x0);
    double xh[4];
    for (int k = 1; k <= 100; k++) {
        est_update(&e, v * k * c.Tc, w * k * c.Tc, 0.0, xh);
    }
    for (int k = 101; k <= 105; k++) {
        est_update(&e, NAN, NAN, 0.0, xh);
    }
    est_update(&e, v * 106 * c.Tc, w * 106 * c.Tc, 0.0, xh);
    EXPECT_NEAR(xh[3], w, 0.02 * w);
    EXPECT_NEAR(xh[2], v, 0.02 * v);
}

namespace {

// exp(M h) for n x n M (row-major) by scaling and squaring of a 30-term Taylor series: a
// reference propagation that shares nothing with the estimator's own second-order transition.
std::vector<double> expm(const std::vector<double> &M, int n, double h)
{
    const int squarings = 6;
    const double s = h / (1 << squarings);
    std::vector<double> E(n * n, 0.0), term(n * n, 0.0), next(n * n);
    for (int i = 0; i < n; i++) {
        E[i * n + i] = 1.0;
        term[i * n + i] = 1.0;
    }
    for (int k = 1; k <= 30; k++) {
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) {
                double v = 0.0;
                for (int l = 0; l < n; l++) {
                    v += term[i * n + l] * M[l * n + j];
                }
                next[i * n + j] = v * s / k;
            }
        }
        term = next;
        for (int i = 0; i < n * n; i++) {
            E[i] += term[i];
        }
    }
    for (int q = 0; q < squarings; q++) {
        std::vector<double> sq(n * n);
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) {
                double v = 0.0;
                for (int l = 0; l < n; l++) {
                    v += E[i * n + l] * E[l * n + j];
                }
                sq[i * n + j] = v;
            }
        }
        E = sq;
    }
    return E;
}

}  // namespace

// The time update of the covariance, P+ = F P F' + Q, against F = exp(A Tc) with A the
// Jacobian of the filter's model at the start of the period, to 0.1 % of P+ (the estimator's own
// comment: a first-order F alone is a few per cent off, because of the rod's 4.4 rad/s pole over
// 5 ms). With the disturbance estimated A is 6 x 6: the bias b enters the accelerations as the
// force does (B), the Coulomb level fc as -tanh(q1dot / fc_vel) B, and both are constant. Q is
// the piecewise-constant acceleration noise and the random walks of b and fc, the same in both;
// a fully correlated P makes F's error show in every entry.
TEST(Estimator, CovariancePredictionMatchesMatrixExponential)
{
    const int n = EST_NS;
    for (int disturbance : {0, 1}) {
        model_params p;
        model_params_default(&p);
        p.fc = 1.5;  // the level the filter starts from, and predicts with
        est_config c;
        est_config_default(&c, default_q8());
        c.disturbance = disturbance;
        // The transition F is under test: the unknown-force noise along B (its own term of Q) is
        // left out here, so that Q is the acceleration noise and the random walks alone.
        c.force_std = 0.0;
        const double h = c.Tc;
        // The cart sliding (at rest the smoothed friction is a stiff damper, 150 /s here, which a
        // second-order F over 5 ms follows to 1 % only: the state itself is RK4's).
        const double states[][4] = {{0.0, 0.02, 0.1, -0.3},
                                    {0.1, M_PI - 0.4, -0.5, 3.0},
                                    {-0.2, 1.2, 0.8, -6.0}};
        const double u = 4.0, bias = -0.7;
        double worst = 0.0;
        // Two shapes of P: dense with strong correlations, and diagonal with a well-known cart
        // and an uncertain rod, where the cart's row of F gets its coupling to the rod angle
        // only from the second-order term (A(0,1) = 0, A^2(0,1) = A(2,1)).
        struct Shape {
            double sd[EST_NS], corr;
        };
        const Shape shapes[] = {{{1e-3, 3e-3, 2e-2, 6e-2, 0.5, 0.8}, 0.6},
                                {{1e-6, 1e-2, 1e-4, 1e-2, 1.0, 2.0}, 0.0}};
        const int m = disturbance ? n : MODEL_NX;  // the states the filter carries
        for (const auto &x0 : states) {
            for (const Shape &sh : shapes) {
                est e;
                ASSERT_EQ(est_init(&e, &c, &p), nullptr);
                est_reset(&e, x0);
                if (disturbance) {
                    e.d[0] = bias;
                }
                for (int i = 0; i < n; i++) {
                    for (int j = 0; j < n; j++) {
                        EST_P(&e, i, j) = i < m && j < m ? sh.sd[i] * sh.sd[j] *
                                                               (i == j ? 1.0 : sh.corr)
                                                         : 0.0;
                    }
                }
                std::vector<double> P0(e.P, e.P + n * n), A(n * n, 0.0);
                double A4[16], B4[4];
                model_jacobians(&p, x0, u + e.d[0], A4, B4, nullptr);
                for (int i = 0; i < 4; i++) {
                    for (int j = 0; j < 4; j++) {
                        A[i * n + j] = A4[i * 4 + j];
                    }
                }
                if (disturbance) {
                    const double th = std::tanh(x0[2] / p.fc_vel);
                    for (int i = 2; i < 4; i++) {
                        A[i * n + EST_BIAS] = B4[i];
                        A[i * n + EST_FRICTION] = -th * B4[i];
                    }
                }
                const std::vector<double> F = expm(A, n, h);
                double xh[4];
                est_update(&e, NAN, NAN, u, xh);  // no measurement: the time update alone
                std::vector<double> ref(n * n, 0.0);
                for (int i = 0; i < n; i++) {
                    for (int j = 0; j < n; j++) {
                        double v = 0.0;
                        for (int k = 0; k < n; k++) {
                            for (int l = 0; l < n; l++) {
                                v += F[i * n + k] * P0[k * n + l] * F[j * n + l];
                            }
                        }
                        ref[i * n + j] = v;
                    }
                }
                const double sa[2] = {c.accel_std_q1, c.accel_std_q2};
                for (int a = 0; a < 2; a++) {
                    const double v = sa[a] * sa[a];
                    ref[a * n + a] += 0.25 * h * h * h * h * v;
                    ref[a * n + a + 2] += 0.5 * h * h * h * v;
                    ref[(a + 2) * n + a] += 0.5 * h * h * h * v;
                    ref[(a + 2) * n + a + 2] += h * h * v;
                }
                if (disturbance) {
                    ref[EST_BIAS * n + EST_BIAS] += h * c.bias_std * c.bias_std;
                    ref[EST_FRICTION * n + EST_FRICTION] += h * c.friction_std * c.friction_std;
                }
                for (int i = 0; i < m; i++) {
                    for (int j = 0; j < m; j++) {
                        // Relative to the entry's own scale sqrt(P_ii P_jj).
                        const double scale = std::sqrt(ref[i * (n + 1)] * ref[j * (n + 1)]);
                        const double rel = std::fabs(EST_P(&e, i, j) - ref[i * n + j]) / scale;
                        worst = std::fmax(worst, rel);
                        EXPECT_LT(rel, 1e-3)
                            << "P(" << i << "," << j << ") from x = (" << x0[0] << ", " << x0[1]
                            << ", " << x0[2] << ", " << x0[3] << "), disturbance " << disturbance;
                    }
                }
                for (int i = m; i < n; i++) {  // nothing beside the model's states when off
                    for (int j = 0; j < n; j++) {
                        EXPECT_EQ(EST_P(&e, i, j), 0.0);
                        EXPECT_EQ(EST_P(&e, j, i), 0.0);
                    }
                }
            }
        }
        std::printf("covariance time update (%d states): worst relative error %.2e against "
                    "exp(A Tc)\n", m, worst);
    }
}

TEST(Estimator, MeasurementNoiseIsOneCountOfTheConfiguredEncoders)
{
    // q^2 / 12 of one count, from the card's configuration: a finer cart encoder retunes it.
    q8_config q8 = *default_q8();
    est_config c;
    est_config_default(&c, &q8);
    EXPECT_DOUBLE_EQ(c.meas_std_q1, kCart / std::sqrt(12.0));
    EXPECT_DOUBLE_EQ(c.meas_std_q2, kRod / std::sqrt(12.0));
    q8.cart_m_per_count = 1e-6;
    q8.pend_counts_per_rev = 8192;
    est_config_quantisation(&c, &q8);
    EXPECT_DOUBLE_EQ(c.meas_std_q1 * c.meas_std_q1, 1e-12 / 12.0);
    EXPECT_DOUBLE_EQ(c.meas_std_q2, 2.0 * M_PI / 8192.0 / std::sqrt(12.0));
}

// The daemon's homing moves the cart's zero while the filter runs (est_shift_cart): from then on
// the filter fed the shifted positions must be the unshifted one moved by the same amount, with
// the same rates (the model does not depend on where the cart is), for either kind.
TEST(Estimator, ShiftOfTheCartZeroMovesTheEstimateOnly)
{
    for (est_kind kind : {EST_KALMAN, EST_DIFFERENTIATOR}) {
        est_config c;
        est_config_default(&c, default_q8());
        c.kind = kind;
        model_params p;
        model_params_default(&p);
        est a, b;
        ASSERT_EQ(est_init(&a, &c, &p), nullptr);
        ASSERT_EQ(est_init(&b, &c, &p), nullptr);
        double x[4] = {0.0, M_PI - 0.3, 0.0, 0.0};
        est_reset(&a, x);
        est_reset(&b, x);
        const double shift = -0.4321;
        double worst = 0.0;
        for (int k = 0; k < 400; k++) {
            const double u = 8.0 * std::sin(0.02 * k);
            for (int i = 0; i < 5; i++) {
                model_rk4_step(&p, x, u, c.Tc / 5);
            }
            if (k == 200) {
                est_shift_cart(&b, shift);
            }
            const double q1 = quantise(x[0], kCart), q2 = quantise(x[1], kRod);
            double xa[4], xb[4];
            est_update(&a, q1, q2, u, xa);
            est_update(&b, k >= 200 ? q1 + shift : q1, q2, u, xb);
            if (k >= 200) {
                worst = std::max(worst, std::fabs(xb[0] - shift - xa[0]));
                for (int j = 1; j < 4; j++) {
                    worst = std::max(worst, std::fabs(xb[j] - xa[j]));
                }
            }
        }
        std::printf("kind %d: largest difference after the shift %.3g\n", (int)kind, worst);
        // Rounding only: positions of 0.4 m carry about 1e-16 relative error per operation.
        EXPECT_LT(worst, 1e-9);
    }
}
