// The supervisor's transitions, one row each: a state, one period's input, the action and mode
// expected. The supervisor is a pure function (daemon/src/supervisor.h): no root, no LCM, no
// clock. The last test runs whole sequences (swing-up to balance, a fall, a fault and its reset).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

extern "C" {
#include "supervisor.h"
}
#include "pendulum_ctrl_status_t.h"

namespace {

const int WAITING = PENDULUM_CTRL_STATUS_T_MODE_WAITING;
const int SWINGUP = PENDULUM_CTRL_STATUS_T_MODE_SWINGUP;
const int BALANCE = PENDULUM_CTRL_STATUS_T_MODE_BALANCE;
const int SAFE = PENDULUM_CTRL_STATUS_T_MODE_SAFE;
const int FAULT = PENDULUM_CTRL_STATUS_T_MODE_FAULT;
const int STOPPED = PENDULUM_CTRL_STATUS_T_MODE_STOPPED;
const int HOMING = PENDULUM_CTRL_STATUS_T_MODE_HOMING;
const int F_STALE = PENDULUM_CTRL_STATUS_T_FAULT_STALE_SAMPLES;
const int F_STATE = PENDULUM_CTRL_STATUS_T_FAULT_BAD_STATE;
const int F_TRACK = PENDULUM_CTRL_STATUS_T_FAULT_TRACK_LIMIT;
const int F_DRIVE = PENDULUM_CTRL_STATUS_T_FAULT_DRIVE;
const int F_SOLVER = PENDULUM_CTRL_STATUS_T_FAULT_SOLVER;
const int F_REF = PENDULUM_CTRL_STATUS_T_FAULT_REFERENCE;
const int F_CMDR = PENDULUM_CTRL_STATUS_T_FAULT_COMMANDER;
const int F_HOMING = PENDULUM_CTRL_STATUS_T_FAULT_HOMING;

// The daemon's defaults (daemon/pendulumd.ini), with a drive configured where a row says so.
sup_config defaults()
{
    sup_config c{};
    c.period = 0.005;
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
    c.stop_accel = 0.55 * 9.81;  // reference.n_accel g
    c.drive_timeout = 0.0;
    c.plan_lead = 0.01;
    c.plan_timeout = 0.5;
    c.arm_at_start = 1;
    c.homing = SUP_HOMING_OFF;
    c.homing_stop = 0.55;
    c.homing_offset = 0.0;
    c.homing_force = 10.0;
    c.homing_speed = 0.2;
    c.homing_timeout = 10.0;
    c.cart_fr = 10.0;
    c.cart_fc = 0.0;
    return c;
}

// One period of a plant balancing upright, freshly sampled, the last solve fine.
sup_input balancing()
{
    sup_input in{};
    in.t = 10.0;
    in.have_plant = 1;
    in.sample_age = 0.001;
    in.x[1] = 0.02;
    in.plan = SUP_PLAN_IDLE;
    in.plan_status = REF_OK;
    in.last_control = 1;
    in.solve_status = MPC_OK;
    in.on_swingup = 0;
    in.drive_age = 0.001;
    return in;
}

// Hanging at rest.
sup_input hanging()
{
    sup_input in = balancing();
    in.x[1] = M_PI;
    in.last_control = 0;
    return in;
}

// Near upright, after start_delay in WAITING.
sup_input near_upright(double q2, double q2dot)
{
    sup_input in = balancing();
    in.x[1] = q2;
    in.x[3] = q2dot;
    in.last_control = 0;
    return in;
}

// Homing to the left configured, the cart's zero not found yet.
void homing_left(sup_config &c) { c.homing = SUP_HOMING_LEFT; }

sup_state homing_seek(const sup_config &c, double start)
{
    sup_state s;
    sup_init(&c, &s);
    s.mode = HOMING;
    s.reason[0] = 0;
    s.home_phase = SUP_HOME_SEEK;
    s.home_start = start;
    return s;
}

sup_state in_mode(const sup_config &c, int mode)
{
    sup_state s;
    sup_init(&c, &s);
    s.mode = mode;
    s.reason[0] = 0;
    return s;
}

// The outputs besides the action, the plan request and the adoption, each 0 unless named here.
enum Also : unsigned {
    NONE = 0,
    START_BALANCE = 1u << 0,    // sup_output.start_balance
    SWINGUP_STARTED = 1u << 1,  // sup_output.swingup_started
    FAULT_ENTERED = 1u << 2,    // sup_output.fault_entered
    CART_ZERO = 1u << 3,        // sup_output.set_cart_zero
};

struct Expect {
    sup_action action;
    int mode;
    int fault;           // checked in every row: 0 is no fault
    int plan_request;
    int adopt;
    int event;
    const char *reason;  // prefix, or nullptr: not checked
    unsigned also = NONE;
};

struct Row {
    const char *name;
    std::function<void(sup_config &, sup_state &, sup_input &)> prep;
    Expect e;
    std::function<void(const sup_state &, const sup_output &)> more;
};

const auto nothing_more = [](const sup_state &, const sup_output &) {};

std::vector<Row> rows()
{
    using C = sup_config;
    using S = sup_state;
    using I = sup_input;
    std::vector<Row> r;
    auto add = [&](const char *name, std::function<void(C &, S &, I &)> prep, Expect e,
                   std::function<void(const S &, const sup_output &)> more = nothing_more) {
        r.push_back(Row{name, prep, e, more});
    };

    // --- WAITING
    add("waiting: no plant yet", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); in = hanging(); in.have_plant = 0; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr});
    add("waiting: samples for less than start_delay: waits", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.04; in = hanging(); },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_NEAR(s.wait_time, 0.045, 1e-12); });
    add("waiting: start_delay over, armed: plan a swing-up", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.045; in = hanging(); },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &s, const sup_output &o) {
            EXPECT_EQ(s.planning, SUP_PLANNING_POSTED);
            EXPECT_EQ(o.swingup_started, 1);
            EXPECT_EQ(o.plan_x[1], M_PI);
            EXPECT_DOUBLE_EQ(o.plan_due, 10.01);
            EXPECT_EQ(o.from_mode, WAITING);
        });
    add("waiting: a second commander that started earlier: SAFE at once, no plan", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.5; in = hanging(); in.second_commander = 1; },
        {SUP_ACT_ZERO, SAFE, F_CMDR, 0, 0, 1, "another controller, started earlier", FAULT_ENTERED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.plan_request, 0); EXPECT_EQ(o.swingup_started, 0); EXPECT_EQ(o.fault_entered, 1); });
    add("waiting: a second commander, no plant yet: nothing to say yet", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); in = hanging(); in.have_plant = 0; in.second_commander = 1; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr});
    add("waiting: rod swinging fast: a swing-up from here, no rest wait", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[1] = 2.5; in.x[3] = 3.0; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.plan_x[3], 3.0); EXPECT_EQ(o.start_balance, 0); });
    add("waiting: start_delay over, planner still busy: request waits", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.5; in = hanging(); in.plan = SUP_PLAN_PENDING; },
        {SUP_ACT_ZERO, SWINGUP, 0, 0, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.planning, SUP_PLANNING_ASKED); });
    add("waiting: not armed: no motion", [](C &c, S &s, I &in) { c.arm_at_start = 0; s = in_mode(c, WAITING); s.wait_time = 0.5; in = hanging(); },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "not armed: ARM to start"});
    add("waiting: not armed, said so already: no event", [](C &c, S &s, I &in) { c.arm_at_start = 0; s = in_mode(c, WAITING); s.wait_time = 0.5; std::strcpy(s.reason, "not armed: ARM to start"); s.told_not_armed = 1; in = hanging(); },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr});
    add("waiting: ARM", [](C &c, S &s, I &in) { c.arm_at_start = 0; s = in_mode(c, WAITING); in = hanging(); in.command = SUP_CMD_ARM; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "armed by the operator"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.armed, 1); });
    add("waiting: ARM after start_delay: plans at once", [](C &c, S &s, I &in) { c.arm_at_start = 0; s = in_mode(c, WAITING); s.wait_time = 1.0; in = hanging(); in.command = SUP_CMD_ARM; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    add("waiting: START when not stopped changes nothing", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); in = hanging(); in.command = SUP_CMD_START; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr});
    add("waiting: stale samples, already waiting", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); in = hanging(); in.sample_age = 0.5; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.resume_mode, 0); });

    // --- catch from any state: the balance region (supervisor.c)
    add("waiting: 0.05 rad off upright at rest: BALANCE at once, no swing-up", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(0.05, 0.0); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, "caught in the balance region at 0.050 rad", START_BALANCE},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.start_balance, 1); EXPECT_EQ(o.swingup_started, 0); });
    add("waiting: upright from the other side of 2 pi: BALANCE", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(2 * M_PI - 0.1, 0.0); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, "caught", START_BALANCE},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.start_balance, 1); });
    add("waiting: 0.31 rad at rest: outside, a swing-up", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(0.31, 0.0); },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.start_balance, 0); });
    add("waiting: 0.2 rad falling at 0.5 rad/s: unstable mode 0.315, outside", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(0.2, 0.5); },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    add("waiting: 0.2 rad rising at 0.5 rad/s: mode 0.085, caught", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(0.2, -0.5); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, "caught", START_BALANCE});
    add("waiting: -0.25 rad rising at 2 rad/s: mode 0.21, caught", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(-0.25, 2.0); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, "caught", START_BALANCE});
    add("waiting: upright, cart at 0.31 m: outside", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(0.0, 0.0); in.x[0] = 0.31; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    add("waiting: upright, cart at 0.6 m/s: outside", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(0.0, 0.0); in.x[2] = -0.6; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    add("waiting: near upright, start_delay not over: waits", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.02; in = near_upright(0.05, 0.0); },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.start_balance, 0); });
    add("safe: recovery inside the balance region: BALANCE, a retry used", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.clear_time = 0.5; in = near_upright(-0.1, 0.3); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, "caught", START_BALANCE},
        [](const S &s, const sup_output &o) { EXPECT_EQ(o.start_balance, 1); EXPECT_EQ(s.retries_left, 4); });
    add("waiting: not armed, upright: no motion", [](C &c, S &s, I &in) { c.arm_at_start = 0; s = in_mode(c, WAITING); s.wait_time = 0.5; in = near_upright(0.0, 0.0); },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "not armed"},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.start_balance, 0); });
    add("waiting: an impossible estimate: no start", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.5; in = near_upright(0.0, 0.0); in.x[3] = NAN; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 0, nullptr});

    // --- power-on homing
    add("waiting, homing left, zero unknown: HOMING, the move from the next period", [](C &c, S &s, I &in) { homing_left(c); s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[0] = 0.2; },
        {SUP_ACT_ZERO, HOMING, 0, 0, 0, 1, "homing: a slow move to the left end stop"},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.home_start, 0.2); EXPECT_EQ(s.homed, 0); EXPECT_EQ(o.set_cart_zero, 0); EXPECT_EQ(o.swingup_started, 0); });
    add("waiting, homing left, upright: homes first, no catch", [](C &c, S &s, I &in) { homing_left(c); s = in_mode(c, WAITING); s.wait_time = 0.05; in = near_upright(0.0, 0.0); },
        {SUP_ACT_ZERO, HOMING, 0, 0, 0, 1, "homing"},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.start_balance, 0); });
    add("waiting, homing offset: the zero set at once, HOMING to the centre", [](C &c, S &s, I &in) { c.homing = SUP_HOMING_OFFSET; c.homing_offset = -0.3; s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); },
        {SUP_ACT_ZERO, HOMING, 0, 0, 0, 1, "homing: the cart stood at -0.300 m", CART_ZERO},
        [](const S &s, const sup_output &o) {
            EXPECT_EQ(o.set_cart_zero, 1);
            EXPECT_EQ(o.cart_offset, -0.3);
            EXPECT_EQ(s.homed, 1);
            EXPECT_EQ(s.home_phase, SUP_HOME_RETURN);
        });
    add("waiting, homing left, not armed: no move", [](C &c, S &s, I &in) { homing_left(c); c.arm_at_start = 0; s = in_mode(c, WAITING); s.wait_time = 0.5; in = hanging(); },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "not armed"});
    add("homing left: seek at the homing speed, from rest the force", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); in = hanging(); },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &o) { EXPECT_NEAR(o.force, -40.0 * 0.2 - 10.0 * 0.2, 1e-12); EXPECT_NEAR(s.home_time, 0.005, 1e-12); });
    add("homing: the model's Coulomb friction is fed forward", [](C &c, S &s, I &in) { homing_left(c); c.cart_fc = 3.0; s = homing_seek(c, 0.0); in = hanging(); in.x[2] = -0.2; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_NEAR(o.force, -2.0 - 3.0 * std::tanh(20.0), 1e-12); });
    add("homing right: seek to the right", [](C &c, S &s, I &in) { c.homing = SUP_HOMING_RIGHT; s = homing_seek(c, 0.0); in = hanging(); in.x[2] = 0.15; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_NEAR(o.force, 40.0 * 0.05 + 10.0 * 0.2, 1e-12); });
    add("homing: the force is homing.force at most", [](C &c, S &s, I &in) { homing_left(c); c.homing_force = 5.0; s = homing_seek(c, 0.0); in = hanging(); },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.force, -5.0); });
    add("homing: beyond the track limit is no cut", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); in = hanging(); in.x[0] = -0.6; in.x[2] = -0.16; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr});
    add("homing: standing before it has moved 10 mm is no stall", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); s.stall_time = 0.2; in = hanging(); in.x[0] = -0.009; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.stall_time, 0.0); EXPECT_EQ(o.set_cart_zero, 0); });
    add("homing: moving at speed is no stall", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); s.home_moved = 1; s.stall_time = 0.095; in = hanging(); in.x[0] = -0.3; in.x[2] = -0.16; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.stall_time, 0.0); });
    add("homing: stood 0.1 s after moving: the stop, the zero set, back to the centre", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.1); s.stall_time = 0.095; in = hanging(); in.x[0] = -0.45; in.x[2] = -0.01; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 1, "homing: the left end stop found", CART_ZERO},
        [](const S &s, const sup_output &o) {
            EXPECT_EQ(o.set_cart_zero, 1);
            EXPECT_NEAR(o.cart_offset, -0.10, 1e-12);  // the counter's -0.45 is the stop's -0.55
            EXPECT_EQ(s.homed, 1);
            EXPECT_EQ(s.home_phase, SUP_HOME_RETURN);
            EXPECT_EQ(s.home_time, 0.0);
            EXPECT_NEAR(o.force, 10.0, 1e-12);  // towards the centre at speed: the limit
        });
    add("homing right: the stop found with a zero already moved", [](C &c, S &s, I &in) { c.homing = SUP_HOMING_RIGHT; s = homing_seek(c, 0.0); s.cart_offset = 0.05; s.home_moved = 1; s.stall_time = 0.1; in = hanging(); in.x[0] = 0.35; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 1, "homing: the right end stop found", CART_ZERO},
        [](const S &, const sup_output &o) { EXPECT_NEAR(o.cart_offset, 0.55 - 0.30, 1e-12); EXPECT_NEAR(o.force, -10.0, 1e-12); });
    add("homing: returning, the speed falls off near the centre", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); s.homed = 1; s.home_phase = SUP_HOME_RETURN; in = hanging(); in.x[0] = -0.05; in.x[2] = 0.1; },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_NEAR(o.force, 10.0 * 0.1, 1e-12); });  // the friction only
    add("homing: back at the centre: WAITING, homed", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); s.homed = 1; s.cart_offset = -0.1; s.home_phase = SUP_HOME_RETURN; in = hanging(); in.x[0] = 0.004; in.x[2] = 0.01; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "homed: the card's zero is at -0.100 m"},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.homed, 1); EXPECT_EQ(o.set_cart_zero, 0); EXPECT_EQ(s.wait_time, 0.0); });
    add("homing: no stop within the timeout: SAFE with the reason", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); s.home_time = 10.0; in = hanging(); in.x[0] = -1.5; in.x[2] = -0.16; },
        {SUP_ACT_ZERO, SAFE, F_HOMING, 0, 0, 1, "homing: no end stop within 10.0 s (the cart moved -1.500 m)", FAULT_ENTERED},
        [](const S &s, const sup_output &o) { EXPECT_EQ(o.fault_entered, 1); EXPECT_EQ(s.homed, 0); });
    add("homing: at the timeout still seeks", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); s.home_time = 9.995; in = hanging(); },
        {SUP_ACT_MOVE, HOMING, 0, 0, 0, 0, nullptr});
    add("homing: not back at the centre in time: SAFE", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); s.homed = 1; s.home_phase = SUP_HOME_RETURN; s.home_time = 10.0; in = hanging(); in.x[0] = -0.2; },
        {SUP_ACT_ZERO, SAFE, F_HOMING, 0, 0, 1, "homing: not back at the centre within 10.0 s", FAULT_ENTERED});
    add("homing: faster than twice the homing speed: SAFE", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); in = hanging(); in.x[2] = -0.41; },
        {SUP_ACT_ZERO, SAFE, F_HOMING, 0, 0, 1, "homing: the cart at -0.41 m/s", FAULT_ENTERED});
    add("homing: a drive fault: SAFE", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); in = hanging(); in.drive_fault = 1; },
        {SUP_ACT_ZERO, SAFE, F_DRIVE, 0, 0, 1, "the drive reports a fault", FAULT_ENTERED});
    add("homing: an impossible estimate: SAFE", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); in = hanging(); in.x[0] = INFINITY; },
        {SUP_ACT_ZERO, SAFE, F_STATE, 0, 0, 1, "impossible state", FAULT_ENTERED});
    add("homing: stale samples: WAITING, resumed as SAFE", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); in = hanging(); in.sample_age = 0.02; },
        {SUP_ACT_ZERO, WAITING, F_STALE, 0, 0, 1, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.resume_mode, SAFE); });
    add("homing: DISARM: zero, WAITING, the motion was cut", [](C &c, S &s, I &in) { homing_left(c); s = homing_seek(c, 0.0); in = hanging(); in.command = SUP_CMD_DISARM; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "disarmed"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.interrupted, 1); });
    add("safe, zero unknown: the recovery is the homing, a retry", [](C &c, S &s, I &in) { homing_left(c); s = in_mode(c, SAFE); s.clear_time = 0.495; in = hanging(); in.x[0] = 0.6; },
        {SUP_ACT_ZERO, HOMING, 0, 0, 0, 1, "homing: a slow move"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.retries_left, 4); });
    add("safe, zero unknown: no re-centring from a meaningless position", [](C &c, S &s, I &in) { homing_left(c); s = in_mode(c, SAFE); s.safe_time = 1.0; s.clear_time = 0.2; in = hanging(); in.x[0] = 0.6; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.recentring, 0); });
    add("safe, homed: a cart near the end is re-centred", [](C &c, S &s, I &in) { homing_left(c); s = in_mode(c, SAFE); s.homed = 1; s.safe_time = 1.0; in = hanging(); in.x[0] = 0.45; },
        {SUP_ACT_MOVE, SAFE, 0, 0, 0, 1, "re-centring"});
    add("balance, homed: the plant restarted: the zero forgotten", [](C &c, S &s, I &in) { homing_left(c); s = in_mode(c, BALANCE); s.homed = 1; s.cart_offset = -0.1; in = hanging(); in.plant_restarted = 1; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "the plant restarted", CART_ZERO},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.homed, 0); EXPECT_EQ(o.set_cart_zero, 1); EXPECT_EQ(o.cart_offset, 0.0); });
    add("balance, homing off: the plant restarted: still homed", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = hanging(); in.plant_restarted = 1; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "the plant restarted"},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.homed, 1); EXPECT_EQ(o.set_cart_zero, 0); });

    // --- gaps in the samples
    add("balance: stale samples: waiting, resume remembered", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.sample_age = 0.010; },
        {SUP_ACT_ZERO, WAITING, F_STALE, 0, 0, 1, "no Q8 sample for 10 ms"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.resume_mode, BALANCE); EXPECT_EQ(s.outage_start, 10.0); });
    add("balance: sample age at the timeout is not stale", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.sample_age = 0.009; },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 0, nullptr});
    add("swing-up being planned: stale: resumes planning", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; in = hanging(); in.sample_age = 0.02; },
        {SUP_ACT_ZERO, WAITING, F_STALE, 0, 0, 1, nullptr},
        [](const S &s, const sup_output &) {
            EXPECT_EQ(s.resume_mode, SWINGUP);
            EXPECT_EQ(s.resume_planning, 1);
            EXPECT_EQ(s.planning, SUP_PLANNING_NONE);
        });
    add("waiting after a short gap while planning: plans again from here", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.resume_mode = SWINGUP; s.resume_planning = 1; s.outage_start = 9.95; in = hanging(); },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "samples back after a short gap"},
        [](const S &s, const sup_output &o) {
            EXPECT_EQ(s.planning, SUP_PLANNING_POSTED);
            EXPECT_EQ(s.plan_since, 10.0);
            EXPECT_EQ(o.swingup_started, 0);  // the same swing-up, not another
        });
    add("waiting after a short gap while planning, planner busy: waits for it", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.resume_mode = SWINGUP; s.resume_planning = 1; s.outage_start = 9.95; in = hanging(); in.plan = SUP_PLAN_PENDING; },
        {SUP_ACT_ZERO, SWINGUP, 0, 0, 0, 1, "samples back"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.planning, SUP_PLANNING_ASKED); });
    add("waiting after a gap that the loop's time stepped back over: a short gap", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.resume_mode = BALANCE; s.outage_start = 10.01; in = balancing(); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, "samples back after a short gap"});
    add("safe: stale: resumes as SAFE", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); in = hanging(); in.sample_age = 0.02; },
        {SUP_ACT_ZERO, WAITING, F_STALE, 0, 0, 1, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.resume_mode, SAFE); });
    add("waiting after a short gap in balance: balance again", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.resume_mode = BALANCE; s.outage_start = 9.95; in = balancing(); in.last_control = 0; },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, "samples back after a short gap"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.resume_mode, 0); });
    add("waiting after a short gap in swing-up: swing-up again", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.resume_mode = SWINGUP; s.outage_start = 9.95; in = balancing(); in.last_control = 0; },
        {SUP_ACT_CONTROL, SWINGUP, 0, 0, 0, 1, "samples back"});
    add("waiting after a long gap: SAFE from where it is", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.resume_mode = BALANCE; s.outage_start = 9.8; in = balancing(); },
        {SUP_ACT_ZERO, SAFE, F_STALE, 0, 0, 1, "samples back after 200 ms", FAULT_ENTERED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.fault_entered, 1); });
    add("waiting after a short gap in SAFE: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.resume_mode = SAFE; s.outage_start = 9.99; in = balancing(); },
        {SUP_ACT_ZERO, SAFE, F_STALE, 0, 0, 1, "samples back after 10 ms", FAULT_ENTERED});
    add("balance: plant restarted: waiting, zeroing", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); s.resume_mode = BALANCE; in = hanging(); in.plant_restarted = 1; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "the plant restarted"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.resume_mode, 0); });

    // --- planning
    add("planning: pending: zero force, no event", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; s.plan_since = 9.99; in = hanging(); in.plan = SUP_PLAN_PENDING; },
        {SUP_ACT_ZERO, SWINGUP, 0, 0, 0, 0, nullptr});
    add("planning: ready: adopt and control", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); std::strcpy(s.reason, "planning"); s.planning = SUP_PLANNING_POSTED; s.plan_since = 9.99; in = hanging(); in.plan = SUP_PLAN_READY; },
        {SUP_ACT_CONTROL, SWINGUP, 0, 0, 1, 1, ""},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.planning, SUP_PLANNING_NONE); });
    add("planning: a ready plan not asked for is not adopted", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_ASKED; s.plan_since = 9.99; in = hanging(); in.plan = SUP_PLAN_READY; },
        {SUP_ACT_ZERO, SWINGUP, 0, 0, 0, 0, nullptr});
    add("planning: waiting request posted once the planner is free", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_ASKED; s.plan_since = 9.99; in = hanging(); },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 0, nullptr},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.planning, SUP_PLANNING_POSTED); EXPECT_EQ(o.swingup_started, 0); });
    add("planning: failed: SAFE, no feasible reference", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; s.plan_since = 9.99; in = hanging(); in.plan = SUP_PLAN_FAILED; in.plan_status = REF_ERR_TRACK; },
        {SUP_ACT_ZERO, SAFE, F_REF, 0, 0, 1, "no feasible swing-up reference", FAULT_ENTERED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.fault_entered, 1); });
    add("planning: late: thrown away, asked again when free with twice the lead", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; s.plan_since = 9.99; s.plan_lead = 0.01; in = hanging(); in.plan = SUP_PLAN_LATE; },
        {SUP_ACT_ZERO, SWINGUP, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.planning, SUP_PLANNING_ASKED); EXPECT_EQ(s.plan_lead, 0.02); });
    add("planning: the lead doubles up to half the deadline", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; s.plan_since = 9.99; s.plan_lead = 0.16; in = hanging(); in.plan = SUP_PLAN_LATE; },
        {SUP_ACT_ZERO, SWINGUP, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.plan_lead, 0.25); });
    add("planning: re-posted with the longer lead", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_ASKED; s.plan_since = 9.99; s.plan_lead = 0.04; in = hanging(); },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_DOUBLE_EQ(o.plan_due, 10.04); });
    add("planning: no plan within the deadline: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; s.plan_since = 9.495; in = hanging(); in.plan = SUP_PLAN_PENDING; },
        {SUP_ACT_ZERO, SAFE, F_REF, 0, 0, 1, "no swing-up plan within 500 ms", FAULT_ENTERED});
    add("planning: at the deadline still waits", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; s.plan_since = 9.5; in = hanging(); in.plan = SUP_PLAN_PENDING; },
        {SUP_ACT_ZERO, SWINGUP, 0, 0, 0, 0, nullptr});
    add("planning: the cart beyond the limit: SAFE first", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; in = hanging(); in.x[0] = 0.48; in.plan = SUP_PLAN_READY; },
        {SUP_ACT_ZERO, SAFE, F_TRACK, 0, 0, 1, "cart at 0.480 m", FAULT_ENTERED});

    // --- swing-up and balance
    add("swing-up: on the reference: control", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); in = hanging(); in.last_control = 1; in.on_swingup = 1; in.track_error = 0.2; },
        {SUP_ACT_CONTROL, SWINGUP, 0, 0, 0, 0, nullptr});
    add("swing-up: reference ended: balance", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); in = balancing(); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 1, nullptr},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.from_mode, SWINGUP); });
    add("swing-up: no control last period: no switch to balance", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); in = balancing(); in.last_control = 0; },
        {SUP_ACT_CONTROL, SWINGUP, 0, 0, 0, 0, nullptr});
    add("swing-up: far off the reference: plan again", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); in = hanging(); in.last_control = 1; in.on_swingup = 1; in.track_error = -1.1; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.swingup_started, 1); });
    add("swing-up: solve failed: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); in = hanging(); in.last_control = 1; in.on_swingup = 1; in.solve_status = MPC_ERR_NONFINITE; },
        {SUP_ACT_ZERO, SAFE, F_SOLVER, 0, 0, 1, "predictive control solve failed", FAULT_ENTERED});
    add("balance: upright: control", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 0, nullptr});
    add("balance: fallen: plan a swing-up from here", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.x[1] = -0.7; in.x[3] = -3.0; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.plan_x[3], -3.0); });
    add("balance: a lean of 2 pi + 0.5 is not a fall", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.x[1] = 2 * M_PI + 0.5; },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 0, nullptr});
    add("balance: NaN estimate: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.x[2] = NAN; },
        {SUP_ACT_ZERO, SAFE, F_STATE, 0, 0, 1, "impossible state", FAULT_ENTERED});
    add("balance: rod faster than max_rate: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.x[3] = 61.0; },
        {SUP_ACT_ZERO, SAFE, F_STATE, 0, 0, 1, "impossible state", FAULT_ENTERED});
    add("balance: cart beyond the track limit: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.x[0] = -0.471; },
        {SUP_ACT_ZERO, SAFE, F_TRACK, 0, 0, 1, "cart at -0.471 m", FAULT_ENTERED});
    add("balance: drive fault: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.drive_fault = 1; in.drive_code = 0x2310; },
        {SUP_ACT_ZERO, SAFE, F_DRIVE, 0, 0, 1, "the drive reports a fault (error code 0x2310)", FAULT_ENTERED});
    add("balance: drive silent, drive configured: SAFE", [](C &c, S &s, I &in) { c.drive_timeout = 0.05; s = in_mode(c, BALANCE); in = balancing(); in.drive_age = 0.06; },
        {SUP_ACT_ZERO, SAFE, F_DRIVE, 0, 0, 1, "no drive status for 60 ms", FAULT_ENTERED});
    add("balance: drive never heard of, drive configured: SAFE", [](C &c, S &s, I &in) { c.drive_timeout = 0.05; s = in_mode(c, BALANCE); in = balancing(); in.drive_age = INFINITY; },
        {SUP_ACT_ZERO, SAFE, F_DRIVE, 0, 0, 1, "no drive status", FAULT_ENTERED});
    add("balance: drive silent, no drive configured: control", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.drive_age = INFINITY; },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 0, nullptr});
    add("balance: a second commander on the bus: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.second_commander = 1; },
        {SUP_ACT_ZERO, SAFE, F_CMDR, 0, 0, 1, "another controller", FAULT_ENTERED});
    add("balance: solve failed: SAFE", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.solve_status = MPC_ERR_NONFINITE; },
        {SUP_ACT_ZERO, SAFE, F_SOLVER, 0, 0, 1, nullptr, FAULT_ENTERED});

    // --- SAFE
    add("safe: cause still there: zero, no recovery", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.clear_time = 0.4; in = hanging(); in.drive_fault = 1; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.clear_time, 0.0); EXPECT_NEAR(s.safe_time, 0.005, 1e-12); });
    add("safe: cause gone, not long enough", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.clear_time = 0.49; in = hanging(); in.x[3] = 5.0; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr});
    add("safe: cause gone long enough: plan a swing-up from here (rod moving)", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.clear_time = 0.495; in = hanging(); in.x[3] = 5.0; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.retries_left, 4); });
    add("safe: retries used up: FAULT", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.fault_code = F_TRACK; s.retries_left = 0; s.clear_time = 0.5; in = hanging(); },
        {SUP_ACT_ZERO, FAULT, F_TRACK, 0, 0, 1, "automatic retries used up", FAULT_ENTERED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.fault_entered, 1); });
    add("safe: cart near the end after settle_time: re-centring", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.safe_time = 0.5; in = hanging(); in.x[0] = 0.45; },
        {SUP_ACT_MOVE, SAFE, 0, 0, 0, 1, "re-centring the cart from 0.450 m"},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.force, -6.0); });
    add("safe: re-centring near the centre is the slow PD", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.recentring = 1; s.safe_time = 1.0; in = hanging(); in.x[0] = -0.43; in.x[2] = 0.0; },
        {SUP_ACT_MOVE, SAFE, 0, 0, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_NEAR(o.force, 6.0, 1e-12); });
    add("safe: re-centring, small error: PD force", [](C &c, S &s, I &in) { c.track_limit = 0.1; s = in_mode(c, SAFE); s.recentring = 1; s.safe_time = 1.0; in = hanging(); in.x[0] = 0.06; in.x[2] = -0.02; },
        {SUP_ACT_MOVE, SAFE, 0, 0, 0, 0, nullptr},
        [](const S &, const sup_output &o) { EXPECT_NEAR(o.force, -30.0 * 0.06 + 25.0 * 0.02, 1e-12); });
    add("safe: cart near the end, recentre_force 0: zero", [](C &c, S &s, I &in) { c.recentre_force = 0.0; s = in_mode(c, SAFE); s.safe_time = 0.5; in = hanging(); in.x[0] = 0.45; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 1, "re-centring the cart"});
    add("safe: cart near the end, not settled yet: zero", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.safe_time = 0.4; in = hanging(); in.x[0] = 0.45; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr});
    add("safe: disarmed: no re-centring, no recovery", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.armed = 0; s.safe_time = 1.0; s.clear_time = 1.0; in = hanging(); in.x[0] = 0.45; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr});
    // --- a cart moving out too fast to stop inside the track limit (issue 22): at the reference's
    // a_max = 0.55 g = 5.40 m/s^2, 1 m/s takes 0.0927 m to stop.
    add("waiting: cart at 0.4 m moving out at 1 m/s cannot stop: SAFE with the reason, no plan", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[0] = 0.4; in.x[2] = 1.0; },
        {SUP_ACT_ZERO, SAFE, F_TRACK, 0, 0, 1, "cart at 0.400 m moving out at 1.00 m/s cannot stop inside the track limit 0.470 m: re-centring first", FAULT_ENTERED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.swingup_started, 0); EXPECT_EQ(o.fault_entered, 1); });
    add("waiting: cart at -0.378 m moving out at 1 m/s: 0.4707 m, SAFE", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[0] = -0.378; in.x[2] = -1.0; },
        {SUP_ACT_ZERO, SAFE, F_TRACK, 0, 0, 1, "cart at -0.378 m moving out at -1.00 m/s cannot stop", FAULT_ENTERED});
    add("waiting: cart at -0.377 m moving out at 1 m/s: stops at 0.4697 m, a swing-up", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[0] = -0.377; in.x[2] = -1.0; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    add("waiting: cart at 0.4 m moving in at 1 m/s: a swing-up", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[0] = 0.4; in.x[2] = -1.0; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    add("waiting: no stop_accel configured: no such check", [](C &c, S &s, I &in) { c.stop_accel = 0.0; s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[0] = 0.4; in.x[2] = 1.0; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    add("balance: fallen with the cart moving out too fast: SAFE, not a plan", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.x[1] = 0.7; in.x[0] = 0.42; in.x[2] = 0.8; },
        {SUP_ACT_ZERO, SAFE, F_TRACK, 0, 0, 1, "cart at 0.420 m moving out at 0.80 m/s cannot stop", FAULT_ENTERED},
        [](const S &, const sup_output &o) { EXPECT_EQ(o.swingup_started, 0); });
    add("safe: a cart that could not stop is re-centred at once, before settle_time", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.fault_code = F_TRACK; s.brake_first = 1; in = hanging(); in.x[0] = 0.4; in.x[2] = 1.0; },
        {SUP_ACT_MOVE, SAFE, F_TRACK, 0, 0, 1, "re-centring the cart from 0.400 m"},
        [](const S &s, const sup_output &o) { EXPECT_EQ(o.force, -6.0); EXPECT_EQ(s.clear_time, 0.0); });
    add("safe for another cause, the estimate says it cannot stop: waits for settle_time", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.fault_code = F_STATE; s.safe_time = 0.1; in = hanging(); in.x[0] = 0.4; in.x[2] = 1.0; },
        {SUP_ACT_ZERO, SAFE, F_STATE, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.clear_time, 0.0); EXPECT_EQ(s.recentring, 0); });
    add("waiting -> SAFE because it cannot stop: the brake is asked for", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.wait_time = 0.05; in = hanging(); in.x[0] = -0.4; in.x[2] = -0.9; },
        {SUP_ACT_ZERO, SAFE, F_TRACK, 0, 0, 1, "cart at -0.400 m moving out", FAULT_ENTERED},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.brake_first, 1); });
    add("safe: well inside but unable to stop there: not centred, no recovery", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.recentring = 1; s.safe_time = 1.0; s.clear_time = 0.495; in = hanging(); in.x[0] = -0.38; in.x[2] = -1.0; },
        {SUP_ACT_MOVE, SAFE, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.clear_time, 0.0); EXPECT_EQ(o.force, 6.0); });
    add("safe: stopped and back inside: the recovery plans", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.recentring = 1; s.safe_time = 2.0; s.clear_time = 0.495; in = hanging(); in.x[0] = 0.3; in.x[2] = -0.2; },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED});
    // The re-centring move waits for SAFE's cause to go, as the recovery does: a cart off
    // centre is not moved while the drive faults, a rival commands or the estimate is wrong.
    add("safe: cart off centre, the drive still faulted: no re-centring", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.fault_code = F_DRIVE; s.safe_time = 1.0; in = hanging(); in.x[0] = 0.45; in.drive_fault = 1; },
        {SUP_ACT_ZERO, SAFE, F_DRIVE, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.recentring, 0); });
    add("safe: cart off centre, the drive still silent: no re-centring", [](C &c, S &s, I &in) { c.drive_timeout = 0.05; s = in_mode(c, SAFE); s.fault_code = F_DRIVE; s.safe_time = 1.0; in = hanging(); in.x[0] = 0.45; in.drive_age = 0.2; },
        {SUP_ACT_ZERO, SAFE, F_DRIVE, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.recentring, 0); });
    add("safe: cart off centre, a rival still commanding: no re-centring", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.fault_code = F_CMDR; s.safe_time = 1.0; in = hanging(); in.x[0] = -0.45; in.second_commander = 1; },
        {SUP_ACT_ZERO, SAFE, F_CMDR, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.recentring, 0); });
    add("safe: cart off centre, the estimate impossible: no re-centring", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.fault_code = F_STATE; s.safe_time = 1.0; in = hanging(); in.x[0] = 0.45; in.x[3] = 70.0; },
        {SUP_ACT_ZERO, SAFE, F_STATE, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.recentring, 0); });
    add("safe: re-centring on, the drive faults again: the move stops", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.recentring = 1; s.safe_time = 2.0; in = hanging(); in.x[0] = 0.3 + 0.15; in.drive_fault = 1; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr});
    add("safe: drive silent blocks the recovery", [](C &c, S &s, I &in) { c.drive_timeout = 0.05; s = in_mode(c, SAFE); s.clear_time = 1.0; in = hanging(); in.drive_age = 1.0; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr});
    add("safe: second commander blocks the recovery", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.clear_time = 1.0; in = hanging(); in.second_commander = 1; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 0, nullptr});

    // --- FAULT, STOPPED and the operator
    add("fault: quiet for long: stays, zero", [](C &c, S &s, I &in) { s = in_mode(c, FAULT); s.clear_time = 5.0; in = hanging(); },
        {SUP_ACT_ZERO, FAULT, 0, 0, 0, 0, nullptr});
    add("fault: plant restarted: stays", [](C &c, S &s, I &in) { s = in_mode(c, FAULT); in = hanging(); in.plant_restarted = 1; },
        {SUP_ACT_ZERO, FAULT, 0, 0, 0, 0, nullptr});
    add("fault: FAULT_RESET: SAFE, retries restored, not a new fault", [](C &c, S &s, I &in) { s = in_mode(c, FAULT); s.fault_code = F_TRACK; s.retries_left = 0; in = hanging(); in.command = SUP_CMD_FAULT_RESET; },
        {SUP_ACT_ZERO, SAFE, F_TRACK, 0, 0, 1, "fault reset by the operator"},
        [](const S &s, const sup_output &o) { EXPECT_EQ(s.retries_left, 5); EXPECT_EQ(o.fault_entered, 0); });
    add("balance: FAULT_RESET does nothing", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.command = SUP_CMD_FAULT_RESET; },
        {SUP_ACT_CONTROL, BALANCE, 0, 0, 0, 0, nullptr});
    add("fault: STOP keeps the fault", [](C &c, S &s, I &in) { s = in_mode(c, FAULT); in = hanging(); in.command = SUP_CMD_STOP; },
        {SUP_ACT_ZERO, FAULT, 0, 0, 0, 0, nullptr});
    add("balance: DISARM: zero, waiting", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.command = SUP_CMD_DISARM; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "disarmed by the operator"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.armed, 0); EXPECT_EQ(s.interrupted, 1); });
    add("waiting: DISARM at rest: nothing was cut", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); in = hanging(); in.command = SUP_CMD_DISARM; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "disarmed by the operator"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.interrupted, 0); });
    add("waiting, disarmed during a motion: ARM: SAFE from where it is", [](C &c, S &s, I &in) { s = in_mode(c, WAITING); s.armed = 0; s.interrupted = 1; in = hanging(); in.x[3] = 4.0; in.command = SUP_CMD_ARM; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 1, "armed by the operator: starting again from here"},
        [](const S &s, const sup_output &o) {
            EXPECT_EQ(s.fault_code, 0);
            EXPECT_EQ(s.operator_retry, 1);
            EXPECT_EQ(s.interrupted, 0);
            EXPECT_EQ(o.fault_entered, 0);
        });
    add("stopped during a motion: START, armed: SAFE from where it is", [](C &c, S &s, I &in) { s = in_mode(c, STOPPED); s.interrupted = 1; in = hanging(); in.command = SUP_CMD_START; },
        {SUP_ACT_ZERO, SAFE, 0, 0, 0, 1, "started by the operator: starting"});
    add("stopped during a motion: START, disarmed: waiting for ARM", [](C &c, S &s, I &in) { s = in_mode(c, STOPPED); s.armed = 0; s.interrupted = 1; in = hanging(); in.command = SUP_CMD_START; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "started by the operator"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.interrupted, 1); });
    add("safe: an operator's retry beside used-up retries: plan", [](C &c, S &s, I &in) { s = in_mode(c, SAFE); s.retries_left = 0; s.operator_retry = 1; s.clear_time = 0.5; in = hanging(); },
        {SUP_ACT_ZERO, SWINGUP, 0, 1, 0, 1, "planning", SWINGUP_STARTED},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.retries_left, 0); EXPECT_EQ(s.operator_retry, 0); });
    add("swing-up being planned: DISARM drops the plan", [](C &c, S &s, I &in) { s = in_mode(c, SWINGUP); s.planning = SUP_PLANNING_POSTED; in = hanging(); in.plan = SUP_PLAN_READY; in.command = SUP_CMD_DISARM; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "disarmed"},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.planning, SUP_PLANNING_NONE); });
    add("fault: DISARM keeps the fault, disarms", [](C &c, S &s, I &in) { s = in_mode(c, FAULT); in = hanging(); in.command = SUP_CMD_DISARM; },
        {SUP_ACT_ZERO, FAULT, 0, 0, 0, 0, nullptr},
        [](const S &s, const sup_output &) { EXPECT_EQ(s.armed, 0); });
    add("balance: STOP: zero, stopped", [](C &c, S &s, I &in) { s = in_mode(c, BALANCE); in = balancing(); in.command = SUP_CMD_STOP; },
        {SUP_ACT_ZERO, STOPPED, 0, 0, 0, 1, "stopped by the operator"});
    add("stopped: quiet for long: stays", [](C &c, S &s, I &in) { s = in_mode(c, STOPPED); s.wait_time = 9.0; in = hanging(); },
        {SUP_ACT_ZERO, STOPPED, 0, 0, 0, 0, nullptr});
    add("stopped: stale samples: stays", [](C &c, S &s, I &in) { s = in_mode(c, STOPPED); in = hanging(); in.sample_age = 1.0; },
        {SUP_ACT_ZERO, STOPPED, 0, 0, 0, 0, nullptr});
    add("stopped: plant restarted: stays", [](C &c, S &s, I &in) { s = in_mode(c, STOPPED); in = hanging(); in.plant_restarted = 1; },
        {SUP_ACT_ZERO, STOPPED, 0, 0, 0, 0, nullptr});
    add("stopped: START: waiting", [](C &c, S &s, I &in) { s = in_mode(c, STOPPED); in = hanging(); in.command = SUP_CMD_START; },
        {SUP_ACT_ZERO, WAITING, 0, 0, 0, 1, "started by the operator"});
    return r;
}

}  // namespace

