/*
 * The supervisor: which mode the controller is in, why, and what the loop does with the force
 * this period. A pure function of its configuration, its state and one period's inputs
 * (linuxptp fsm.c shape): no I/O, no clock, no allocation, no global state. Each period's inputs
 * are classified into events, which are read against one transition table (supervisor.c,
 * rows[]: mode, event, guard, next mode, fault code, action, reason); entering a mode, or new
 * words in one, is the period's event. The loop turns what it sees into a sup_input and carries
 * out the sup_output (daemon/src/loop.c); every transition has a unit test
 * (tests/daemon/test_supervisor.cc).
 *
 * Modes are ctrl_status_t.MODE_*, fault codes ctrl_status_t.FAULT_*: the generated type is the
 * one place that defines them.
 *
 * Timing: every call stands for one control period of cfg->period seconds; timers count in
 * periods of it. in->t is the loop's time (s), used only for the resume window and the plan
 * deadline, so that a gap in the loop's calls (a stall) counts as the time it lasted.
 *
 * Where motion starts (WAITING after start_delay, armed; and SAFE's recovery): first the homing
 * (MODE_HOMING) while the cart's zero is not known; then, inside the balance region
 * (sup_in_balance_region), BALANCE at once; elsewhere a swing-up planned from the state as it
 * is, at rest or swinging: the energy law does not need rest, so nothing waits for it. A cart
 * moving out too fast to stop inside the track limit (ref_cart_stops_inside) has no swing-up:
 * SAFE with that reason, whose re-centring brakes it at once, and the recovery plans after it.
 *
 * What the inputs of the previous period's action mean: the loop solves the predictive control
 * after sup_step, so a failed solve and the end of the swing-up reference reach the supervisor
 * in the next period (the failed solve has already given zero force, by ctl_step's contract).
 */
#ifndef PENDULUMD_SUPERVISOR_H
#define PENDULUMD_SUPERVISOR_H

#include <stdint.h>

#include "pendulum/model.h"
#include "pendulum/mpc.h"
#include "pendulum/reference.h"

/** Operator commands (operator_cmd_t.CMD_* carries the same numbers). */
enum sup_command {
    SUP_CMD_NONE = 0,
    SUP_CMD_ARM = 1,          /* motion allowed: home, catch or swing up from where the rod
                                 is, or (after a DISARM that cut a motion) SAFE's recovery */
    SUP_CMD_DISARM = 2,       /* zero force, WAITING, nothing starts until ARM */
    SUP_CMD_STOP = 3,         /* zero force, STOPPED until START */
    SUP_CMD_FAULT_RESET = 4,  /* FAULT -> SAFE with the retries restored */
    SUP_CMD_START = 5,        /* STOPPED -> WAITING, or as ARM after a cut motion */
};

const char *sup_command_name(enum sup_command c);

/** What the planner reports this period about the swing-up plan the supervisor asked for. */
enum sup_plan {
    SUP_PLAN_IDLE = 0,        /* nothing pending and the worker free: a request can be posted */
    SUP_PLAN_PENDING,         /* a plan is being made (or a thrown-away one still runs) */
    SUP_PLAN_READY,           /* the plan is made, due now: adopt it this period */
    SUP_PLAN_FAILED,          /* no feasible reference from that state (plan_status says why) */
    SUP_PLAN_LATE,            /* it was not ready when due: thrown away */
};

/** Where a swing-up plan the supervisor wants is (sup_state.planning). */
enum sup_planning {
    SUP_PLANNING_NONE = 0,    /* no plan wanted */
    SUP_PLANNING_ASKED,       /* wanted, to be posted once the planner is free */
    SUP_PLANNING_POSTED,      /* posted: the planner makes it */
};

/** What the loop does with the force this period. */
enum sup_action {
    SUP_ACT_ZERO = 0,         /* zero force, drive disabled */
    SUP_ACT_MOVE,             /* out->force: a slow move, no control (the homing move in
                                 HOMING, the re-centring move in SAFE) */
    SUP_ACT_CONTROL,          /* solve the predictive control and send its force */
};

const char *sup_action_name(enum sup_action a);

/** Power-on homing (homing.mode): where the cart's zero comes from. */
enum sup_homing {
    SUP_HOMING_OFF = 0,       /* the card's zero is the centre: powered on with the cart there */
    SUP_HOMING_LEFT,          /* a slow move to the left end stop (at -stop), found by the stall */
    SUP_HOMING_RIGHT,         /* ... to the right end stop (at +stop) */
    SUP_HOMING_OFFSET,        /* the cart stood at homing.offset at power-on: no search */
};

const char *sup_homing_name(enum sup_homing h);

/** The homing move's phases (sup_state.home_phase). */
enum sup_home_phase {
    SUP_HOME_SEEK = 0,        /* towards the end stop until the cart stalls */
    SUP_HOME_RETURN,          /* zero set: back to the centre */
};

