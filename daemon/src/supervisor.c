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

enum {
    FAULT_STALE = PENDULUM_CTRL_STATUS_T_FAULT_STALE_SAMPLES,
    FAULT_STATE = PENDULUM_CTRL_STATUS_T_FAULT_BAD_STATE,
    FAULT_TRACK = PENDULUM_CTRL_STATUS_T_FAULT_TRACK_LIMIT,
    FAULT_DRIVE = PENDULUM_CTRL_STATUS_T_FAULT_DRIVE,
    FAULT_SOLVER = PENDULUM_CTRL_STATUS_T_FAULT_SOLVER,
    FAULT_REFERENCE = PENDULUM_CTRL_STATUS_T_FAULT_REFERENCE,
    FAULT_HOMING = PENDULUM_CTRL_STATUS_T_FAULT_HOMING,
    FAULT_RIVAL = PENDULUM_CTRL_STATUS_T_FAULT_COMMANDER,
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

/*
 * Each period's inputs are classified into events first (classify), in the order they are
 * taken; each event is then looked up in the one transition table below (rows), against the
 * mode the supervisor is in at that moment, so that a transition early in a period is seen by
 * the events after it (an ARM in WAITING after start_delay starts the motion in that period).
 */
enum sup_event {
    EV_ARM, EV_DISARM, EV_STOP, EV_START, EV_FAULT_RESET, /* an operator's command */
    EV_RESTARTED,      /* the card counts from zero again: the plant was powered up again */
    EV_NO_PLANT,       /* no sample yet */
    EV_STALE,          /* no sample for stale_timeout */
    EV_SAMPLES,        /* samples coming */
    EV_PERIOD,         /* a period of samples: WAITING's and SAFE's timers */
    EV_BAD_STATE,      /* the estimate is NaN, infinite or impossibly fast */
    EV_TRACK_LIMIT,    /* the cart beyond the track limit */
    EV_DRIVE_FAULT,    /* the drive, or its link, reports a fault */
    EV_DRIVE_SILENT,   /* no drive status for drive_timeout (a drive configured) */
    EV_RIVAL,          /* another controller, started earlier, commands the bus */
    EV_PLAN_READY, EV_PLAN_FAILED, EV_PLAN_LATE, EV_PLAN_FREE, EV_PLAN_BUSY, /* the planner */
    EV_CONTROL,        /* the motion's own checks: the solve, a fall, the end of the swing-up;
                          the homing move */
};

/* One call's context: the guards and actions of the table read and write it. */
struct sup_ctx {
    const struct sup_config *cfg;
    struct sup_state *st;
    const struct sup_input *in;
    struct sup_output *out;
    int valid;             /* the estimate is possible (state_valid) */
    int was_mode;          /* the mode before the row being taken */
    int was_planning;      /* ... and whether it was planning */
    unsigned entered;      /* the modes entered in this period, a bit each */
    double q1;             /* the cart's position this period (a homing's zero shifts it) */
};

/* The row's next mode, beside the modes themselves. */
enum { SAME = -1, BACK = -2, MOTION = -3, PLAN = -4 };
/* The fault code a row keeps. */
#define KEEP (-1)
/* What follows a row: the next event; the end of the period; the same event again in the new
 * mode; the rows after this one for the same event. */
enum sup_then { NEXT, DONE, AGAIN, ALSO };

struct sup_row {
    unsigned modes;            /* a bit per mode (M(...)) */
    enum sup_event event;
    int (*guard)(const struct sup_ctx *c);   /* NULL: always */
    int next;                  /* a mode, SAME, BACK (where a gap began), MOTION (start_motion) or
                                  PLAN (plan_swing_up): the last two chosen by the action */
    int fault;                 /* the fault code of the mode entered (KEEP: as it is) */
    enum sup_then then;
    void (*action)(struct sup_ctx *c);       /* after the mode is entered (NULL: none) */
    const char *why;           /* the reason (NULL: the action says it, or none) */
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

#define M(mode) (1u << (mode))
#define ANY (M(WAITING) | M(SWINGUP) | M(BALANCE) | M(SAFE) | M(FAULT) | M(STOPPED) | M(HOMING))
#define HELD (M(FAULT) | M(STOPPED))   /* only an operator's command moves these */
#define LIVE (ANY & ~HELD)
#define MOVING (M(SWINGUP) | M(BALANCE))

static void set_reason(struct sup_state *st, const char *fmt, va_list ap)
{
    vsnprintf(st->reason, sizeof st->reason, fmt, ap);
}

/* The mode changes (or begins again): its timers start from zero and any plan is dropped; the
 * change is an event, and a fault entered (SAFE or FAULT with a cause) is counted. A reset from
 * FAULT to SAFE is the way out of a fault, not a new one; nor is an operator's restart through
 * SAFE (fault code 0). */
static void enter(struct sup_ctx *c, int mode, int fault_code, const char *why)
{
    struct sup_state *st = c->st;
    if ((mode == SAFE || mode == FAULT) && mode != st->mode && fault_code != 0 &&
        !(st->mode == FAULT && mode == SAFE)) {
        c->out->fault_entered = 1;
    }
    st->mode = mode;
    st->fault_code = fault_code;
    snprintf(st->reason, sizeof st->reason, "%s", why);
    st->wait_time = 0.0;
    st->clear_time = 0.0;
    st->safe_time = 0.0;
    st->recentring = 0;
    st->brake_first = 0;
    st->told_not_armed = 0;
    st->planning = SUP_PLANNING_NONE;
    c->entered |= M(mode);
    c->out->event = 1;
}

/* New words for the mode the supervisor stays in: an event of their own. */
__attribute__((format(printf, 2, 3)))
static void say(struct sup_ctx *c, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    set_reason(c->st, fmt, ap);
    va_end(ap);
    c->out->event = 1;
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

static double clamp(double v, double lim)
{
    return fmax(-lim, fmin(lim, v));
}

/* No drive status for drive_timeout by the next period: a dead bridge is found within the
 * timeout of its last PENDULUM_DRIVE, never a period after it. */
static int drive_silent(const struct sup_ctx *c)
{
    return c->cfg->drive_timeout > 0.0 &&
           !(c->in->drive_age + c->cfg->period <= c->cfg->drive_timeout + 1e-9);
}

/* SAFE's cause gone: a possible estimate, the drive well and heard, no rival. */
static int cause_gone(const struct sup_ctx *c)
{
    return c->valid && !c->in->drive_fault && !drive_silent(c) && !c->in->second_commander;
}

/* The cart can stop inside the track limit at the reference's acceleration limit. */
static int stops_inside(const struct sup_ctx *c)
{
    const double *x = c->in->x;
    return ref_cart_stops_inside(x[0], x[2], c->cfg->stop_accel, c->cfg->track_limit);
}

/* The cart far enough inside the track limit not to be caught at its edge again, and able to
 * stop there (without a known zero the position means nothing: the homing finds the centre). */
static int centred(const struct sup_ctx *c)
{
    return !c->st->homed ||
           (fabs(c->in->x[0]) < c->cfg->track_limit - CENTRED_MARGIN && stops_inside(c));
}

/* --- guards: pure functions of the context */

static int g_disarmed(const struct sup_ctx *c) { return !c->st->armed; }
static int g_disarmed_cut(const struct sup_ctx *c) { return !c->st->armed && c->st->interrupted; }
static int g_armed_cut(const struct sup_ctx *c) { return c->st->armed && c->st->interrupted; }
static int g_rival(const struct sup_ctx *c) { return c->in->second_commander; }

/* A gap in the samples began in a mode that may go on after it. */
static int g_back_soon(const struct sup_ctx *c)
{
    const struct sup_state *st = c->st;
    /* The loop's time may step back onto the card's clock during the gap: never below 0. */
    return st->resume_mode && st->resume_mode != SAFE &&
           fmax(0.0, c->in->t - st->outage_start) <= c->cfg->resume_window;
}

static int g_back_late(const struct sup_ctx *c) { return c->st->resume_mode != 0; }

/* WAITING: start_delay of samples (the estimate's rates settle from zero) with a possible
 * estimate. */
static int g_due(const struct sup_ctx *c)
{
    return c->st->wait_time >= c->cfg->start_delay - 1e-9 && c->valid;
}

static int g_due_armed(const struct sup_ctx *c) { return g_due(c) && c->st->armed; }
static int g_due_untold(const struct sup_ctx *c) { return g_due(c) && !c->st->told_not_armed; }

static int g_drive_back(const struct sup_ctx *c)
{
    return c->in->drive_back && c->st->fault_code == PENDULUM_CTRL_STATUS_T_FAULT_DRIVE;
}

/* SAFE: the cause gone and settle_time of zero force passed, but the cart near an end; a cart
 * whose stop made this SAFE is braked at once (for any other cause the estimate may be what is
 * wrong). */
static int g_recentre(const struct sup_ctx *c)
{
    return c->st->armed && cause_gone(c) && !centred(c) &&
           (c->st->safe_time >= c->cfg->settle_time || c->st->brake_first);
}

/* SAFE: the cause gone settle_time, the cart centred. */
static int g_settled(const struct sup_ctx *c)
{
    return c->st->armed && c->st->clear_time >= c->cfg->settle_time;
}

static int g_retry(const struct sup_ctx *c)
{
    return g_settled(c) && !c->st->operator_retry && c->st->retries_left > 0;
}

static int g_no_retry(const struct sup_ctx *c)
{
    return g_settled(c) && !c->st->operator_retry && c->st->retries_left <= 0;
}

static int g_operator_retry(const struct sup_ctx *c)
{
    return g_settled(c) && c->st->operator_retry;
}

/* The mode's motion has begun: not a homing entered in this period (it moves from the next,
 * in the coordinates its zero gives). */
static int g_moves(const struct sup_ctx *c)
{
    return c->st->mode != HOMING || !(c->entered & M(HOMING));
}

static int g_moves_words(const struct sup_ctx *c)
{
    return g_moves(c) && c->in->drive_reason && c->in->drive_reason[0];
}

static int g_asked(const struct sup_ctx *c) { return c->st->planning != SUP_PLANNING_NONE; }
static int g_posted(const struct sup_ctx *c) { return c->st->planning == SUP_PLANNING_POSTED; }

static int g_plan_overdue(const struct sup_ctx *c)
{
    return g_asked(c) && c->in->t - c->st->plan_since > c->cfg->plan_timeout + 1e-9;
}

static int g_solve_failed(const struct sup_ctx *c)
{
    return c->in->last_control && c->in->solve_status != MPC_OK;
}

static int g_fallen(const struct sup_ctx *c)
{
    return fabs(model_wrap_angle(c->in->x[1])) > c->cfg->fall_angle;
}

static int g_off_reference(const struct sup_ctx *c)
{
    return c->in->last_control && fabs(c->in->track_error) > c->cfg->track_error_max;
}

static int g_swingup_over(const struct sup_ctx *c)
{
    return c->in->last_control && !c->in->on_swingup;
}

static int g_overspeed(const struct sup_ctx *c)
{
    return g_moves(c) && fabs(c->in->x[2]) > HOMING_OVERSPEED * c->cfg->homing_speed;
}

static int g_home_late(const struct sup_ctx *c)
{
    return g_moves(c) && c->st->home_time > c->cfg->homing_timeout + 1e-9;
}

static int g_seek_late(const struct sup_ctx *c)
{
    return g_home_late(c) && c->st->home_phase == SUP_HOME_SEEK;
}

static int g_seeking(const struct sup_ctx *c)
{
    return g_moves(c) && c->st->home_phase == SUP_HOME_SEEK;
}

static int g_stalled(const struct sup_ctx *c)
{
    return g_moves(c) && c->st->home_phase == SUP_HOME_SEEK &&
           c->st->stall_time >= STALL_TIME - 1e-9;
}

static int g_home_centred(const struct sup_ctx *c)
{
    return g_moves(c) && c->st->home_phase == SUP_HOME_RETURN && fabs(c->q1) < CENTRE_TOL &&
           fabs(c->in->x[2]) < CENTRE_SPEED;
}

/* --- actions: run after the row's mode is entered */

static void a_arm(struct sup_ctx *c) { c->st->armed = 1; }
static void a_disarm(struct sup_ctx *c) { c->st->armed = 0; }

/* An operator stops the motion: the rod may be swinging when it is allowed again. */
static void a_cut(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    const int was = c->was_mode;
    st->interrupted = st->interrupted || st->resume_mode || was == SWINGUP || was == BALANCE ||
                      was == SAFE || was == HOMING;
    st->resume_mode = 0;
}

static void a_disarm_cut(struct sup_ctx *c)
{
    a_disarm(c);
    a_cut(c);
}

/* Motion allowed again after it was cut: SAFE's recovery from wherever the rod is (it may swing
 * for minutes), on the operator's account rather than the automatic retries'. */
static void a_go_on(struct sup_ctx *c)
{
    c->st->interrupted = 0;
    c->st->operator_retry = 1;
}

static void a_arm_go_on(struct sup_ctx *c)
{
    a_arm(c);
    a_go_on(c);
}

static void a_fault_reset(struct sup_ctx *c)
{
    c->st->retries_left = c->cfg->max_retries;
    c->st->operator_retry = 1;
}

/* The loop's cart position is the counter's plus @p offset from the next period on. */
static void set_cart_zero(struct sup_ctx *c, double offset)
{
    c->st->cart_offset = offset;
    c->out->set_cart_zero = 1;
    c->out->cart_offset = offset;
}

/* The card counts from where the cart stands again: its zero is to be found again. */
static void a_rezero(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    st->resume_mode = 0;
    st->homed = c->cfg->homing == SUP_HOMING_OFF;
    if (st->cart_offset != 0.0) {
        set_cart_zero(c, 0.0);
    }
}

/* A gap begins: what to go on with once samples are back (a homing move is not resumed:
 * SAFE's recovery starts it again where the cart is; a swing-up still being planned is planned
 * again from the state then). */
static void a_gap(struct sup_ctx *c)
{
    struct sup_state *st = c->st;
    say(c, "no Q8 sample for %.0f ms", c->in->sample_age * 1e3);
    st->resume_mode = c->was_mode == HOMING ? SAFE : c->was_mode;
    st->resume_planning = c->was_mode == SWINGUP && c->was_planning;
    st->outage_start = c->in->t;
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
    c->st->planning = SUP_PLANNING_POSTED;
}

/* A plan is wanted from now: zero force until it is ready. */
static void want_plan(struct sup_ctx *c)
{
    c->st->planning = SUP_PLANNING_ASKED;
    c->st->plan_since = c->in->t;
    c->st->plan_lead = c->cfg->plan_lead;
    post_plan(c);
}

/* A new swing-up from the estimated state (PLAN): zero force until the plan is ready. A cart
 * moving out faster than it can stop inside the track limit has none (the planner's every try
 * leaves the track): SAFE's re-centring brakes and centres it first. */
static void plan_swing_up(struct sup_ctx *c)
{
    const double *x = c->in->x;
    if (!stops_inside(c)) {
        enter(c, SAFE, FAULT_TRACK, "");
        say(c, "cart at %.3f m moving out at %.2f m/s cannot stop inside the track limit %.3f m: "
            "re-centring first", x[0], x[2], c->cfg->track_limit);
        c->st->brake_first = 1;
        return;
    }
    enter(c, SWINGUP, 0, "planning a swing-up reference");
    c->out->swingup_started = 1;
    want_plan(c);
}

/* The short gap is over: the mode goes on, a plan being made is asked for again. */
static void a_resume(struct sup_ctx *c)
{
    c->st->resume_mode = 0;
    if (c->st->resume_planning) {
        want_plan(c);
    }
}

static void a_back_late(struct sup_ctx *c)
{
    c->st->resume_mode = 0;
    say(c, "samples back after %.0f ms: starting again from here",
        fmax(0.0, c->in->t - c->st->outage_start) * 1e3);
}

/* The homing move begins: a seek towards the configured end stop; with a known offset the zero
 * is set at once and the cart only returns to the centre. */
static void start_homing(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    if (cfg->homing == SUP_HOMING_OFFSET) {
        enter(c, HOMING, 0, "");
        say(c, "homing: the cart stood at %.3f m at power-on: to the centre", cfg->homing_offset);
        set_cart_zero(c, cfg->homing_offset);
        st->homed = 1;
        st->home_phase = SUP_HOME_RETURN;
    } else {
        enter(c, HOMING, 0, "");
        say(c, "homing: a slow move to the %s end stop", sup_homing_name(cfg->homing));
        st->home_phase = SUP_HOME_SEEK;
    }
    st->home_time = 0.0;
    st->home_start = c->in->x[0];
    st->home_moved = 0;
    st->stall_time = 0.0;
}

/* Motion from wherever the plant is (MOTION): the homing first while the cart's zero is
 * unknown; then a catch inside the balance region, else a swing-up planned from the state as
 * it is (the energy law needs no rest). */
static void start_motion(struct sup_ctx *c)
{
    const double *x = c->in->x;
    if (!c->st->homed) {
        start_homing(c);
    } else if (sup_in_balance_region(c->cfg, x)) {
        enter(c, BALANCE, 0, "");
        say(c, "caught in the balance region at %.3f rad, %.2f rad/s", model_wrap_angle(x[1]),
            x[3]);
        c->out->start_balance = 1;
    } else {
        plan_swing_up(c);
    }
}

static void a_tell_not_armed(struct sup_ctx *c) { c->st->told_not_armed = 1; }

static void a_retry(struct sup_ctx *c)
{
    c->st->retries_left--;
    start_motion(c);
}

static void a_operator_retry(struct sup_ctx *c)
{
    c->st->operator_retry = 0;
    start_motion(c);
}

static void a_drive_back(struct sup_ctx *c)
{
    /* The event of the drive's reset, with its cause; the recovery follows as always. */
    say(c, "the drive link is back (%s): starting again once settled", c->in->drive_back);
}

/* SAFE's re-centring: a slow PD towards the centre, at most recentre_force. */
static void a_recentre(struct sup_ctx *c)
{
    const double *x = c->in->x;
    if (!c->st->recentring) {
        c->st->recentring = 1;
        say(c, "re-centring the cart from %.3f m", x[0]);
    }
    if (c->cfg->recentre_force > 0.0) {
        c->out->action = SUP_ACT_MOVE;
        c->out->force = clamp(-RECENTRE_KP * x[0] - RECENTRE_KD * x[2], c->cfg->recentre_force);
    }
}

static void a_track_limit(struct sup_ctx *c)
{
    say(c, "cart at %.3f m, beyond the track limit %.3f m", c->in->x[0], c->cfg->track_limit);
}

static void a_drive_words(struct sup_ctx *c) { say(c, "the drive link: %s", c->in->drive_reason); }

static void a_drive_code(struct sup_ctx *c)
{
    say(c, "the drive reports a fault (error code 0x%04x)", c->in->drive_code & 0xffff);
}

static void a_drive_silent(struct sup_ctx *c)
{
    say(c, "no drive status for %.0f ms", fmin(c->in->drive_age, 1e6) * 1e3);
}

static void a_adopt(struct sup_ctx *c)
{
    c->out->adopt_plan = 1;
    c->out->action = SUP_ACT_CONTROL;
}

static void a_plan_failed(struct sup_ctx *c)
{
    say(c, "no feasible swing-up reference: %s", ref_status_name(c->in->plan_status));
}

/* Thrown away: asked again from the state now, once the planner is free, with twice the lead (a
 * loaded host starves the worker for a while), within the deadline. */
static void a_plan_later(struct sup_ctx *c)
{
    c->st->plan_lead = fmin(2.0 * c->st->plan_lead, 0.5 * c->cfg->plan_timeout);
    c->st->planning = SUP_PLANNING_ASKED;
    post_plan(c);
}

static void a_post(struct sup_ctx *c)
{
    c->st->planning = SUP_PLANNING_ASKED;
    post_plan(c);
}

static void a_plan_overdue(struct sup_ctx *c)
{
    say(c, "no swing-up plan within %.0f ms", c->cfg->plan_timeout * 1e3);
}

static void a_solve_failed(struct sup_ctx *c)
{
    say(c, "predictive control solve failed: %s", mpc_status_name(c->in->solve_status));
}

static void a_control(struct sup_ctx *c) { c->out->action = SUP_ACT_CONTROL; }

static void a_overspeed(struct sup_ctx *c)
{
    say(c, "homing: the cart at %.2f m/s, over twice homing.speed", c->in->x[2]);
}

static void a_seek_late(struct sup_ctx *c)
{
    say(c, "homing: no end stop within %.1f s (the cart moved %.3f m)", c->cfg->homing_timeout,
        c->q1 - c->st->home_start);
}

static void a_return_late(struct sup_ctx *c)
{
    say(c, "homing: not back at the centre within %.1f s (at %.3f m)", c->cfg->homing_timeout,
        c->q1);
}

/* The seek has stalled: the cart is at the end stop, homing_stop from the centre, and the zero
 * is set so; then back to the centre (the coordinates change from the next period: this one's
 * position is shifted here). */
static void a_stop_found(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    const double dir = cfg->homing == SUP_HOMING_LEFT ? -1.0 : 1.0;
    const double offset = dir * cfg->homing_stop - (c->q1 - st->cart_offset);
    c->q1 += offset - st->cart_offset;
    set_cart_zero(c, offset);
    st->homed = 1;
    st->home_phase = SUP_HOME_RETURN;
    st->home_time = 0.0;
    say(c, "homing: the %s end stop found, the cart's zero set: to the centre",
        sup_homing_name(cfg->homing));
}

static void a_homed(struct sup_ctx *c)
{
    say(c, "homed: the card's zero is at %.3f m", c->st->cart_offset);
}

/* The homing move: a velocity loop towards the end stop, then back to the centre with its
 * speed falling off near it, the model's cart friction fed forward. */
static void a_homing_move(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    double target;
    if (c->st->home_phase == SUP_HOME_SEEK) {
        target = (cfg->homing == SUP_HOMING_LEFT ? -1.0 : 1.0) * cfg->homing_speed;
    } else {
        target = clamp(-c->q1 / RETURN_NEAR * cfg->homing_speed, cfg->homing_speed);
    }
    const double ff = cfg->cart_fr * target + cfg->cart_fc * tanh(target / FF_SPEED);
    c->out->action = SUP_ACT_MOVE;
    c->out->force = clamp(HOMING_KV * (target - c->in->x[2]) + ff, cfg->homing_force);
}

/* The seek's stall: having travelled STALL_TRAVEL towards the stop (so that the first instant
 * of a move from rest is not one), the cart stands below STALL_SPEED of the homing speed. */
static void a_count_stall(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    const double dir = cfg->homing == SUP_HOMING_LEFT ? -1.0 : 1.0;
    st->home_moved = st->home_moved || dir * (c->q1 - st->home_start) >= STALL_TRAVEL;
    const int standing = st->home_moved && fabs(c->in->x[2]) < STALL_SPEED * cfg->homing_speed;
    st->stall_time = standing ? st->stall_time + cfg->period : 0.0;
}

#define NOT_ARMED "not armed: ARM to start"

/*
 * The transitions. For each event, the first row whose mode, event and guard match is taken:
 * its mode entered (with the fault code and the reason), then its action run; then the next
 * event, or none (DONE), or the same event in the new mode (AGAIN), or the rows below for the
 * same event (ALSO). An event that no row takes changes nothing.
 */
static const struct sup_row rows[] = {
    /* modes               event            guard             next     fault            then   action            reason */
    {M(WAITING),           EV_ARM,          g_disarmed_cut,   SAFE,    0,               NEXT,  a_arm_go_on,      "armed by the operator: starting again from here"},
    {M(WAITING),           EV_ARM,          g_disarmed,       SAME,    0,               NEXT,  a_arm,            "armed by the operator"},
    {ANY,                  EV_ARM,          g_disarmed,       SAME,    0,               NEXT,  a_arm,            NULL},
    {LIVE,                 EV_DISARM,       NULL,             WAITING, 0,               NEXT,  a_disarm_cut,     "disarmed by the operator: ARM to go on"},
    {HELD,                 EV_DISARM,       NULL,             SAME,    0,               NEXT,  a_disarm,         NULL},
    {LIVE,                 EV_STOP,         NULL,             STOPPED, 0,               NEXT,  a_cut,            "stopped by the operator: START to go on"},
    {M(STOPPED),           EV_START,        g_armed_cut,      SAFE,    0,               NEXT,  a_go_on,          "started by the operator: starting again from here"},
    {M(STOPPED),           EV_START,        NULL,             WAITING, 0,               NEXT,  NULL,             "started by the operator"},
    {M(FAULT),             EV_FAULT_RESET,  NULL,             SAFE,    KEEP,            NEXT,  a_fault_reset,    "fault reset by the operator"},
    {LIVE,                 EV_RESTARTED,    NULL,             WAITING, 0,               NEXT,  a_rezero,         "the plant restarted: zeroing again"},
    {HELD,                 EV_RESTARTED,    NULL,             SAME,    0,               NEXT,  a_rezero,         NULL},
    {ANY,                  EV_NO_PLANT,     NULL,             SAME,    0,               DONE,  NULL,             NULL},
    {HELD|M(WAITING),      EV_STALE,        NULL,             SAME,    0,               DONE,  NULL,             NULL},
    {LIVE,                 EV_STALE,        NULL,             WAITING, FAULT_STALE,     DONE,  a_gap,            NULL},
    {HELD,                 EV_SAMPLES,      NULL,             SAME,    0,               DONE,  NULL,             NULL},
    {M(WAITING),           EV_SAMPLES,      g_back_soon,      BACK,    0,               NEXT,  a_resume,         "samples back after a short gap"},
    {M(WAITING),           EV_SAMPLES,      g_back_late,      SAFE,    FAULT_STALE,     NEXT,  a_back_late,      NULL},
    {M(WAITING)|M(HOMING), EV_PERIOD,       g_rival,          SAFE,    FAULT_RIVAL,     AGAIN, NULL,             SECOND_COMMANDER},
    {M(WAITING),           EV_PERIOD,       g_due_armed,      MOTION,  0,               NEXT,  start_motion,     NULL},
    {M(WAITING),           EV_PERIOD,       g_due_untold,     SAME,    0,               NEXT,  a_tell_not_armed, NOT_ARMED},
    {M(SAFE),              EV_PERIOD,       g_drive_back,     SAME,    0,               ALSO,  a_drive_back,     NULL},
    {M(SAFE),              EV_PERIOD,       g_recentre,       SAME,    0,               NEXT,  a_recentre,       NULL},
    {M(SAFE),              EV_PERIOD,       g_no_retry,       FAULT,   KEEP,            NEXT,  NULL,             "automatic retries used up: FAULT_RESET to try again"},
    {M(SAFE),              EV_PERIOD,       g_retry,          MOTION,  0,               NEXT,  a_retry,          NULL},
    {M(SAFE),              EV_PERIOD,       g_operator_retry, MOTION,  0,               NEXT,  a_operator_retry, NULL},
    {MOVING|M(HOMING),     EV_BAD_STATE,    g_moves,          SAFE,    FAULT_STATE,     DONE,  NULL,             "impossible state estimate (NaN, infinite or too fast)"},
    {MOVING,               EV_TRACK_LIMIT,  NULL,             SAFE,    FAULT_TRACK,     DONE,  a_track_limit,    NULL},
    {MOVING|M(HOMING),     EV_DRIVE_FAULT,  g_moves_words,    SAFE,    FAULT_DRIVE,     DONE,  a_drive_words,    NULL},
    {MOVING|M(HOMING),     EV_DRIVE_FAULT,  g_moves,          SAFE,    FAULT_DRIVE,     DONE,  a_drive_code,     NULL},
    {MOVING|M(HOMING),     EV_DRIVE_SILENT, g_moves,          SAFE,    FAULT_DRIVE,     DONE,  a_drive_silent,   NULL},
    {MOVING,               EV_RIVAL,        NULL,             SAFE,    FAULT_RIVAL,     DONE,  NULL,             SECOND_COMMANDER},
    {M(SWINGUP),           EV_PLAN_READY,   g_posted,         SWINGUP, 0,               DONE,  a_adopt,          ""},
    {M(SWINGUP),           EV_PLAN_FAILED,  g_posted,         SAFE,    FAULT_REFERENCE, DONE,  a_plan_failed,    NULL},
    {M(SWINGUP),           EV_PLAN_LATE,    g_posted,         SAME,    0,               NEXT,  a_plan_later,     NULL},
    {M(SWINGUP),           EV_PLAN_FREE,    g_asked,          SAME,    0,               NEXT,  a_post,           NULL},
    {M(SWINGUP),           EV_CONTROL,      g_plan_overdue,   SAFE,    FAULT_REFERENCE, DONE,  a_plan_overdue,   NULL},
    {M(SWINGUP),           EV_CONTROL,      g_asked,          SAME,    0,               DONE,  NULL,             NULL},
    {MOVING,               EV_CONTROL,      g_solve_failed,   SAFE,    FAULT_SOLVER,    DONE,  a_solve_failed,   NULL},
    {M(BALANCE),           EV_CONTROL,      g_fallen,         PLAN,    0,               DONE,  plan_swing_up,    NULL},
    {M(SWINGUP),           EV_CONTROL,      g_off_reference,  PLAN,    0,               DONE,  plan_swing_up,    NULL},
    {M(SWINGUP),           EV_CONTROL,      g_swingup_over,   BALANCE, 0,               ALSO,  NULL,             ""},
    {MOVING,               EV_CONTROL,      NULL,             SAME,    0,               DONE,  a_control,        NULL},
    {M(HOMING),            EV_CONTROL,      g_overspeed,      SAFE,    FAULT_HOMING,    DONE,  a_overspeed,      NULL},
    {M(HOMING),            EV_CONTROL,      g_seek_late,      SAFE,    FAULT_HOMING,    DONE,  a_seek_late,      NULL},
    {M(HOMING),            EV_CONTROL,      g_home_late,      SAFE,    FAULT_HOMING,    DONE,  a_return_late,    NULL},
    {M(HOMING),            EV_CONTROL,      g_seeking,        SAME,    0,               ALSO,  a_count_stall,    NULL},
    {M(HOMING),            EV_CONTROL,      g_stalled,        SAME,    0,               ALSO,  a_stop_found,     NULL},
    {M(HOMING),            EV_CONTROL,      g_home_centred,   WAITING, 0,               DONE,  a_homed,          NULL},
    {M(HOMING),            EV_CONTROL,      g_moves,          SAME,    0,               DONE,  a_homing_move,    NULL},
};

/* The mode's clocks, once a period, before its rows are read: WAITING's samples; SAFE's time
 * and how long its cause has been gone (the cart centred). */
static void count_time(struct sup_ctx *c)
{
    const struct sup_config *cfg = c->cfg;
    struct sup_state *st = c->st;
    switch (st->mode) {
    case WAITING:
        st->wait_time += cfg->period;
        break;
    case SAFE:
        st->safe_time += cfg->period;
        st->clear_time = cause_gone(c) && centred(c) ? st->clear_time + cfg->period : 0.0;
        break;
    default:
        break;
    }
}

static void take(struct sup_ctx *c, const struct sup_row *r)
{
    struct sup_state *st = c->st;
    c->was_mode = st->mode;
    c->was_planning = st->planning != SUP_PLANNING_NONE;
    const int next = r->next == BACK ? st->resume_mode : r->next;
    if (next >= 0) {
        enter(c, next, r->fault == KEEP ? st->fault_code : r->fault, r->why ? r->why : "");
    } else if (r->why) {
        say(c, "%s", r->why);
    }
    if (r->action) {
        r->action(c);
    }
}

/* One event through the table. @return 0 when the period ends here. */
static int dispatch(struct sup_ctx *c, enum sup_event ev)
{
    if (ev == EV_PERIOD) {
        count_time(c);
    }
    if (ev == EV_CONTROL && c->st->mode == HOMING && g_moves(c)) {
        c->st->home_time += c->cfg->period;  /* the phase's time, once nothing cut the move */
    }
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const struct sup_row *r = &rows[i];
        if (r->event != ev || !(r->modes & M(c->st->mode)) || (r->guard && !r->guard(c))) {
            continue;
        }
        take(c, r);
        switch (r->then) {
        case NEXT: return 1;
        case DONE: return 0;
        case AGAIN: return dispatch(c, ev);
        case ALSO: break;
        }
    }
    return 1;
}

#define EVENTS_MAX 16

/* This period's inputs as events, in the order they are taken. */
static int classify(const struct sup_ctx *c, enum sup_event ev[EVENTS_MAX])
{
    const struct sup_input *in = c->in;
    int n = 0;
    switch (in->command) {
    case SUP_CMD_NONE: break;
    case SUP_CMD_ARM: ev[n++] = EV_ARM; break;
    case SUP_CMD_DISARM: ev[n++] = EV_DISARM; break;
    case SUP_CMD_STOP: ev[n++] = EV_STOP; break;
    case SUP_CMD_START: ev[n++] = EV_START; break;
    case SUP_CMD_FAULT_RESET: ev[n++] = EV_FAULT_RESET; break;
    }
    if (in->plant_restarted) {
        ev[n++] = EV_RESTARTED;
    }
    if (!in->have_plant) {
        ev[n++] = EV_NO_PLANT;
        return n;
    }
    if (in->sample_age > c->cfg->stale_timeout) {
        ev[n++] = EV_STALE;
        return n;
    }
    ev[n++] = EV_SAMPLES;
    ev[n++] = EV_PERIOD;
    if (!c->valid) {
        ev[n++] = EV_BAD_STATE;
    }
    if (fabs(in->x[0]) > c->cfg->track_limit) {
        ev[n++] = EV_TRACK_LIMIT;
    }
    if (in->drive_fault) {
        ev[n++] = EV_DRIVE_FAULT;
    }
    if (drive_silent(c)) {
        ev[n++] = EV_DRIVE_SILENT;
    }
    if (in->second_commander) {
        ev[n++] = EV_RIVAL;
    }
    static const enum sup_event plan_events[] = {
        [SUP_PLAN_IDLE] = EV_PLAN_FREE, [SUP_PLAN_PENDING] = EV_PLAN_BUSY,
        [SUP_PLAN_READY] = EV_PLAN_READY, [SUP_PLAN_FAILED] = EV_PLAN_FAILED,
        [SUP_PLAN_LATE] = EV_PLAN_LATE,
    };
    ev[n++] = plan_events[in->plan];
    ev[n++] = EV_CONTROL;
    return n;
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
    out->from_mode = st->mode;
    struct sup_ctx c = {.cfg = cfg, .st = st, .in = in, .out = out,
                        .valid = state_valid(cfg, in->x), .q1 = in->x[0]};
    enum sup_event ev[EVENTS_MAX];
    const int n = classify(&c, ev);
    for (int i = 0; i < n && dispatch(&c, ev[i]); i++) {
    }
}

void sup_stop(struct sup_state *st, const char *reason, struct sup_output *out)
{
    memset(out, 0, sizeof *out);
    out->from_mode = st->mode;
    out->event = 1;
    st->mode = STOPPED;
    st->fault_code = 0;
    st->planning = SUP_PLANNING_NONE;
    snprintf(st->reason, sizeof st->reason, "%s", reason);
}