TEST(Supervisor, EveryTransition)
{
    const std::vector<Row> table = rows();
    int checked = 0;
    for (const Row &row : table) {
        SCOPED_TRACE(row.name);
        sup_config c = defaults();
        sup_state s;
        sup_init(&c, &s);
        sup_input in{};
        row.prep(c, s, in);
        sup_output o;
        std::memset(&o, 0x5a, sizeof o);
        const int from = s.mode;
        const double plan_x1 = in.x[1];
        sup_step(&c, &s, &in, &o);
        EXPECT_EQ(o.action, row.e.action) << sup_action_name(o.action);
        EXPECT_EQ(s.mode, row.e.mode) << s.reason;
        EXPECT_EQ(s.fault_code, row.e.fault);
        EXPECT_EQ(o.plan_request, row.e.plan_request);
        if (o.plan_request) {
            EXPECT_EQ(o.plan_x[1], plan_x1);  // the estimate of this period
            EXPECT_DOUBLE_EQ(o.plan_due, in.t + s.plan_lead);  // the lead ahead
        }
        EXPECT_EQ(o.adopt_plan, row.e.adopt);
        EXPECT_EQ(o.event, row.e.event) << s.reason;
        EXPECT_EQ(o.from_mode, from);
        EXPECT_EQ(o.start_balance, (row.e.also & START_BALANCE) != 0);
        EXPECT_EQ(o.swingup_started, (row.e.also & SWINGUP_STARTED) != 0);
        EXPECT_EQ(o.fault_entered, (row.e.also & FAULT_ENTERED) != 0);
        EXPECT_EQ(o.set_cart_zero, (row.e.also & CART_ZERO) != 0);
        if (o.action != SUP_ACT_MOVE) {
            EXPECT_EQ(o.force, 0.0);
        }
        if (row.e.reason) {
            EXPECT_EQ(std::string(s.reason).rfind(row.e.reason, 0), 0u) << s.reason;
        }
        row.more(s, o);
        checked++;
    }
    std::printf("supervisor: %d transitions checked\n", checked);
    EXPECT_GE(checked, 110);
}

