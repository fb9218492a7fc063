// What the model does not know about the cart, estimated (est_disturbance) and fed forward
// (ctl_set_disturbance): a known force step on a simulated plant is found as the bias, a
// Coulomb friction the filter was not told is found as its level, a stuck cart winds neither up,
// and the controller's force moves by exactly what is fed forward.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "pendulum/controller.h"
#include "pendulum/estimator.h"
#include "pendulum/model.h"
#include "pendulum/q8.h"

namespace {

constexpr double kCart = 22.75e-6;
constexpr double kRod = 2.0 * M_PI / 4096.0;

// Floor quantisation with the zero in the middle of a count, as the Q8 card gives it.
double quantise(double v, double count, double zero)
{
    return zero + count * std::floor((v - zero) / count + 0.5);
}

est_config config()
{
    q8_config q8;
    q8_config_default(&q8);
    est_config c;
    est_config_default(&c, &q8);
    return c;
}

struct Trace {
    std::vector<double> t, bias, friction;
};

// The hanging rod's cart driven back and forth (0.5 Hz, about 0.3 m/s at the centre, so that it
// slides both ways) on a plant whose cart feels @p extra (N, from t_step on) beside the force the
// filter is told, and Coulomb friction @p fc (smoothed over 1 mm/s: nearly a sign); the filter's
// model starts from @p fc_told. Plant at 1 kHz, filter at 200 Hz.
Trace drive(const est_config &c, double extra, double t_step, double fc, double fc_told,
            double seconds)
{
    model_params model, plant;
    model_params_default(&model);
    model.fc = fc_told;
    plant = model;
    plant.fc = fc;
    plant.fc_vel = 0.001;
    est e;
    EXPECT_EQ(est_init(&e, &c, &model), nullptr);
    double x[4] = {0.0, M_PI, 0.0, 0.0};
    est_reset(&e, x);
    Trace tr;
    const int periods = (int)std::lround(seconds / c.Tc);
    for (int k = 0; k < periods; k++) {
        const double t = k * c.Tc;
        // Told force: a swing of the cart with a centring term; friction compensated as known.
        const double u = 12.0 * std::sin(2.0 * M_PI * 0.5 * t) - 30.0 * x[0] - 5.0 * x[2];
        double xh[4];
        est_update(&e, quantise(x[0], kCart, 0.0), quantise(x[1], kRod, M_PI), u, xh);
        double b, f;
        est_disturbance(&e, &b, &f);
        tr.t.push_back(t);
        tr.bias.push_back(b);
        tr.friction.push_back(f);
        const double felt = u + (t >= t_step ? extra : 0.0);
        for (int i = 0; i < 5; i++) {
            model_rk4_step(&plant, x, felt, c.Tc / 5);
        }
    }
    return tr;
}

// The first time from @p t0 on after which @p v stays within @p tol of @p target; -1 if never.
double settled_after(const Trace &tr, const std::vector<double> &v, double t0, double target,
                     double tol)
{
    double since = -1.0;
    for (size_t i = 0; i < v.size(); i++) {
        if (tr.t[i] < t0) {
            continue;
        }
        if (std::fabs(v[i] - target) <= tol) {
            if (since < 0.0) {
                since = tr.t[i];
            }
        } else {
            since = -1.0;
        }
    }
    return since < 0.0 ? -1.0 : since - t0;
}

double mean_between(const Trace &tr, const std::vector<double> &v, double t0, double t1)
{
    double s = 0.0;
    int n = 0;
    for (size_t i = 0; i < v.size(); i++) {
        if (tr.t[i] >= t0 && tr.t[i] < t1) {
            s += v[i];
            n++;
        }
    }
    return s / n;
}

}  // namespace

TEST(Disturbance, AForceStepIsFoundAsTheBias)
{
    // 2 N on the cart from 3 s on, which the filter is not told: b goes from 0 to 2 N and the
    // friction level, 0 on this plant, stays near 0.
    const est_config c = config();
    const Trace tr = drive(c, 2.0, 3.0, 0.0, 0.0, 8.0);
    const double before = mean_between(tr, tr.bias, 2.0, 3.0);
    const double after = mean_between(tr, tr.bias, 6.0, 8.0);
    const double t10 = settled_after(tr, tr.bias, 3.0, 2.0, 0.2);
    const double fc = mean_between(tr, tr.friction, 6.0, 8.0);
    std::printf("force step 2 N at 3 s: bias %.3f N before, %.3f N after (within 10 %% %.2f s "
                "after the step), friction level %.3f N\n",
                before, after, t10, fc);
    EXPECT_NEAR(before, 0.0, 0.1);
    EXPECT_NEAR(after, 2.0, 0.1);
    EXPECT_GE(t10, 0.0);
    EXPECT_LT(t10, 2.0);
    EXPECT_LT(fc, 0.2);
}

