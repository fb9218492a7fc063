/*
 * The plant simulator's library: the configuration of pendulum-sim, the PS600 physics with
 * its end stops, the Q8 card emulation (encoders, DAC, amplifier) and the injected faults.
 * Nothing here touches LCM, clocks or signals, so the unit tests and the lockstep tests drive
 * it directly, and one configuration and seed always give the same trajectory.
 *
 * Module prefixes: sim_config_ (configuration), plant_ (physics and card), rng_ (the seeded
 * generator).
 */
#ifndef PENDULUM_PLANT_H
#define PENDULUM_PLANT_H

#include <stdint.h>
#include <stdio.h>

#include "pendulum/config.h"
#include "pendulum/model.h"
#include "pendulum/q8.h"
#include "drive_can.h"
#include "judge.h"

#ifdef __cplusplus
extern "C" {
#endif

enum sim_mode { SIM_REALTIME = 0, SIM_LOCKSTEP = 1 };
/* SIM_TRUTH_NONE: no PENDULUM_TRUTH; the summary's judge figures are taken at the samples. */
enum sim_truth_every { SIM_TRUTH_SAMPLE = 0, SIM_TRUTH_STEP = 1, SIM_TRUTH_NONE = 2 };
enum sim_drive { SIM_DRIVE_LCM = 0, SIM_DRIVE_CAN = 1 };
enum sim_glitch { SIM_GLITCH_NONE = 0, SIM_GLITCH_STUCK = 1, SIM_GLITCH_JUMP = 2 };
enum sim_channel { SIM_CH_CART = 0, SIM_CH_PEND = 1, SIM_CH_BOTH = 2 };
enum sim_coulomb { SIM_COULOMB_STICK = 0, SIM_COULOMB_SMOOTH = 1 };
enum sim_pend_zero { SIM_PEND_ZERO_HANGING = 0, SIM_PEND_ZERO_START = 1 };

/* Truth flags, as in plant_truth_t.FLAG_*. */
#define PLANT_FLAG_ENDSTOP_LEFT 1
#define PLANT_FLAG_ENDSTOP_RIGHT 2
#define PLANT_FLAG_FAULT 4
#define PLANT_FLAG_FORCE_TIMEOUT 8
#define PLANT_FLAG_PUSH 16
/* q8_sample_t.FLAG_DAC_SATURATED */
#define PLANT_Q8_DAC_SATURATED 4

/** Everything pendulum-sim can be told, SI units; see sim_config_keys for the file keys. */
struct sim_config {
    char lcm_url[256];
    char commander[24];       /* [bus] the one source to follow (hex id), "": the first heard */
    double bus_quiet;         /* s without the followed source before another is taken up */
    char key_file[256];       /* [auth] the shared key's file or credential name, "": off */
    double replay_window;     /* [auth] s: how old a signed message may be */

    int mode;                 /* enum sim_mode */
    double step;              /* integration step, s */
    double sample_period;     /* Q8 sample period in real time, s */
    double control_period;    /* Tc: one force command per Tc in lockstep, s */
    double duration;          /* simulated seconds before exit 0 (0: run until stopped) */
    double x0[4];             /* initial state: m, rad, m/s, rad/s */
    int truth_every;          /* enum sim_truth_every */
    int rt_priority;          /* SCHED_FIFO priority of the loop (0: normal scheduling) */
    int seed;                 /* seed of every random scenario */

    struct model_params plant;  /* the simulated plant; may differ from the controller's */
    int coulomb;              /* enum sim_coulomb: how plant.fc acts */
    double bias;              /* a constant force on the cart beside the drive's, N */
    double track_half;        /* half-length of the usable track, m */
    double track_margin;      /* from the end of the usable track to the end stop, m */

    struct q8_config q8;
    double enc_phase;         /* where the power-on position sits inside its count, counts */
    int pend_zero;            /* enum sim_pend_zero: card powered on with the rod hanging, or
                               * where the rod starts */

    int drive;                /* enum sim_drive */
    double force_timeout;     /* hold the last command at most this long, s */
    char can_interface[16];   /* drive.source = can: the SocketCAN interface */
    struct dcan_config can;   /* drive.source = can: the emulated CiA 402 drive */

    double lockstep_republish;  /* re-send the awaited sample after this long, s */
    double lockstep_give_up;    /* exit 1 when no command comes for this long (0: never), s */

    double noise_cart;        /* cart position noise before quantisation, 1 sigma, m */
    double noise_pend;        /* rod angle noise before quantisation, 1 sigma, rad */

    int glitch_mode;          /* enum sim_glitch */
    int glitch_channel;       /* enum sim_channel */
    double glitch_start;      /* s */
    double glitch_duration;   /* s */
    int glitch_jump;          /* counts added while a jump glitch lasts */

    double loss_percent;      /* samples dropped at random, % */
    double loss_burst_start;  /* s */
    double loss_burst_duration; /* every sample in [start, start + duration) dropped, s */

    double delay_mean;        /* latch-to-publish delay, s */
    double delay_jitter;      /* uniform +- around the mean, s */
    int delay_reorder;        /* real time: samples may overtake each other (else FIFO) */

    double push_time;         /* s */
    double push_force;        /* external force on the cart, N (0: no push) */
    double push_duration;     /* s */

    double change_time;       /* s */
    double change_m0_add;     /* kg added to the cart */
    double change_tip_mass;   /* point mass added on the rod, kg */
    double change_tip_distance; /* its distance from the pivot, m */

    struct judge_config judge; /* the summary's figures from the true state */
};

/** The configuration table (sections lcm, sim, plant, track, q8, drive, lockstep, noise,
 *  glitch, loss, delay, push, change, judge). */
const struct cfg_key *sim_config_keys(size_t *n);

/**
 * Checks across keys once everything is loaded (model and card sanity, multiples of the step,
 * stiffness of the Coulomb term for the integrator). @return 0, or -1 with @p e filled.
 */
int sim_config_check(const struct cfg *c, const struct sim_config *s, struct cfg_error *e);

/** cfg_init with the table bound to @p s: all defaults. @return 0 or -1 with @p e. */
int sim_config_init(struct cfg *c, struct sim_config *s, struct cfg_error *e);

/** Seconds between two samples of the true state (a truth message, or its instant with
 *  sim.truth = none): the step or the sample period, as the mode and sim.truth say. */
double sim_config_truth_interval(const struct sim_config *s);

/* ---- seeded generator: splitmix64, one stream per scenario so that switching one scenario
 * on does not move the random numbers of another ---- */

struct rng {
    uint64_t s;
};

void rng_seed(struct rng *r, uint64_t seed, uint64_t stream);
uint64_t rng_next(struct rng *r);
/** Uniform in [0, 1). */
double rng_uniform(struct rng *r);
/** Standard normal (Box-Muller, no cached second value so each call is one draw pair). */
double rng_normal(struct rng *r);

/* ---- the plant ---- */

/** Fault and command counters, printed at exit. */
struct plant_counters {
    int64_t endstop_hits;
    int64_t dac_saturated;    /* commands clipped by the DAC */
    int64_t amp_saturated;    /* commands clipped by the amplifier */
};

struct plant {
    const struct sim_config *cfg;
    struct model_params p;    /* the plant now (after a scripted change) */
    double t;                 /* simulation time, s */
    int64_t steps;            /* integration steps done */
    double x[4];
    int contact;              /* -1 against the left stop, +1 the right one, 0 free */
    int sticking;             /* held by stiction */
    double fc;                /* Coulomb friction, N (applied by the plant in stick mode) */
    int hit;                  /* an impact happened in the last step */
    double stop;              /* end stop position, +-, m */
    double zero[2];           /* encoder zeros: cart and rod position at power-on */
    double force_cmd;         /* last force requested, N */
    double force;             /* force the amplifier applies, N */
    int dac_saturated;        /* the last command was clipped at the DAC */
    int changed;              /* the scripted parameter change has happened */
    int32_t stuck[2];         /* counter values held by a stuck glitch */
    int stuck_valid;
    struct rng rng_noise;
    struct rng rng_loss;
    struct rng rng_delay;
    struct plant_counters count;
};

/** A Q8 reading: what the card latched. */
struct plant_reading {
    double t;                 /* latch time, s since power-on */
    int32_t enc[2];           /* cart, pendulum counters (wrapped) */
    int32_t flags;            /* q8_sample_t.FLAG_* */
};

/** Power-on: state x0, encoder zeros where the plant stands, zero force. */
void plant_init(struct plant *pl, const struct sim_config *cfg);

/**
 * A force request through the card and the amplifier (DAC quantisation and saturation,
 * amplifier saturation). @p enable 0 means zero force. A non-finite @p force must have been
 * rejected by the caller. @return 1 when the request was clipped, else 0.
 */
int plant_command(struct plant *pl, double force, int enable);

/** The force of a drive on the CAN link (drive.source = can), N: applied as it is, the
 *  drive having applied its own torque limit; the Q8's DAC and amplifier are not in the path. */
void plant_drive_force(struct plant *pl, double force);

/** One integration step (cfg->step) with the current force, pushes, changes and end stops. */
void plant_step(struct plant *pl);

/** The encoders now, with noise and glitches (consumes the noise stream). */
void plant_read(struct plant *pl, struct plant_reading *r);

/** Whether the sample latched now is lost (consumes the loss stream once per sample). */
int plant_sample_lost(struct plant *pl);

/** The delay of the sample latched now, s (consumes the delay stream once per sample). */
double plant_sample_delay(struct plant *pl);

/** External push force now, N (0 outside the push window). */
double plant_push(const struct plant *pl, double t);

/** FLAG_* of the truth message now (without FORCE_TIMEOUT, which the process knows). */
int32_t plant_flags(const struct plant *pl);

/** Total mechanical energy of cart and rod, J (conserved without friction and force). */
double plant_total_energy(const struct model_params *p, const double x[4]);

#ifdef __cplusplus
}
#endif

#endif
