#include "supervisor.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "pendulum_ctrl_status_t.h"

enum {
    WAITING = PENDULUM_CTRL_STATUS_T_MODE_WAITING,
    SWINGUP = PENDULUM_CTRL_STATUS_T_MODE_SWINGUP,
    BALANCE = PENDULUM_CTRL_STATUS_T_MODE_BALANCE,
    SAFE = PENDULUM_CTRL_STATUS_T_MODE_SAFE,
    FAULT = PENDULUM_CTRL_STATUS_T_MODE_FAULT,
    STOPPED = PENDULUM_CTRL_STATUS_T_MODE_STOPPED,
    HOMING = PENDULUM_CTRL_STATUS_T_MODE_HOMING,
};

/* The cart must come this far inside the track limit before SAFE counts it as centred: so that
 * it is not caught at the edge again. */
#define CENTRED_MARGIN 0.05
/* Any cart speed beyond this is an impossible estimate, m/s. */
#define MAX_CART_SPEED 50.0
/* SAFE's re-centring move: a slow PD towards the centre (about 1 s), at most recentre_force. */
#define RECENTRE_KP 30.0
#define RECENTRE_KD 25.0

/*
 * The balance region. Inside it the upright LTI controller catches the rod at once:
 * - |wrap(q2)| <= 0.3 rad: the linearisation it is designed on holds (sin 0.3 is 1.5 % below
 *   0.3, cos 0.3 = 0.96).
 * - |wrap(q2) + q2dot / omega| <= 0.3: z = q2 + q2dot / omega is the upright rod's unstable
 *   mode, dz/dt = omega z - m1 ls a / (J omega) for a cart acceleration a, so the force can turn
 *   it while |z| < a_max / g, about 0.9 with 40 N on the 4.36 kg cart (less the friction). A
 *   third of that leaves room for the friction, the feedback's share of the force and the
 *   estimate's error; a rod at 0.3 rad falling at 1.3 rad/s is outside, one rising as fast is in.
 * - |q1| <= 0.3 m and |q1dot| <= 0.5 m/s: 0.17 m is left to the 0.47 m track limit for the
 *   catch's own travel (0.07 m from 0.05 rad at rest, in lockstep).
 * Measured at its edge in lockstep: a rod started at rest at -0.28 rad has fallen outside by
 * the end of start_delay and is swung up instead (up in 1.6 s); one started at 0.05 rad falling
 * at 1 rad/s is outside too, and its swing-up plan, from near upright, fails once (SAFE, then
 * caught after settle_time).
 */
#define CATCH_ANGLE 0.3
#define CATCH_MODE 0.3
#define CATCH_CART 0.3
#define CATCH_CART_SPEED 0.5

/*
 * The homing move: a velocity loop at homing_speed, at most homing_force. The stop is found when
 * the cart, having travelled STALL_TRAVEL towards it, has stood (below STALL_SPEED of the
 * homing speed) for STALL_TIME: so that the first instant of a move from rest is not a stall.
 * The way back is the same loop towards the centre, its speed falling off within RETURN_NEAR
 * of it; CENTRE_TOL and CENTRE_SPEED say it has arrived. The model's cart friction is fed
 * forward: without it the loop runs at 80 % of the speed (fr = 10 kg/s), and 3 N of Coulomb
 * friction would hold the cart 40 mm short of the centre.
 */
#define HOMING_KV 40.0          /* N per m/s: about 0.1 s to speed with the 4.36 kg cart */
#define HOMING_OVERSPEED 2.0    /* times homing_speed: the move is cut */
#define STALL_TRAVEL 0.01       /* m */
#define STALL_SPEED 0.3         /* times homing_speed */
#define STALL_TIME 0.1          /* s: 20 periods; the estimate settles at the stop in 5 */
#define RETURN_NEAR 0.1         /* m */
#define CENTRE_TOL 0.005        /* m */
#define CENTRE_SPEED 0.02       /* m/s */
#define FF_SPEED 0.01           /* m/s over which the Coulomb feedforward turns (tanh) */