TEST(Disturbance, AnUntoldCoulombFrictionIsFoundAsItsLevel)
{
    // 2 N of Coulomb friction, the filter told 0 (model.fc only starts it): its level is found,
    // and not taken for a bias (the friction turns with the cart's direction, a bias does not).
    const est_config c = config();
    const Trace tr = drive(c, 0.0, 0.0, 2.0, 0.0, 6.0);
    const double fc = mean_between(tr, tr.friction, 4.0, 6.0);
    const double b = mean_between(tr, tr.bias, 4.0, 6.0);
    const double t10 = settled_after(tr, tr.friction, 0.0, 2.0, 0.2);
    std::printf("untold 2 N friction: level %.3f N (within 10 %% after %.2f s), bias %.3f N\n", fc,
                t10, b);
    EXPECT_NEAR(fc, 2.0, 0.15);
    EXPECT_NEAR(b, 0.0, 0.15);
    EXPECT_GE(t10, 0.0);
    EXPECT_LT(t10, 2.0);
}

TEST(Disturbance, OffHoldsTheModelsFriction)
{
    est_config c = config();
    c.disturbance = 0;
    const Trace tr = drive(c, 2.0, 1.0, 0.0, 1.5, 3.0);
    for (size_t i = 0; i < tr.t.size(); i++) {
        ASSERT_EQ(tr.bias[i], 0.0);
        ASSERT_EQ(tr.friction[i], 1.5);
    }
}

namespace {

// A cart held by stiction (2 N) while 1.5 N pushes it, for 2 s, the rod hanging at rest: the
// filter, told the friction, must learn nothing from it. @return b and fc at the end.
void stuck(const est_config &c, double *b, double *f)
{
    model_params m;
    model_params_default(&m);
    m.fc = 2.0;
    est e;
    ASSERT_EQ(est_init(&e, &c, &m), nullptr);
    const double x[4] = {0.05, M_PI, 0.0, 0.0};
    est_reset(&e, x);
    for (int k = 0; k < 400; k++) {
        double xh[4];
        est_update(&e, quantise(x[0], kCart, 0.0), quantise(x[1], kRod, M_PI), 1.5, xh);
    }
    est_disturbance(&e, b, f);
}

}  // namespace

TEST(Disturbance, AStuckCartWindsNothingUp)
{
    // The smoothed friction of the filter's model lets 1.5 N creep the cart; the plant's holds it.
    // Learning from that would put -1.5 N into the bias (or raise fc), which the controller's
    // feedforward would then add to its own force: the windup the hold prevents.
    double b, f;
    stuck(config(), &b, &f);
    std::printf("stuck 2 s under 1.5 N: bias %.4f N, friction %.4f N (held)\n", b, f);
    // Without the hold (tests/mutations.txt plants it) the bias winds to -1.48 N.
    EXPECT_NEAR(b, 0.0, 0.02);
    EXPECT_NEAR(f, 2.0, 0.02);
}

TEST(Disturbance, TheLimitsHold)
{
    // A step far beyond bias_max: the estimate stops at the limit.
    est_config c = config();
    c.bias_max = 1.0;
    const Trace tr = drive(c, 5.0, 1.0, 0.0, 0.0, 4.0);
    double most = 0.0;
    for (double v : tr.bias) {
        most = std::fmax(most, std::fabs(v));
    }
    EXPECT_LE(most, 1.0);
    EXPECT_NEAR(tr.bias.back(), 1.0, 1e-12);
    for (double v : tr.friction) {
        ASSERT_GE(v, 0.0);
        ASSERT_LE(v, c.friction_max);
    }
}

namespace {

// The controller's force at the upright with the cart at @p v, after ctl_set_disturbance.
double force(double model_fc, double bias, double friction, double v, bool set)
{
    model_params p;
    model_params_default(&p);
    p.fc = model_fc;
    ctl_config c;
    ctl_config_default(&c);
    std::vector<unsigned char> mem(ctl_memsize(&c));
    ctl *k = nullptr;
    EXPECT_EQ(ctl_create(&c, &p, mem.data(), &k), nullptr);
    if (set) {
        ctl_set_disturbance(k, bias, friction);
    }
    const double x[4] = {0.0, 0.0, v, 0.0};
    ctl_start_balance(k, x, 0.0);
    ctl_output out;
    EXPECT_EQ(ctl_step(k, 0.0, x, &out), MPC_OK);
    return out.u;
}

}  // namespace

TEST(Disturbance, TheControllerFeedsForwardWhatItIsGiven)
{
    // Sliding right at 0.2 m/s: the friction's feedforward is its full level, the bias's minus
    // the bias, and a level given replaces the model's.
    const double u0 = force(0.0, 0.0, 0.0, 0.2, false);
    EXPECT_NEAR(force(0.0, 1.5, 3.0, 0.2, true) - u0, 3.0 - 1.5, 1e-9);
    EXPECT_NEAR(force(2.0, 0.0, 0.0, 0.2, false) - u0, 2.0, 1e-9);  // the model's, until set
    EXPECT_NEAR(force(2.0, -0.5, 0.5, 0.2, true) - u0, 0.5 + 0.5, 1e-9);
    // Nonsense is ignored: the last valid values stay.
    EXPECT_NEAR(force(2.0, NAN, -1.0, 0.2, true) - u0, 2.0, 1e-9);
}
