// In-process closed loop: an RK4 plant at 1 kHz with quantised encoders, the EKF and the
// controller at Tc = 5 ms through ctl_step. Swings up from hanging at rest and balances, on
// the nominal plant and on mismatched ones (the controller's model stays nominal).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "pendulum/controller.h"
#include "pendulum/estimator.h"

#include "pendulum/alloc_count.h"
#include "claims.hpp"

namespace {

const double kCart = 22.75e-6;
const double kRod = 2.0 * M_PI / 4096.0;

double quantise(double v, double count) { return std::floor(v / count) * count; }

struct Disturbance {
    double t_kick = -1.0;  // a blow on the rod at this time, s ...
    double rate = 0.0;     // ... that adds this much to q2dot, rad/s (plant only)
};

struct Result {
    double rms_angle;    // last 5 s, rad, |wrap(q2)|
    double rms_cart;     // last 5 s, m
    double max_angle;    // last 5 s
    double max_cart;     // last 5 s
    double max_force;    // whole run
    double t_ref_end;    // the reference's truncation time
    int solve_failures;
    bool swingup_flag_ok;
    double max_track_err;  // |wrap(q2 - q2_ref)| during the first swing-up, rad
    int restarts;          // swing-ups started by the supervisor after a fall
    long allocs;           // heap allocations inside the loop
};

Result run(const ctl_config &cc, const model_params &plant, double seconds, const char *name,
           const Disturbance &dist = Disturbance())
{
    model_params nominal;
    model_params_default(&nominal);
    std::vector<unsigned char> mem(ctl_memsize(&cc));
    EXPECT_GT(mem.size(), 0u);
    ctl *k = nullptr;
    const char *err = ctl_create(&cc, &nominal, mem.data(), &k);
    EXPECT_EQ(err, nullptr) << err;
    Result res{};
    if (!k) {
        return res;
    }
    est_config ec;
    est_config_default(&ec);
    ec.Tc = cc.Tc;
    est e;
    EXPECT_EQ(est_init(&e, &ec, &nominal), nullptr);

    double x[4] = {0.0, M_PI, 0.0, 0.0};
    est_reset(&e, x);
    EXPECT_EQ(ctl_start_swingup(k, x, 0.0), REF_OK);
    res.t_ref_end = ctl_reference(k)->t_end;
    res.swingup_flag_ok = true;

    const int periods = (int)std::lround(seconds / cc.Tc);
    const int sub = (int)std::lround(cc.Tc / 0.001);
    double u = 0.0, sa = 0.0, sc = 0.0;
    int n = 0, out_prev_swingup = 1;
    const int64_t alloc_base = alloc_count_get();
    for (int j = 0; j < periods; j++) {
        const double t = j * cc.Tc;
        double xh[4];
        ctl_output out;
        alloc_count_watch(1);
        est_update(&e, quantise(x[0], kCart), quantise(x[1], kRod), u, xh);
        // The daemon's supervisor in its simplest form: a fall from balance restarts the
        // swing-up from the estimated state.
        if (!out_prev_swingup && std::fabs(model_wrap_angle(xh[1])) > 0.6) {
            EXPECT_EQ(ctl_start_swingup(k, xh, t), REF_OK);
            res.restarts++;
        }
        if (ctl_step(k, t, xh, &out) != MPC_OK) {
            res.solve_failures++;
        }
        alloc_count_watch(0);
        out_prev_swingup = out.on_swingup;
        if (res.restarts == 0) {
            if (out.on_swingup != (t < res.t_ref_end)) {
                res.swingup_flag_ok = false;
            }
            if (out.on_swingup) {
                res.max_track_err = std::fmax(res.max_track_err,
                                              std::fabs(model_wrap_angle(x[1] - out.x_ref[1])));
            }
        }
        u = out.u;
        res.max_force = std::fmax(res.max_force, std::fabs(u));
        if (dist.t_kick >= 0.0 && t <= dist.t_kick && t + cc.Tc > dist.t_kick) {
            x[3] += dist.rate;
        }
        for (int i = 0; i < sub; i++) {
            model_rk4_step(&plant, x, u, cc.Tc / sub);
        }
        if (t >= seconds - 5.0) {
            const double a = model_wrap_angle(x[1]);
            sa += a * a;
            sc += x[0] * x[0];
            res.max_angle = std::fmax(res.max_angle, std::fabs(a));
            res.max_cart = std::fmax(res.max_cart, std::fabs(x[0]));
            n++;
        }
    }
    res.allocs = alloc_count_get() - alloc_base;
    res.rms_angle = std::sqrt(sa / n);
    res.rms_cart = std::sqrt(sc / n);
    std::printf("%-28s ref end %.3f s, last 5 s: rms angle %.5f rad (max %.5f), rms cart %.5f m "
                "(max %.5f), max |F| %.1f N, swing-up tracking %.3f rad, restarts %d\n",
                name, res.t_ref_end, res.rms_angle, res.max_angle, res.rms_cart, res.max_cart,
                res.max_force, res.max_track_err, res.restarts);
    return res;
}

// Balanced, with the figures of tests/claims.json under "closed_loop/NAME/...".
void expect_balanced(const Result &r, const std::string &name)
{
    EXPECT_EQ(r.solve_failures, 0);
    EXPECT_TRUE(r.swingup_flag_ok);
    const std::string k = "closed_loop/" + name + "/";
    claims::check(k + "rms_angle", r.rms_angle);
    claims::check(k + "max_angle", r.max_angle);
    claims::check(k + "rms_cart", r.rms_cart);
    claims::check(k + "max_cart", r.max_cart);
    claims::check("closed_loop/any/max_force", r.max_force);
    EXPECT_EQ(r.allocs, 0);
}

ctl_config nominal_config()
{
    ctl_config c;
    ctl_config_default(&c);
    return c;
}

}  // namespace