#define SECOND_COMMANDER "another controller, started earlier, commands this bus"

/* One call's context, so that each transition is a short function of it. */
struct sup_ctx {
    const struct sup_config *cfg;
    struct sup_state *st;
    const struct sup_input *in;
    struct sup_output *out;
};

const char *sup_command_name(enum sup_command c)
{
    switch (c) {
    case SUP_CMD_NONE: return "NONE";
    case SUP_CMD_ARM: return "ARM";
    case SUP_CMD_DISARM: return "DISARM";
    case SUP_CMD_STOP: return "STOP";
    case SUP_CMD_FAULT_RESET: return "FAULT_RESET";
    case SUP_CMD_START: return "START";
    }
    return "unknown";
}

const char *sup_action_name(enum sup_action a)
{
    switch (a) {
    case SUP_ACT_ZERO: return "zero";
    case SUP_ACT_MOVE: return "move";
    case SUP_ACT_CONTROL: return "control";
    }
    return "unknown";
}

const char *sup_homing_name(enum sup_homing h)
{
    switch (h) {
    case SUP_HOMING_OFF: return "off";
    case SUP_HOMING_LEFT: return "left";
    case SUP_HOMING_RIGHT: return "right";
    case SUP_HOMING_OFFSET: return "offset";
    }
    return "unknown";
}

int sup_in_balance_region(const struct sup_config *cfg, const double x[MODEL_NX])
{
    const double q2 = model_wrap_angle(x[1]);
    return fabs(q2) <= CATCH_ANGLE && fabs(q2 + x[3] / cfg->omega) <= CATCH_MODE &&
           fabs(x[0]) <= CATCH_CART && fabs(x[2]) <= CATCH_CART_SPEED;
}

static void set_reason(struct sup_state *st, const char *fmt, va_list ap)
{
    vsnprintf(st->reason, sizeof st->reason, fmt, ap);
}

__attribute__((format(printf, 4, 5)))
static void set_mode(struct sup_ctx *c, int mode, int fault_code, const char *fmt, ...)
{
    struct sup_state *st = c->st;
    /* A reset from FAULT to SAFE is the way out of a fault, not a new one; nor is an
     * operator's restart through SAFE (fault code 0). */
    if ((mode == SAFE || mode == FAULT) && mode != st->mode && fault_code != 0 &&
        !(st->mode == FAULT && mode == SAFE)) {
        c->out->fault_entered = 1;
    }
    st->mode = mode;
    st->fault_code = fault_code;
    va_list ap;
    va_start(ap, fmt);
    set_reason(st, fmt, ap);
    va_end(ap);
    st->wait_time = 0.0;
    st->clear_time = 0.0;
    st->safe_time = 0.0;
    st->recentring = 0;
    st->brake_first = 0;
    st->planning = 0;
}

__attribute__((format(printf, 2, 3)))
static void say(struct sup_ctx *c, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    set_reason(c->st, fmt, ap);
    va_end(ap);
}

static int state_valid(const struct sup_config *cfg, const double x[MODEL_NX])
{
    for (int i = 0; i < MODEL_NX; i++) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return fabs(x[3]) < cfg->max_rate && fabs(x[2]) < MAX_CART_SPEED;
}

static int moving_mode(int mode)
{
    return mode == SWINGUP || mode == BALANCE;
}

static double clamp(double v, double lim)
{
    return fmax(-lim, fmin(lim, v));
}

/* A request goes out only while the planner is free; otherwise at a later period. */
static void post_plan(struct sup_ctx *c)
{
    if (c->in->plan != SUP_PLAN_IDLE) {
        return;
    }
    c->out->plan_request = 1;
    c->out->plan_due = c->in->t + c->st->plan_lead;
    memcpy(c->out->plan_x, c->in->x, sizeof c->out->plan_x);
    c->st->planning = 2;
}

