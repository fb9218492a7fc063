/*
 * The run's figures from the plant's true state, as the simulator's summary reports them
 * ("judge" in --summary): the swing-up time, the balance errors over the last judge.last
 * seconds, the travel and the force. A campaign judges each run from these instead of
 * recording PENDULUM_TRUTH; they are taken at exactly the instants a truth message is (or,
 * with sim.truth = none, would be) published, so that a recorder of those messages computes
 * the same figures (tools/lib/pendulum_hil.py, figures()).
 *
 * judge_init allocates the window of the last judge.last seconds once, before the loop;
 * judge_add neither allocates nor blocks. Prefix judge_.
 */
#ifndef PENDULUM_JUDGE_H
#define PENDULUM_JUDGE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The most samples the window holds (32 bytes each): sim_config_check refuses a judge.last
 * that needs more at the configured truth interval. */
#define JUDGE_WINDOW_MAX (1 << 21)

/** [judge] of pendulum-sim's configuration. */
struct judge_config {
    double last;      /* s: the balance figures are taken over the run's last this long */
    double up_band;   /* rad: the rod is up within this of upright */
    double end_band;  /* rad: balanced at the end: within this over the whole of `last` */
};

struct judge_entry {
    double t, angle, cart, force;
};

struct judge {
    struct judge_config cfg;
    struct judge_entry *ring; /* the newest samples, at most cap of them */
    size_t cap, head, len;
    int64_t n;                /* samples taken */
    double t0, t_end;         /* the first and the latest sample's time, s */
    double first_up;          /* first sample within up_band, s (NAN: never) */
    double inside_since;      /* start of the present stay within up_band, s (NAN: outside) */
    double max_abs_cart, max_abs_force;
    int64_t endstop_samples;  /* samples with the cart against an end stop */
};

/** What judge_report reports; a figure of no samples is NAN. */
struct judge_figures {
    int64_t samples;
    double t_end;
    double swingup_time;      /* first within up_band, since the first sample, s */
    double up_time;           /* came within up_band at this time and stayed to the end, s */
    double rms_angle_last, max_angle_last, rms_cart_last, rms_force_last;
    double max_abs_cart, max_abs_force;
    int64_t endstop_samples;
    int upright_at_end;       /* max_angle_last < end_band */
};

/** Samples judge.last needs at one per @p interval seconds (the window's size). */
size_t judge_window(const struct judge_config *c, double interval);

/** Allocates the window for samples every @p interval seconds. @return 0, or -1 (ENOMEM). */
int judge_init(struct judge *j, const struct judge_config *c, double interval);

/** One sample of the true state: time, state x = (q1, q2, q1dot, q2dot), applied force,
 *  and whether the cart is against an end stop. */
void judge_add(struct judge *j, double t, const double x[4], double force, int at_endstop);

void judge_report(const struct judge *j, struct judge_figures *r);

void judge_finalise(struct judge *j);

/** The angle wrapped into [-pi, pi), bit for bit as numpy's (a + pi) % (2 pi) - pi. */
double judge_wrap(double a);

#ifdef __cplusplus
}
#endif

#endif