// Whole sequences through the real function, period by period.
namespace {

struct Sim {
    sup_config c = defaults();
    sup_state s;
    sup_output o{};
    sup_input in = hanging();
    std::vector<int> modes;
    Sim() { sup_init(&c, &s); }
    void step()
    {
        sup_step(&c, &s, &in, &o);
        if (modes.empty() || modes.back() != s.mode) {
            modes.push_back(s.mode);
        }
        in.t += c.period;
        in.command = SUP_CMD_NONE;
        in.plant_restarted = 0;
    }
};

}  // namespace

TEST(Supervisor, FromRestToBalanceAndAFall)
{
    Sim m;
    m.in.last_control = 0;
    int requested = 0;
    for (int i = 0; i < 100 && !m.o.plan_request; i++) {
        m.step();
    }
    ASSERT_EQ(m.o.plan_request, 1);
    EXPECT_EQ(m.s.mode, SWINGUP);
    requested++;
    m.in.plan = SUP_PLAN_PENDING;
    m.step();
    EXPECT_EQ(m.o.action, SUP_ACT_ZERO);
    m.in.plan = SUP_PLAN_READY;
    m.step();
    EXPECT_EQ(m.o.adopt_plan, 1);
    EXPECT_EQ(m.o.action, SUP_ACT_CONTROL);
    m.in.plan = SUP_PLAN_IDLE;
    m.in.last_control = 1;
    m.in.on_swingup = 1;
    m.step();
    EXPECT_EQ(m.s.mode, SWINGUP);
    m.in.on_swingup = 0;
    m.in.x[1] = 0.01;
    m.step();
    EXPECT_EQ(m.s.mode, BALANCE);
    m.in.x[1] = 1.0;  // fallen
    m.step();
    EXPECT_EQ(m.o.plan_request, 1);
    EXPECT_EQ((std::vector<int>{WAITING, SWINGUP, BALANCE, SWINGUP}), m.modes);
}