/* A cart moving out faster than it can stop inside the track limit at the reference's
 * acceleration limit: no swing-up fits (the planner's every try leaves the track), so SAFE's
 * re-centring brakes and centres it first. @return 1 if so. */
static int cannot_stop(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    const double *x = c->in->x;
    if (ref_cart_stops_inside(x[0], x[2], cfg->stop_accel, cfg->track_limit)) {
        return 0;
    }
    set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_TRACK_LIMIT,
             "cart at %.3f m moving out at %.2f m/s cannot stop inside the track limit %.3f m: "
             "re-centring first", x[0], x[2], cfg->track_limit);
    c->st->brake_first = 1;
    return 1;
}

/* A new swing-up from the estimated state: zero force until the plan is ready. planning is 1
 * while the request waits for the planner, 2 once it is posted. */
static void request_plan(struct sup_ctx *c)
{
    if (cannot_stop(c)) {
        return;
    }
    set_mode(c, SWINGUP, 0, "planning a swing-up reference");
    c->st->planning = 1;
    c->st->plan_since = c->in->t;
    c->st->plan_lead = c->cfg->plan_lead;
    c->out->swingup_started = 1;
    post_plan(c);
}

/* The loop's cart position is the counter's plus @p offset from the next period on. */
static void set_cart_zero(struct sup_ctx *c, double offset)
{
    c->st->cart_offset = offset;
    c->out->set_cart_zero = 1;
    c->out->cart_offset = offset;
}

/* The homing move begins: a seek towards the configured end stop; with a known offset the zero
 * is set at once and the cart only returns to the centre. The move runs from the next period,
 * in the coordinates the zero gives. */
static void start_homing(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    if (cfg->homing == SUP_HOMING_OFFSET) {
        set_mode(c, HOMING, 0, "homing: the cart stood at %.3f m at power-on: to the centre",
                 cfg->homing_offset);
        set_cart_zero(c, cfg->homing_offset);
        st->homed = 1;
        st->home_phase = SUP_HOME_RETURN;
    } else {
        set_mode(c, HOMING, 0, "homing: a slow move to the %s end stop",
                 sup_homing_name(cfg->homing));
        st->home_phase = SUP_HOME_SEEK;
    }
    st->home_time = 0.0;
    st->home_start = c->in->x[0];
    st->home_moved = 0;
    st->stall_time = 0.0;
}

/* Motion from wherever the plant is: the homing first while the cart's zero is unknown; then a
 * catch inside the balance region, else a swing-up planned from the state as it is (the energy
 * law needs no rest). */
static void start_motion(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    const double *x = c->in->x;
    if (!st->homed) {
        start_homing(c);
    } else if (sup_in_balance_region(c->cfg, x)) {
        set_mode(c, BALANCE, 0, "caught in the balance region at %.3f rad, %.2f rad/s",
                 model_wrap_angle(x[1]), x[3]);
        c->out->start_balance = 1;
    } else {
        request_plan(c);
    }
}

/* An operator stops the motion: the rod may be swinging when it is allowed again. */
static void interrupt(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    st->interrupted = st->interrupted || st->resume_mode || moving_mode(st->mode) ||
                      st->mode == SAFE || st->mode == HOMING;
    st->resume_mode = 0;
}

/* Motion allowed again. Stopped from WAITING, it goes on as at start; stopped while it moved,
 * the rod may swing for minutes: SAFE's recovery from wherever it is, on the operator's account
 * rather than the automatic retries'. */
static void go_on(struct sup_ctx *c, const char *why)
{
    struct sup_state *st = c->st;
    if (!st->interrupted) {
        say(c, "%s", why);
        return;
    }
    st->interrupted = 0;
    set_mode(c, SAFE, 0, "%s: starting again from here", why);
    st->operator_retry = 1;
}

