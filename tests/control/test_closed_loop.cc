// In-process closed loop: an RK4 plant at 1 kHz with quantised encoders, the EKF, the daemon's
// supervisor (sup_step, the real one) and the controller at Tc = 5 ms through ctl_step. Swings
// up from hanging at rest and balances, on the nominal plant and on mismatched ones (the
// controller's model stays nominal). A swing-up the supervisor asks for is planned here at once
// (the daemon plans it on a worker thread) and adopted at its due time, as the daemon does.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "pendulum/controller.h"
#include "pendulum/estimator.h"

#include "pendulum/alloc_count.h"
#include "claims.hpp"
#include "pendulum_ctrl_status_t.h"

extern "C" {
#include "supervisor.h"
}

namespace {

const double kCart = 22.75e-6;
const double kRod = 2.0 * M_PI / 4096.0;

double quantise(double v, double count) { return std::floor(v / count) * count; }

const double kPlanLead = 0.01;  // supervisor.plan_lead

// The daemon's supervisor settings (daemon/pendulumd.ini defaults).
sup_config supervisor_config(const ctl_config &cc)
{
    sup_config c{};
    c.period = cc.Tc;
    c.stale_timeout = 0.009;
    c.resume_window = 0.1;
    c.start_delay = 0.05;
    c.settle_time = 0.5;
    c.omega = 4.346;  // sqrt(m1 g ls / J) of Table 2
    c.fall_angle = 0.6;
    c.track_error_max = 1.0;
    c.max_retries = 5;
    c.recentre_force = 6.0;
    c.max_rate = 60.0;
    c.track_limit = 0.47;
    c.stop_accel = cc.ref.n_accel * 9.81;  // reference.n_accel g of Table 2
    c.plan_lead = kPlanLead;
    c.plan_timeout = 0.5;
    c.arm_at_start = 1;
    return c;
}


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
    int safe_periods;      // periods the supervisor spent in SAFE or FAULT
    long allocs;           // heap allocations inside the loop
    double bias, friction; // the estimator's disturbance at the end, N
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
    q8_config q8;
    q8_config_default(&q8);
    est_config_default(&ec, &q8);
    ec.Tc = cc.Tc;
    est e;
    EXPECT_EQ(est_init(&e, &ec, &nominal), nullptr);

    double x[4] = {0.0, M_PI, 0.0, 0.0};
    est_reset(&e, x);
    EXPECT_EQ(ctl_start_swingup(k, x, 0.0), REF_OK);
    res.t_ref_end = ctl_reference(k)->t_end;
    res.swingup_flag_ok = true;

    // The supervisor starts on the swing-up made above, as the daemon's after its first plan.
    const sup_config sc = supervisor_config(cc);
    sup_state sup;
    sup_init(&sc, &sup);
    sup.mode = PENDULUM_CTRL_STATUS_T_MODE_SWINGUP;
    std::vector<unsigned char> plan_mem(ctl_plan_memsize(&cc));
    ctl_plan plan;
    EXPECT_EQ(ctl_plan_init(&cc, &plan, plan_mem.data()), nullptr);
    double plan_due = -1.0;  // a plan is made, due then; -1: none

