/*
 * The swing-up reference (paper, section 3, eq. 32-38): Astrom-Furuta energy control of the
 * pivot acceleration, saturated at n g, with cart centring, turned into the force that produces
 * it through the model, simulated on the nonlinear model with RK4 and the force held over each
 * Tc (like the real loop), recorded on the Tc grid, and truncated when the state is near upright.
 * After the end the reference is the upright equilibrium (x = 0 modulo 2 pi in q2, u = 0).
 * Memory is the caller's: ref_memsize() / ref_init(); ref_generate() does not allocate, so the
 * daemon can make a new reference while it runs.
 */
#ifndef PENDULUM_REFERENCE_H
#define PENDULUM_REFERENCE_H

#include <stddef.h>

#include "pendulum/model.h"

#ifdef __cplusplus
extern "C" {
#endif

struct ref_config {
    double Tc;             /* grid step and force hold, s (0.005) */
    double n_accel;        /* pivot acceleration limit, multiples of g (the paper's n) */
    double k_energy;       /* energy gain k of eq. 38, (m/s^2)/J */
    double k_center_p;     /* cart centring: position gain, 1/s^2 */
    double k_center_d;     /* cart centring: velocity gain, 1/s */
    double track_half;     /* the reference must keep |q1| below this, m (0.5) */
    double force_max;      /* the reference must keep |u| below this, N (40) */
    double t_max;          /* give up after this long, s */
    double upright_angle;  /* truncation set: |wrap(q2)| below this, rad */
    double upright_rate;   /* ... and |q2dot| below this, rad/s */
    double upright_cart;   /* ... and |q1| below this, m, |q1dot| below this, m/s */
    /* Added after the first contract: the stabilising phase near upright and the headroom. */
    double catch_angle;    /* LQR takes over below this |wrap(q2)|, rad (0: energy control only) */
    double catch_energy;   /* ... when also |E| below this, J */
    double force_ref_max;  /* the reference's own force limit, N, <= force_max: the rest is
                              left for the feedback around it */
};

enum ref_status {
    REF_OK = 0,            /* reaches the truncation set inside the limits */
    REF_ERR_ARGUMENT,      /* bad configuration or initial state */
    REF_ERR_CAPACITY,      /* t_max / Tc samples do not fit the buffer */
    REF_ERR_TRACK,         /* the cart would leave the track */
    REF_ERR_FORCE,         /* the force would exceed force_max */
    REF_ERR_TIMEOUT,       /* not upright within t_max */
};

const char *ref_status_name(enum ref_status s);

/** The defaults: Tc 5 ms, track 0.5 m, force 40 N, gains that swing up in under 6 s. */
void ref_config_default(struct ref_config *c);

/* Bounds on what one reference may ask for: the grid step, and samples (t_max / Tc + 1) of
 * (MODEL_NX + 1) doubles: 4 MB at the most (the daemon needs 6001 at Tc 5 ms, t_max 30 s). */
#define REF_TC_MIN 1e-4
#define REF_TC_MAX 0.1
#define REF_SAMPLES_MAX 100000

/**
 * @return NULL when @p c can make a reference, else a static string saying why not, and
 * @p field (may be NULL) set to the name of the member at fault ("k_energy", "t_max", ...).
 * ref_generate refuses such a configuration with REF_ERR_ARGUMENT.
 */
const char *ref_config_check(const struct ref_config *c, const char **field);

struct ref_trajectory {
    int capacity;          /* samples the buffers hold */
    int len;               /* samples recorded: t_k = k Tc, k = 0..len-1 */
    double Tc;             /* grid step, s */
    double *x;             /* len x 4 states, row-major (caller memory) */
    double *u;             /* len forces, N, u[k] held over [t_k, t_k+1) */
    double x_end[MODEL_NX];/* the upright equilibrium the reference ends in (q2 = 2 pi k) */
    enum ref_status status;
    double t_end;          /* truncation time, s ((len - 1) Tc) */
    double max_abs_force;  /* N */
    double max_abs_q1;     /* m */
};

/** Bytes for a trajectory of @p capacity samples. */
size_t ref_memsize(int capacity);

/** Points @p r into @p mem (ref_memsize(capacity) bytes) and empties it. */
void ref_init(struct ref_trajectory *r, int capacity, void *mem);

/** An empty reference: the upright equilibrium from the start (balance only). */
void ref_set_upright(struct ref_trajectory *r, double q2_upright);

/** Makes the swing-up reference from @p x0 into @p r. Does not allocate. */
enum ref_status ref_generate(const struct ref_config *c, const struct model_params *p,
                             const double x0[MODEL_NX], struct ref_trajectory *r);

/**
 * Whether a cart at @p q1 moving at @p v (m, m/s) can stop within |q1| <= @p limit (m) when it
 * decelerates at @p a_max (m/s^2; the energy control's own limit, n_accel g): it moves inward
 * or stands, or |q1| + v^2 / (2 a_max) <= limit. From a start that cannot, no swing-up keeps the
 * cart on the track (the daemon's supervisor stops it first). @p a_max <= 0: always 1.
 */
int ref_cart_stops_inside(double q1, double v, double a_max, double limit);

/**
 * The reference at time @p t (s since its start): x linear between grid points, u held
 * (zero-order hold). Before 0: the first sample; after the end: x_end with u = 0.
 */
void ref_at(const struct ref_trajectory *r, double t, double x[MODEL_NX], double *u);

#ifdef __cplusplus
}
#endif

#endif