static void on_command(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    switch (c->in->command) {
    case SUP_CMD_NONE:
        break;
    case SUP_CMD_ARM:
        if (!st->armed) {
            st->armed = 1;
            if (st->mode == WAITING) {
                go_on(c, "armed by the operator");
            }
        }
        break;
    case SUP_CMD_DISARM:
        st->armed = 0;
        if (st->mode != FAULT && st->mode != STOPPED) {
            interrupt(c);
            set_mode(c, WAITING, 0, "disarmed by the operator: ARM to go on");
        }
        break;
    case SUP_CMD_STOP:
        /* A FAULT stays a FAULT: its force is zero already and only a reset clears it. */
        if (st->mode != FAULT && st->mode != STOPPED) {
            interrupt(c);
            set_mode(c, STOPPED, 0, "stopped by the operator: START to go on");
        }
        break;
    case SUP_CMD_START:
        if (st->mode == STOPPED) {
            set_mode(c, WAITING, 0, "started by the operator");
            if (st->armed) {
                go_on(c, "started by the operator");
            }
        }
        break;
    case SUP_CMD_FAULT_RESET:
        if (st->mode == FAULT) {
            st->retries_left = c->cfg->max_retries;
            st->operator_retry = 1;
            /* SAFE's recovery decides what is safe from here: the rod may be anywhere. */
            set_mode(c, SAFE, st->fault_code, "fault reset by the operator");
        }
        break;
    }
}

/* No sample for too long: zero force and wait; remember what to resume. @return 1 if stale. */
static int on_stale(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    const double age = c->in->sample_age;
    if (!(age > c->cfg->stale_timeout)) {
        return 0;
    }
    if (st->mode != WAITING) {
        const int was = st->mode;
        /* A swing-up still being planned resumes by planning again from the state then. */
        const int was_planning = st->mode == SWINGUP && st->planning;
        set_mode(c, WAITING, PENDULUM_CTRL_STATUS_T_FAULT_STALE_SAMPLES,
                 "no Q8 sample for %.0f ms", age * 1e3);
        /* A homing move is not resumed: SAFE's recovery starts it again where the cart is. */
        if (was == SWINGUP || was == BALANCE || was == SAFE || was == HOMING) {
            st->resume_mode = was == HOMING ? SAFE : was;
            st->resume_planning = was_planning;
            st->outage_start = c->in->t;
        }
    }
    return 1;
}

/* Samples are back on the same plant. After a short gap control carries on along the same
 * reference; after a longer one, or a gap in SAFE, the rod may be anywhere and swinging (a
 * lightly damped rod takes minutes to come to rest): SAFE's recovery, from where it is. */
static void on_samples_back(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    if (!st->resume_mode || st->mode != WAITING) {
        return;
    }
    /* The loop's time may step back onto the card's clock during the gap: never below 0. */
    const double gap = fmax(0.0, c->in->t - st->outage_start);
    const int mode = st->resume_mode;
    st->resume_mode = 0;
    if (mode != SAFE && gap <= c->cfg->resume_window) {
        set_mode(c, mode, 0, "samples back after a short gap");
        if (st->resume_planning) {
            st->planning = 1;
            st->plan_since = c->in->t;
            st->plan_lead = c->cfg->plan_lead;
            post_plan(c);
        }
    } else {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_STALE_SAMPLES,
                 "samples back after %.0f ms: starting again from here", gap * 1e3);
    }
}

/* No drive status for drive_timeout by the next period: a dead bridge is found within the
 * timeout of its last PENDULUM_DRIVE, never a period after it. */
static int drive_stale(const struct sup_ctx *c)
{
    return c->cfg->drive_timeout > 0.0 &&
           !(c->in->drive_age + c->cfg->period <= c->cfg->drive_timeout + 1e-9);
}

#define NOT_ARMED "not armed: ARM to start"

/* After start_delay of samples (the estimate's rates settle from zero), motion starts from
 * wherever the plant is, armed. */