    const int periods = (int)std::lround(seconds / cc.Tc);
    const int sub = (int)std::lround(cc.Tc / 0.001);
    double u = 0.0, sa = 0.0, sc2 = 0.0;
    int n = 0;
    ctl_output out{};
    int last_control = 0;
    enum mpc_status last_status = MPC_OK;
    const int64_t alloc_base = alloc_count_get();
    for (int j = 0; j < periods; j++) {
        const double t = j * cc.Tc;
        double xh[4];
        alloc_count_watch(1);
        est_update(&e, quantise(x[0], kCart), quantise(x[1], kRod), u, xh);
        // What the model does not know, fed forward as the daemon's loop does.
        double bias, friction;
        est_disturbance(&e, &bias, &friction);
        ctl_set_disturbance(k, bias, friction);
        sup_input in{};
        in.t = t;
        in.have_plant = 1;
        std::memcpy(in.x, xh, sizeof xh);
        in.plan = plan_due < 0.0 ? SUP_PLAN_IDLE
                  : t >= plan_due - 0.5 * cc.Tc ? (plan.status == REF_OK ? SUP_PLAN_READY
                                                                         : SUP_PLAN_FAILED)
                                                : SUP_PLAN_PENDING;
        in.plan_status = plan.status;
        in.last_control = last_control;
        in.solve_status = last_status;
        in.on_swingup = out.on_swingup;
        in.track_error = out.dx[1];
        sup_output so;
        sup_step(&sc, &sup, &in, &so);
        if (so.event) {
            std::printf("  t=%.3f mode %d -> %d: %s\n", t, so.from_mode, sup.mode, sup.reason);
        }
        if (in.plan == SUP_PLAN_READY || in.plan == SUP_PLAN_FAILED) {
            if (so.adopt_plan) {
                ctl_plan_adopt(k, &plan, plan_due);
                res.restarts++;
            }
            plan_due = -1.0;
        }
        if (so.plan_request) {
            // The daemon's planner: the state predicted over the lead under zero force (and the
            // estimated bias and friction).
            double xp[4];
            std::memcpy(xp, so.plan_x, sizeof xp);
            model_params m = nominal;
            m.fc = friction;
            const int steps = (int)std::lround((so.plan_due - t) / 0.001);
            for (int i = 0; i < steps; i++) {
                model_rk4_step(&m, xp, bias, (so.plan_due - t) / steps);
            }
            ctl_plan_swingup(k, xp, &plan);
            plan_due = so.plan_due;
        }
        last_control = 0;
        u = 0.0;
        if (so.start_balance) {
            ctl_start_balance(k, xh, t);
        }
        if (so.action == SUP_ACT_MOVE) {
            u = so.force;
        } else if (so.action == SUP_ACT_CONTROL) {
            last_status = ctl_step(k, t, xh, &out);
            last_control = 1;
            if (last_status != MPC_OK) {
                res.solve_failures++;
            }
            u = out.u;
        }
        alloc_count_watch(0);
        if (sup.mode == PENDULUM_CTRL_STATUS_T_MODE_SAFE ||
            sup.mode == PENDULUM_CTRL_STATUS_T_MODE_FAULT) {
            res.safe_periods++;
        }
        if (res.restarts == 0 && last_control) {
            if (out.on_swingup != (t < res.t_ref_end)) {
                res.swingup_flag_ok = false;
            }
            if (out.on_swingup) {
                res.max_track_err = std::fmax(res.max_track_err,
                                              std::fabs(model_wrap_angle(x[1] - out.x_ref[1])));
            }
        }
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
            sc2 += x[0] * x[0];
            res.max_angle = std::fmax(res.max_angle, std::fabs(a));
            res.max_cart = std::fmax(res.max_cart, std::fabs(x[0]));
            n++;
        }
    }
    res.allocs = alloc_count_get() - alloc_base;
    est_disturbance(&e, &res.bias, &res.friction);
    res.rms_angle = std::sqrt(sa / n);
    res.rms_cart = std::sqrt(sc2 / n);
    std::printf("%-28s ref end %.3f s, last 5 s: rms angle %.5f rad (max %.5f), rms cart %.5f m "
                "(max %.5f), max |F| %.1f N, swing-up tracking %.3f rad, restarts %d, SAFE %.2f s, "
                "learned bias %.3f N, friction %.3f N\n",
                name, res.t_ref_end, res.rms_angle, res.max_angle, res.rms_cart, res.max_cart,
                res.max_force, res.max_track_err, res.restarts, res.safe_periods * cc.Tc, res.bias,
                res.friction);
    return res;
}

// Balanced, with the figures of tests/claims.json under "closed_loop/NAME/...".
void expect_balanced(const Result &r, const std::string &name, bool safe_allowed = false)
{
    EXPECT_EQ(r.solve_failures, 0);
    if (!safe_allowed) {
        EXPECT_EQ(r.safe_periods, 0);
    }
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
        // The -6 rad/s fall takes the cart past the track limit on the way up again: SAFE, the
        // re-centring move and a swing-up after it, as in the daemon.
        expect_balanced(r, "kick", true);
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

// Case 4's anti-windup: the integral of the cart error stops while the force is at its limit
// and runs (by Tc times the error, after each period) while it is not.
TEST(ClosedLoop, Case4IntegratorHoldsAtTheForceLimit)
{
    ctl_config c = nominal_config();
    c.mpc_case = MPC_CASE_INTEGRATOR;
    model_params p;
    model_params_default(&p);
    std::vector<unsigned char> mem(ctl_memsize(&c));
    ctl *k = nullptr;
    ASSERT_EQ(ctl_create(&c, &p, mem.data(), &k), nullptr);
    // Far enough off upright that the feedback asks for more than force_max.
    const double far[4] = {0.02, 2.0 * M_PI + 0.5, 0.0, 3.0};
    ctl_start_balance(k, far, 0.0);
    ctl_output out;
    double t = 0.0;
    for (int i = 0; i < 5; i++, t += c.Tc) {
        ASSERT_EQ(ctl_step(k, t, far, &out), MPC_OK);
        ASSERT_EQ(std::fabs(out.u), c.force_max) << "not at the limit: the test needs it";
        EXPECT_EQ(out.dx[4], 0.0) << "integrated at the force limit, period " << i;
    }
    // Near upright, off centre: not saturated, so the integral grows by Tc dx[0] a period.
    const double near[4] = {0.01, 2.0 * M_PI, 0.0, 0.0};
    ASSERT_EQ(ctl_step(k, t, near, &out), MPC_OK);
    ASSERT_LT(std::fabs(out.u), c.force_max);
    const double before = out.dx[4];
    const double dx0 = out.dx[0];
    t += c.Tc;
    ASSERT_EQ(ctl_step(k, t, near, &out), MPC_OK);
    EXPECT_NEAR(out.dx[4], before + c.Tc * dx0, 1e-15);
    EXPECT_GT(std::fabs(out.dx[4]), 0.0);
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
