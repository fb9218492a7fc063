/*
 * Everything a user of pendulumd may change, in one INI file (the paper's values as defaults),
 * validated at start: a bad value stops the start with file:line and the reason, exit 78.
 */
#ifndef PENDULUMD_SETTINGS_H
#define PENDULUMD_SETTINGS_H

#include <stdio.h>

#include "pendulum/auth.h"
#include "pendulum/config.h"
#include "pendulum/controller.h"
#include "pendulum/estimator.h"
#include "pendulum/model.h"
#include "pendulum/q8.h"
#include "supervisor.h"

enum rt_policy {
    RT_OFF = 0,        /* normal scheduling (development machines, CI without privileges) */
    RT_PREFERRED = 1,  /* SCHED_FIFO if allowed, else a warning and run on */
    RT_REQUIRED = 2,   /* SCHED_FIFO and locked memory or no start */
};

struct daemon_settings {
    /* [loop] */
    double period;             /* Tc, s */
    int priority;              /* SCHED_FIFO priority */
    int realtime;              /* enum rt_policy */
    int cpu;                   /* -1: no pinning */
    int cpu_latency;           /* real time: PM QoS request in us, -1: none */
    int lock_memory;
    int lockstep;              /* tick on each sample instead of the clock */
    int phase_lock;            /* real time: deadlines in phase with the card's samples */
    double phase_offset;       /* s after a sample's expected arrival the loop wakes up */
    int publish_thread;        /* real time: PENDULUM_FORCE from a sender thread */
    /* [mpc] */
    int mpc_case;              /* 1..4 */
    int solver;                /* enum mpc_solver_kind */
    double lambda;
    double T;
    int horizon;
    double weights[5];
    double friction_speed;     /* m/s: the friction feedforward's sign turns over this speed */
    /* [limits] */
    double force_max;          /* N */
    double force_hold;         /* s the drive holds a command without a new one */
    double track_half;         /* m: the reference's track */
    double track_limit;        /* m: beyond this |q1| the supervisor cuts the force */
    /* [supervisor] */
    double stale_timeout;      /* s without a fresh sample: zero force, waiting */
    double resume_window;      /* s: a gap in the samples shorter than this resumes control */
    double start_delay;        /* s of samples before motion starts (the estimate settles) */
    double settle_time;        /* s: a cause of SAFE gone this long before a recovery */
    double fall_angle;         /* rad: |wrap(q2)| beyond this while balancing = fallen */
    double track_error_max;    /* rad: swing-up angle error beyond this = new reference */
    int max_retries;           /* automatic recoveries from SAFE before FAULT */
    double recentre_force;     /* N: the most a SAFE cart is pushed back to the centre with */
    double max_rate;           /* rad/s: a rod rate beyond this is impossible = bad state */
    double drive_timeout;      /* s without drive status: SAFE; 0: no drive configured */
    double plan_lead;          /* s: a swing-up is planned for the state this far ahead */
    double plan_timeout;       /* s without a usable plan after asking: SAFE */
    int arm_at_start;          /* armed from the start (else an operator ARM) */
    /* [homing] */
    int homing_mode;           /* enum sup_homing */
    double homing_stop;        /* m: track centre to each end stop */
    double homing_offset;      /* m: mode offset: the cart's position at power-on */
    double homing_force;       /* N: the homing move's force limit */
    double homing_speed;       /* m/s */
    double homing_timeout;     /* s each phase of the move may take */
    /* [status] */
    double status_rate;        /* Hz */
    int status_priority;       /* SCHED_FIFO priority of the status side, 0: normal scheduling */
    /* [lcm] */
    char lcm_url[256];
    /* [bus] */
    double commander_timeout;  /* s: another controller unheard this long is gone */
    /* [auth] */
    char key_file[256];        /* the shared key's file or credential name, "": off */
    struct auth_key key;       /* loaded by settings_load */
    double replay_window;      /* [auth] s: how old a signed message may be */
    /* the library's structures, filled from the keys above and their own sections */
    struct model_params model;
    struct ref_config ref;
    struct est_config est;
    struct q8_config q8;
    int est_kind;
};

/**
 * Defaults, then @p config_path (may be NULL), then the --set assignments, then the checks
 * across keys. @return 0, or -1 with @p e filled.
 */
int settings_load(struct daemon_settings *s, struct cfg *c, const char *config_path,
                  char *const *sets, int nsets, struct cfg_error *e);

/** The controller's configuration from the settings. */
void settings_ctl_config(const struct daemon_settings *s, struct ctl_config *cc);

/** The supervisor's configuration from the settings. */
void settings_sup_config(const struct daemon_settings *s, struct sup_config *sc);

/** Lockstep: loop periods per PENDULUM_CTRL (status.rate against loop.period), at least 1. The
 * loop waits for the status side at each, and the status side publishes at each. */
int64_t settings_status_every(const struct daemon_settings *s);

/** The key table, for --help. */
void settings_print_help(FILE *f);

/** The key table itself (@p n rows), for tests that iterate it. */
const struct cfg_key *settings_table(size_t *n);

/** Zeroes @p s and writes the libraries' defaults, as settings_load starts (before the table). */
void settings_defaults(struct daemon_settings *s);

#endif