TEST(Supervisor, FaultAndReset)
{
    Sim m;
    m.c.max_retries = 0;
    sup_init(&m.c, &m.s);
    m.s.mode = BALANCE;
    m.in = balancing();
    m.in.x[0] = 0.5;  // beyond the track limit
    m.step();
    EXPECT_EQ(m.s.mode, SAFE);
    m.in = hanging();
    for (int i = 0; i < 200 && m.s.mode == SAFE; i++) {
        m.step();
    }
    EXPECT_EQ(m.s.mode, FAULT);
    m.step();
    EXPECT_EQ(m.s.mode, FAULT);
    m.in.command = SUP_CMD_FAULT_RESET;
    m.step();
    EXPECT_EQ(m.s.mode, SAFE);
    for (int i = 0; i < 200 && m.s.mode == SAFE; i++) {
        m.step();
    }
    EXPECT_EQ(m.s.mode, SWINGUP);
    EXPECT_EQ(m.o.plan_request, 1);
}

// Power-on homing through the real function against a toy cart (4.36 kg, 10 kg/s of viscous
// friction, an inelastic stop at -0.55 m), its counter zeroed where it stood at power-on: the
// move finds the stop, the zero becomes the real one, the cart comes back to the centre and a
// swing-up is asked for, all within the move's limits.
TEST(Supervisor, HomingFindsTheRealZero)
{
    for (double x0 : {-0.4, 0.0, 0.4}) {
        SCOPED_TRACE(x0);
        Sim m;
        m.c.homing = SUP_HOMING_LEFT;
        sup_init(&m.c, &m.s);
        double q = x0, v = 0.0, offset = 0.0, max_force = 0.0, max_speed = 0.0;
        int plan_at = -1;
        for (int i = 0; i < 4000 && plan_at < 0; i++) {
            m.in.x[0] = (q - x0) + offset;  // the counter counts from x0
            m.in.x[2] = v;
            m.step();
            if (m.o.set_cart_zero) {
                offset = m.o.cart_offset;
            }
            if (m.o.plan_request) {
                plan_at = i;
            }
            const double u = m.o.action == SUP_ACT_MOVE ? m.o.force : 0.0;
            max_force = std::fmax(max_force, std::fabs(u));
            for (int k = 0; k < 5; k++) {
                v += (u - 10.0 * v) / 4.36 * 0.001;
                q += v * 0.001;
                if (q < -0.55) {
                    q = -0.55;
                    v = 0.0;
                }
            }
            max_speed = std::fmax(max_speed, std::fabs(v));
        }
        ASSERT_GE(plan_at, 0) << m.s.reason;
        EXPECT_EQ((std::vector<int>{WAITING, HOMING, WAITING, SWINGUP}), m.modes);
        EXPECT_NEAR(offset, x0, 1e-9);  // the loop's position is the real one
        EXPECT_LT(std::fabs(q), 0.005);
        EXPECT_LE(max_force, m.c.homing_force);
        EXPECT_LT(max_speed, 1.01 * m.c.homing_speed);
        std::printf("homing from %+.1f m: a swing-up asked for after %.2f s\n", x0,
                    plan_at * m.c.period);
    }
}