struct sup_config {
    double period;            /* Tc, s: one sup_step */
    double stale_timeout;     /* s without a sample: WAITING (the loop passes age 0 in lockstep) */
    double resume_window;     /* s: a shorter gap resumes along the same reference */
    double start_delay;       /* s of samples in WAITING before motion starts: the estimate's
                                 rates settle from the zero they start at */
    double settle_time;       /* s: a cause of SAFE gone this long before a recovery */
    double omega;             /* rad/s, sqrt(m1 g ls / J) of the model: the upright rod's
                                 unstable rate, for the balance region */
    double fall_angle;        /* rad: |wrap(q2)| beyond this in BALANCE = fallen */
    double track_error_max;   /* rad: swing-up angle error beyond this = plan again */
    int max_retries;          /* recoveries from SAFE before FAULT */
    double recentre_force;    /* N: SAFE's re-centring move, 0: none */
    double max_rate;          /* rad/s: a faster rod is an impossible estimate */
    double track_limit;       /* m: |q1| beyond this cuts the force */
    double stop_accel;        /* m/s^2: the reference's acceleration limit (n_accel g): a cart
                                 moving out that cannot stop inside track_limit at it is
                                 re-centred before a swing-up is planned (0: no such check) */
    double drive_timeout;     /* s without drive status: SAFE by then (the period that would
                                 pass it goes to SAFE); 0: no drive configured */
    double plan_lead;         /* s: a plan is for the state this far ahead (doubled when late) */
    double plan_timeout;      /* s after the first request without a usable plan: SAFE */
    int arm_at_start;         /* armed from the start */
    enum sup_homing homing;   /* power-on homing */
    double homing_stop;       /* m from the track centre to each end stop */
    double homing_offset;     /* m: SUP_HOMING_OFFSET: the cart's position at power-on */
    double homing_force;      /* N: the homing move's force limit */
    double homing_speed;      /* m/s: its speed; twice this cuts it */
    double homing_timeout;    /* s each phase may take before SAFE */
    double cart_fr;           /* kg/s, the model's cart viscous friction (fr) ... */
    double cart_fc;           /* N, ... and Coulomb friction (fc): the homing move's feedforward */
};

struct sup_state {
    int mode;                 /* ctrl_status_t.MODE_* */
    int fault_code;           /* ctrl_status_t.FAULT_* of the mode, 0 none */
    char reason[128];
    int armed;
    int retries_left;
    int operator_retry;       /* an operator grants the next recovery beside the retries */
    int interrupted;          /* DISARM or STOP cut a motion: going on starts from SAFE */
    double wait_time;         /* s of samples in WAITING */
    double clear_time;        /* s the cause of SAFE has been gone */
    double safe_time;         /* s in SAFE */
    int recentring;           /* SAFE: the re-centring move is on */
    int brake_first;          /* SAFE because the cart could not stop: re-centred at once */
    int told_not_armed;       /* WAITING: "not armed" has been said since the mode began */
    int homed;                /* the cart's zero is known (homing done, or homing off) */
    double cart_offset;       /* m: the loop's cart position = counter position + this */
    enum sup_home_phase home_phase;
    double home_time;         /* s in this phase */
    double home_start;        /* m: the cart where the seek began */
    int home_moved;           /* the seek has travelled far enough for a stall to count */
    double stall_time;        /* s the seeking cart has stood */
    int resume_mode;          /* mode before a gap in the samples began, 0 none */
    int resume_planning;      /* ... and it was planning a swing-up */
    double outage_start;      /* loop time the gap began, s */
    enum sup_planning planning; /* a swing-up plan wanted and not adopted yet */
    double plan_since;        /* loop time of the first request of this plan, s */
    double plan_lead;         /* s ahead the next request is for: plan_lead, doubled when late */
};

struct sup_input {
    double t;                 /* loop time, s */
    int have_plant;           /* a sample has come since start (else no estimate) */
    double sample_age;        /* s since the newest sample arrived (0 in lockstep) */
    int plant_restarted;      /* the sample sequence started again this period */
    double x[MODEL_NX];       /* the state estimate */
    int drive_fault;          /* the drive reports FAULT */
    int drive_code;           /* its error code, for the reason */
    const char *drive_reason; /* the drive link's words for it ("" or NULL: none) */
    const char *drive_back;   /* the drive fault ended this period: how (NULL: it did not) */
    double drive_age;         /* s since the last drive status (used if cfg drive_timeout > 0) */
    enum sup_plan plan;
    enum ref_status plan_status; /* with SUP_PLAN_FAILED */
    /* The previous period's control (valid when last_control is 1: it ran on the reference
     * that is active now). */
    int last_control;
    enum mpc_status solve_status;
    int on_swingup;           /* the reference still had swing-up left */
    double track_error;       /* wrapped rod-angle error x - x0(t), rad */
    enum sup_command command; /* SUP_CMD_NONE most periods */
    int second_commander;     /* another controller publishes forces on the bus */
};

struct sup_output {
    enum sup_action action;
    double force;             /* N, with SUP_ACT_MOVE */
    int set_cart_zero;        /* the cart's zero moved: q1 = counter position + cart_offset
                                 from now on (the estimate shifts with it) */
    double cart_offset;       /* m, with set_cart_zero */
    int start_balance;        /* caught in the balance region: the upright reference from now */
    int plan_request;         /* post a swing-up plan from plan_x now, to start at plan_due */
    double plan_x[MODEL_NX];  /* the estimate now: the loop predicts it to plan_due */
    double plan_due;          /* loop time the plan is for, s */
    int adopt_plan;           /* make the ready plan the active reference before controlling */
    int event;                /* mode, fault code or reason changed in this step */
    int from_mode;            /* the mode before this step (with event) */
    int swingup_started;      /* a plan was asked for (the swing-ups counter) */
    int fault_entered;        /* SAFE or FAULT entered (the faults counter) */
};

/** The state at start: WAITING for the first sample, armed as configured. */
void sup_init(const struct sup_config *cfg, struct sup_state *st);

/** One period: updates @p st and fills @p out completely. */
void sup_step(const struct sup_config *cfg, struct sup_state *st, const struct sup_input *in,
              struct sup_output *out);

/**
 * The balance region: the states from which BALANCE catches the rod without a swing-up
 * (limits and their reasons in supervisor.c). @p x: the estimate, angle unwrapped or not.
 */
int sup_in_balance_region(const struct sup_config *cfg, const double x[MODEL_NX]);

/** The loop's final STOPPED ("stopped by signal"), with its event. */
void sup_stop(struct sup_state *st, const char *reason, struct sup_output *out);

#endif