static void in_waiting(struct sup_ctx *c, int valid)
{
    struct sup_state *st = c->st;
    st->wait_time += c->cfg->period;
    if (st->wait_time < c->cfg->start_delay - 1e-9 || !valid) {
        return;
    }
    if (st->armed) {
        start_motion(c);
    } else if (strcmp(st->reason, NOT_ARMED) != 0) {
        say(c, "%s", NOT_ARMED);
    }
}

/* Recover once the cause has been gone for settle_time: a catch or a new swing-up from wherever
 * the rod is (a lightly damped rod would take minutes to come to rest), or the homing again while
 * the cart's zero is unknown. A cart left near an end of the track does not come back by itself:
 * after settle_time of zero force it is re-centred, slowly and with a small force. Nothing moves
 * while disarmed. */
static void in_safe(struct sup_ctx *c, int valid)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    const double *x = c->in->x;
    const int cause_gone = valid && !c->in->drive_fault && !drive_stale(c) &&
                           !c->in->second_commander;
    /* Without a known zero the position means nothing: the homing finds the centre. A cart
     * that cannot stop inside the track limit is not centred; one that made this SAFE is braked
     * at once, not after settle_time (for any other cause the estimate may be what is wrong). */
    const int stops = !st->homed ||
                      ref_cart_stops_inside(x[0], x[2], cfg->stop_accel, cfg->track_limit);
    const int centred = !st->homed || (fabs(x[0]) < cfg->track_limit - CENTRED_MARGIN && stops);
    st->safe_time += cfg->period;
    st->clear_time = cause_gone && centred ? st->clear_time + cfg->period : 0.0;
    if (c->in->drive_back && st->fault_code == PENDULUM_CTRL_STATUS_T_FAULT_DRIVE) {
        /* The event of the drive's reset, with its cause; the recovery follows as always. */
        say(c, "the drive link is back (%s): starting again once settled", c->in->drive_back);
    }
    if (!st->armed) {
        return;
    }
    if (cause_gone && !centred && (st->safe_time >= cfg->settle_time || st->brake_first)) {
        if (!st->recentring) {
            st->recentring = 1;
            say(c, "re-centring the cart from %.3f m", x[0]);
        }
        if (cfg->recentre_force > 0.0) {
            c->out->action = SUP_ACT_MOVE;
            c->out->force = clamp(-RECENTRE_KP * x[0] - RECENTRE_KD * x[2], cfg->recentre_force);
        }
        return;
    }
    if (st->clear_time >= cfg->settle_time && !st->operator_retry) {
        if (st->retries_left <= 0) {
            set_mode(c, FAULT, st->fault_code,
                     "automatic retries used up: FAULT_RESET to try again");
        } else {
            st->retries_left--;
            start_motion(c);
        }
    } else if (st->clear_time >= cfg->settle_time && st->operator_retry) {
        st->operator_retry = 0;
        start_motion(c);
    }
}

/* Conditions that cut the force at once while moving; the track limit only once the cart's zero
 * is known and no homing move runs (that has limits of its own). @return 1 if one did. */
static int cut(struct sup_ctx *c, int valid, int track)
{
    const struct sup_config *cfg = c->cfg;
    const struct sup_input *in = c->in;
    if (!valid) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_BAD_STATE,
                 "impossible state estimate (NaN, infinite or too fast)");
    } else if (track && fabs(in->x[0]) > cfg->track_limit) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_TRACK_LIMIT,
                 "cart at %.3f m, beyond the track limit %.3f m", in->x[0], cfg->track_limit);
    } else if (in->drive_fault && in->drive_reason && in->drive_reason[0]) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_DRIVE, "the drive link: %s",
                 in->drive_reason);
    } else if (in->drive_fault) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_DRIVE,
                 "the drive reports a fault (error code 0x%04x)", in->drive_code & 0xffff);
    } else if (drive_stale(c)) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_DRIVE, "no drive status for %.0f ms",
                 fmin(in->drive_age, 1e6) * 1e3);
    } else if (in->second_commander) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_COMMANDER, "%s", SECOND_COMMANDER);
    } else {
        return 0;
    }
    return 1;
}