TEST(ClosedLoop, Case3Nominal)
{
    model_params p;
    model_params_default(&p);
    expect_balanced(run(nominal_config(), p, 20.0, "case 3 nominal"), "case 3 nominal");
}

TEST(ClosedLoop, Case3HeavierRod)
{
    model_params p;
    model_params_default(&p);
    p.m1 *= 1.2;
    expect_balanced(run(nominal_config(), p, 20.0, "case 3 M1 +20 %"), "case 3 M1 +20 %");
}

TEST(ClosedLoop, Case3CoulombFriction)
{
    model_params p;
    model_params_default(&p);
    p.fc = 2.0;
    p.fc_vel = 0.005;
    expect_balanced(run(nominal_config(), p, 20.0, "case 3 Coulomb 2 N"), "case 3 Coulomb 2 N");
}

TEST(ClosedLoop, Case4Nominal)
{
    model_params p;
    model_params_default(&p);
    ctl_config c = nominal_config();
    c.mpc_case = MPC_CASE_INTEGRATOR;
    expect_balanced(run(c, p, 20.0, "case 4 nominal"), "case 4 nominal");
}

TEST(ClosedLoop, Case3T50ms)
{
    model_params p;
    model_params_default(&p);
    ctl_config c = nominal_config();
    c.T = 0.05;
    expect_balanced(run(c, p, 20.0, "case 3 T = 50 ms"), "case 3 T = 50 ms");
}

TEST(ClosedLoop, Case3NominalTracksTheSwingUp)
{
    model_params p;
    model_params_default(&p);
    const Result r = run(nominal_config(), p, 20.0, "case 3 nominal (tracking)");
    EXPECT_EQ(r.restarts, 0);
    claims::check("closed_loop/case 3 nominal/swingup_tracking", r.max_track_err);
}

TEST(ClosedLoop, FallAndSwingUpAgain)
{
    // A blow on the balanced rod throws it down; the supervisor makes a new reference from
    // the estimated, moving state and the controller swings it up again.
    model_params p;
    model_params_default(&p);
    for (double rate : {4.0, -6.0, 8.0}) {
        Disturbance d;
        d.t_kick = 10.0;
        d.rate = rate;
        char name[64];
        std::snprintf(name, sizeof name, "case 3 kick %+.0f rad/s at 10 s", rate);
        const Result r = run(nominal_config(), p, 30.0, name, d);
        EXPECT_GE(r.restarts, 1);
        expect_balanced(r, "kick");
    }
}

TEST(ClosedLoop, ConfigCheck)
{
    ctl_config c = nominal_config();
    EXPECT_EQ(ctl_config_check(&c), nullptr);
    ctl_config b = c;
    b.T = 0.042;
    EXPECT_STREQ(ctl_config_check(&b), "T must be a multiple of Tc");
    b = c;
    b.N = 0;
    EXPECT_NE(ctl_config_check(&b), nullptr);
    b = c;
    b.lambda = -1.0;
    EXPECT_NE(ctl_config_check(&b), nullptr);
    b = c;
    b.ref.Tc = 0.01;
    EXPECT_NE(ctl_config_check(&b), nullptr);
    EXPECT_EQ(ctl_memsize(&b), 0u);
}

TEST(ClosedLoop, BalanceReferenceAndOutputs)
{
    ctl_config c = nominal_config();
    model_params p;
    model_params_default(&p);
    std::vector<unsigned char> mem(ctl_memsize(&c));
    ctl *k = nullptr;
    // Misaligned on purpose: ctl_create aligns inside the memory it was given.
    ASSERT_EQ(ctl_create(&c, &p, mem.data() + 1, &k), nullptr);
    // The controller lies inside the memory it was given (it aligns within, never beyond).
    ASSERT_GE((unsigned char *)k, mem.data() + 1);
    ASSERT_LT((unsigned char *)k, mem.data() + mem.size());
    const double x[4] = {0.01, 2.0 * M_PI + 0.02, 0.0, 0.0};
    ctl_start_balance(k, x, 3.0);
    ctl_output out;
    ASSERT_EQ(ctl_step(k, 3.5, x, &out), MPC_OK);
    EXPECT_EQ(out.on_swingup, 0);
    EXPECT_DOUBLE_EQ(out.t_ref, 0.5);
    EXPECT_DOUBLE_EQ(out.x_ref[1], 2.0 * M_PI);
    EXPECT_NEAR(out.dx[1], 0.02, 1e-12);
    EXPECT_EQ(out.n_gain, 4);
    EXPECT_EQ(out.u_ff, 0.0);
    EXPECT_NEAR(out.u_fb, -(out.khat[0] * 0.01 + out.khat[1] * out.dx[1]), 1e-12);
    // Leaning right (q2 > 0) needs the cart pushed right under it.
    EXPECT_GT(out.u, 0.0);
}

TEST(ClosedLoop, HeapHookIsLive)
{
    // Otherwise the zero counts of the loop above would prove nothing.
    if (alloc_count_get() < 0) {
        GTEST_SKIP() << "missing: allocation-counter (sanitizer build: malloc is the sanitizer's)";
    }
    const int64_t base = alloc_count_get();
    alloc_count_watch(1);
    void *volatile probe = std::malloc(32);
    alloc_count_watch(0);
    std::free(probe);
    EXPECT_EQ(alloc_count_get() - base, 1);
}
