// The starts that had no swing-up reference (issue 22): the cart anywhere inside the track limit,
// moving at up to 1 m/s, the rod near upright or anywhere. Each start goes through what the daemon
// does with it, with its default settings (settings_load): the supervisor's decision after
// start_delay (sup_step), the state predicted over the plan's lead under zero force (as the loop's
// predict_for_plan), the plan (ctl_plan_swingup, which pendulum-mpc reference runs too). Every
// start the cart can stop from has a reference or is caught in the balance region; those it cannot
// stop from (|q1| + v^2 / (2 a_max) beyond the limit while moving out) go to SAFE with that reason,
// whose re-centring brakes them first. A coarse grid by default; the full one with
// PENDULUM_FULL_SWEEP=1 (about 20 s), its figures printed.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

extern "C" {
#include "settings.h"
#include "supervisor.h"
}
#include "pendulum_ctrl_status_t.h"

namespace {

struct Counts {
    int starts = 0, caught = 0, planned = 0, no_reference = 0, cannot_stop = 0, other = 0;
};

struct Daemon {
    daemon_settings s;
    ctl_config cc;
    sup_config sc;
    std::vector<unsigned char> mem, plan_mem;
    ctl *k = nullptr;
    ctl_plan plan;

    Daemon()
    {
        cfg c;
        cfg_error e;
        EXPECT_EQ(settings_load(&s, &c, nullptr, nullptr, 0, &e), 0) << e.where << ": " << e.msg;
        settings_ctl_config(&s, &cc);
        settings_sup_config(&s, &sc);
        mem.resize(ctl_memsize(&cc));
        EXPECT_EQ(ctl_create(&cc, &s.model, mem.data(), &k), nullptr);
        plan_mem.resize(ctl_plan_memsize(&cc));
        EXPECT_EQ(ctl_plan_init(&cc, &plan, plan_mem.data()), nullptr);
    }

    // One start: what the supervisor does after start_delay, and the plan if it asks for one.
    void start(const double x[4], Counts *n, bool print_failures)
    {
        sup_state st;
        sup_init(&sc, &st);
        st.wait_time = sc.start_delay;
        sup_input in{};
        in.t = 1.0;
        in.have_plant = 1;
        std::memcpy(in.x, x, sizeof in.x);
        in.plan = SUP_PLAN_IDLE;
        in.drive_age = 0.0;
        sup_output out;
        sup_step(&sc, &st, &in, &out);
        n->starts++;
        if (st.mode == PENDULUM_CTRL_STATUS_T_MODE_BALANCE) {
            n->caught++;
            return;
        }
        if (st.mode == PENDULUM_CTRL_STATUS_T_MODE_SAFE) {
            EXPECT_EQ(st.fault_code, PENDULUM_CTRL_STATUS_T_FAULT_TRACK_LIMIT);
            EXPECT_NE(std::strstr(st.reason, "cannot stop inside the track limit"), nullptr)
                << st.reason;
            // The rule as the issue states it: moving out, and too fast to stop at a_max.
            const double a_max = s.ref.n_accel * s.model.g;
            EXPECT_GT(x[0] * x[2], 0.0);
            EXPECT_GT(std::fabs(x[0]) + x[2] * x[2] / (2.0 * a_max), s.track_limit);
            n->cannot_stop++;
            return;
        }
        if (!out.plan_request) {
            n->other++;
            ADD_FAILURE() << "neither a plan, a catch nor SAFE: mode " << st.mode << " " << st.reason;
            return;
        }
        // The loop's predict_for_plan: the estimate over the lead under zero force, 1 ms steps.
        double xp[4];
        std::memcpy(xp, out.plan_x, sizeof xp);
        const double lead = out.plan_due - in.t;
        const int steps = (int)std::ceil(lead / 0.001 - 1e-9);
        for (int i = 0; i < steps; i++) {
            model_rk4_step(&s.model, xp, 0.0, lead / steps);
        }
        const ref_status rs = ctl_plan_swingup(k, xp, &plan);
        if (rs == REF_OK) {
            n->planned++;
        } else {
            n->no_reference++;
            if (print_failures) {
                std::printf("  no reference (%s) from %.3f m, %.4f rad, %.3f m/s, %.3f rad/s\n",
                            ref_status_name(rs), x[0], x[1], x[2], x[3]);
            }
        }
    }
};

void print(const char *what, const Counts &n)
{
    std::printf("%s: %d starts: %d caught in the balance region, %d planned, %d without a "
                "reference, %d cannot stop (SAFE's re-centring first)\n",
                what, n.starts, n.caught, n.planned, n.no_reference, n.cannot_stop);
}

}  // namespace

TEST(StartGrid, EveryStartTheCartCanStopFromHasAReference)
{
    const bool full = std::getenv("PENDULUM_FULL_SWEEP") != nullptr;
    Daemon d;
    // The cart: inside the 0.47 m track limit, at up to 1 m/s either way.
    const double q1s[] = {-0.45, -0.3, -0.15, 0.0, 0.15, 0.3, 0.45};
    const double vs[] = {-1.0, -0.5, 0.0, 0.5, 1.0};
    // The rod near upright (test_reference.cc's grid: within 0.8 rad and 4 rad/s), and anywhere
    // on the circle at up to 6 rad/s; the coarse grid takes every fourth and every third point.
    const int near_step = full ? 1 : 4, round_step = full ? 1 : 3;
    Counts near, round;
    for (double q1 : q1s) {
        for (double v : vs) {
            for (int i = -16; i <= 16; i += near_step) {
                for (int j = -16; j <= 16; j += near_step) {
                    const double x[4] = {q1, 0.05 * i, v, 0.25 * j};
                    d.start(x, &near, true);
                }
            }
            for (int i = 0; i < 24; i += round_step) {
                for (int j = 0; j < 7; j += full ? 1 : 2) {
                    const double x[4] = {q1, -M_PI + i * M_PI / 12.0, v, -6.0 + 2.0 * j};
                    d.start(x, &round, true);
                }
            }
        }
    }
    print(full ? "full sweep, rod near upright" : "coarse grid, rod near upright", near);
    print(full ? "full sweep, rod anywhere" : "coarse grid, rod anywhere", round);
    // Before (the reference's tries without the centring first, no stopping rule), the full
    // sweep: 2834 of the 38967 starts the cart can stop from had no reference (and 3674 of the
    // 5028 it cannot stop from); the coarse grid: 638 of 3955 starts.
    EXPECT_EQ(near.no_reference + round.no_reference, 0);
    EXPECT_EQ(near.other + round.other, 0);
    EXPECT_GT(near.cannot_stop, 0);
    EXPECT_GT(near.planned, near.starts / 2);
}