/*
 * The homing move, within its own limits in place of the track limit's: the force, twice the
 * speed, the time of each phase. The seek ends where the cart stalls: it is at the end stop
 * there, homing_stop from the centre, and the zero is set so; then back to the centre (the
 * coordinates change from the next period: this one's position is shifted here).
 */
static void in_homing(struct sup_ctx *c, int valid)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    const double v = c->in->x[2];
    double q1 = c->in->x[0];
    if (cut(c, valid, 0)) {
        return;
    }
    st->home_time += cfg->period;
    if (fabs(v) > HOMING_OVERSPEED * cfg->homing_speed) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_HOMING,
                 "homing: the cart at %.2f m/s, over twice homing.speed", v);
        return;
    }
    if (st->home_time > cfg->homing_timeout + 1e-9) {
        if (st->home_phase == SUP_HOME_SEEK) {
            set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_HOMING,
                     "homing: no end stop within %.1f s (the cart moved %.3f m)",
                     cfg->homing_timeout, q1 - st->home_start);
        } else {
            set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_HOMING,
                     "homing: not back at the centre within %.1f s (at %.3f m)",
                     cfg->homing_timeout, q1);
        }
        return;
    }
    double target = 0.0;
    if (st->home_phase == SUP_HOME_SEEK) {
        const double dir = cfg->homing == SUP_HOMING_LEFT ? -1.0 : 1.0;
        st->home_moved = st->home_moved || dir * (q1 - st->home_start) >= STALL_TRAVEL;
        const int standing = st->home_moved && fabs(v) < STALL_SPEED * cfg->homing_speed;
        st->stall_time = standing ? st->stall_time + cfg->period : 0.0;
        if (st->stall_time < STALL_TIME - 1e-9) {
            target = dir * cfg->homing_speed;
        } else {
            const double offset = dir * cfg->homing_stop - (q1 - st->cart_offset);
            q1 += offset - st->cart_offset;
            set_cart_zero(c, offset);
            st->homed = 1;
            st->home_phase = SUP_HOME_RETURN;
            st->home_time = 0.0;
            say(c, "homing: the %s end stop found, the cart's zero set: to the centre",
                sup_homing_name(cfg->homing));
        }
    }
    if (st->home_phase == SUP_HOME_RETURN) {
        if (fabs(q1) < CENTRE_TOL && fabs(v) < CENTRE_SPEED) {
            set_mode(c, WAITING, 0, "homed: the card's zero is at %.3f m", st->cart_offset);
            return;
        }
        target = clamp(-q1 / RETURN_NEAR * cfg->homing_speed, cfg->homing_speed);
    }
    const double ff = cfg->cart_fr * target + cfg->cart_fc * tanh(target / FF_SPEED);
    c->out->action = SUP_ACT_MOVE;
    c->out->force = clamp(HOMING_KV * (target - v) + ff, cfg->homing_force);
}

/* While a plan is asked for: zero force, adopt it when it is ready. @return 1 when adopted. */
static int while_planning(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    const struct sup_input *in = c->in;
    if (st->planning == 1) {
        post_plan(c);
    } else {
        switch (in->plan) {
        case SUP_PLAN_READY:
            set_mode(c, SWINGUP, 0, "%s", "");
            c->out->adopt_plan = 1;
            return 1;
        case SUP_PLAN_FAILED:
            set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_REFERENCE,
                     "no feasible swing-up reference: %s", ref_status_name(in->plan_status));
            return 0;
        case SUP_PLAN_LATE:
            /* Thrown away: ask again from the state now, once the planner is free, with twice
             * the lead (a loaded host starves the worker for a while), within the deadline. */
            st->plan_lead = fmin(2.0 * st->plan_lead, 0.5 * c->cfg->plan_timeout);
            st->planning = 1;
            post_plan(c);
            break;
        case SUP_PLAN_IDLE:
            st->planning = 1;
            post_plan(c);
            break;
        case SUP_PLAN_PENDING:
            break;
        }
    }
    if (in->t - st->plan_since > c->cfg->plan_timeout + 1e-9) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_REFERENCE,
                 "no swing-up plan within %.0f ms", c->cfg->plan_timeout * 1e3);
    }
    return 0;
}

static void step(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    const struct sup_input *in = c->in;

    on_command(c);
    if (in->plant_restarted) {
        st->resume_mode = 0;
        /* The card counts from where the cart stands again: its zero is to be found again. */
        st->homed = cfg->homing == SUP_HOMING_OFF;
        if (st->cart_offset != 0.0) {
            set_cart_zero(c, 0.0);
        }
        if (st->mode != FAULT && st->mode != STOPPED) {
            set_mode(c, WAITING, 0, "the plant restarted: zeroing again");
        }
    }
    if (!in->have_plant || st->mode == STOPPED || st->mode == FAULT) {
        return;
    }
    if (on_stale(c)) {
        return;
    }
    on_samples_back(c);

    const double *x = in->x;
    const int valid = state_valid(cfg, x);
    if ((st->mode == WAITING || st->mode == HOMING) && in->second_commander) {
        /* Said at once, not at the first swing-up: this one will not command. */
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_COMMANDER, "%s", SECOND_COMMANDER);
    }
    if (st->mode == HOMING) {
        in_homing(c, valid);
        return;
    }
    if (st->mode == WAITING) {
        in_waiting(c, valid);
    } else if (st->mode == SAFE) {
        in_safe(c, valid);
    }
    /* A homing started here moves from the next period, in the coordinates its zero gives. */
    if (!moving_mode(st->mode) || cut(c, valid, 1)) {
        return;
    }
    if (st->planning) {
        if (while_planning(c)) {
            c->out->action = SUP_ACT_CONTROL;
        }
        return;
    }
    if (in->last_control && in->solve_status != MPC_OK) {
        set_mode(c, SAFE, PENDULUM_CTRL_STATUS_T_FAULT_SOLVER,
                 "predictive control solve failed: %s", mpc_status_name(in->solve_status));
        return;
    }
    /* Fallen while balancing, or far off the swing-up reference: a new reference from here. */
    if ((st->mode == BALANCE && fabs(model_wrap_angle(x[1])) > cfg->fall_angle) ||
        (st->mode == SWINGUP && in->last_control &&
         fabs(in->track_error) > cfg->track_error_max)) {
        request_plan(c);
        return;
    }
    if (st->mode == SWINGUP && in->last_control && !in->on_swingup) {
        set_mode(c, BALANCE, 0, "%s", "");
    }
    c->out->action = SUP_ACT_CONTROL;
}

void sup_init(const struct sup_config *cfg, struct sup_state *st)
{
    memset(st, 0, sizeof *st);
    st->mode = WAITING;
    st->armed = cfg->arm_at_start != 0;
    st->retries_left = cfg->max_retries;
    st->homed = cfg->homing == SUP_HOMING_OFF;
    snprintf(st->reason, sizeof st->reason, "waiting for the first Q8 sample");
}

void sup_step(const struct sup_config *cfg, struct sup_state *st, const struct sup_input *in,
              struct sup_output *out)
{
    memset(out, 0, sizeof *out);
    const int from = st->mode, from_fault = st->fault_code;
    char from_reason[sizeof st->reason];
    memcpy(from_reason, st->reason, sizeof from_reason);
    struct sup_ctx c = {cfg, st, in, out};
    step(&c);
    out->from_mode = from;
    out->event = st->mode != from || st->fault_code != from_fault ||
                 strcmp(st->reason, from_reason) != 0;
}

void sup_stop(struct sup_state *st, const char *reason, struct sup_output *out)
{
    memset(out, 0, sizeof *out);
    out->from_mode = st->mode;
    out->event = 1;
    st->mode = STOPPED;
    st->fault_code = 0;
    st->planning = 0;
    snprintf(st->reason, sizeof st->reason, "%s", reason);
}
