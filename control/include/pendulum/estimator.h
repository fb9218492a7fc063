/*
 * State estimation from what the Q8 card gives: cart and rod positions only (quantised).
 * The full state (with both velocities) comes from an extended Kalman filter on the model,
 * which knows the force it was given, or from a filtered differentiator (the simpler fallback).
 *
 * Why an EKF: the rod encoder has 4096 counts per turn, so one count is 1.53 mrad and a
 * one-period difference over Tc = 5 ms jumps by about 0.3 rad/s per count. The MPC gain on
 * q2dot is of the order of 10-40 N s/rad, so raw differences make the force chatter by several
 * newtons every period. The filter integrates the model with the force actually applied and
 * corrects with both positions; its velocity error is a few hundredths of a rad/s with no
 * lag on a plant that follows the model (tests/control/test_estimator.cc). The differentiator
 * trades that noise for the lag of its low-pass (20 Hz by default).
 *
 * What the model does not know about the cart (est_config.disturbance, on by default): a
 * constant force on it, the bias b (a cable, a slope, an amplifier offset), and the level of its
 * Coulomb friction, fc, which the configured model.fc only starts from. Both are states of the
 * filter (estimator.c says why this design), read with est_disturbance() and fed forward by the
 * controller (ctl_set_disturbance). While the cart may be stuck (stick-slip friction holds it,
 * |q1dot| below stick_speed) neither is learned: the force that holds a stuck cart is not
 * friction's level, and learning it would wind the estimate up against the controller's own force.
 *
 * The measurement noise is the quantisation of the Q8 card's encoders as configured
 * (q8_config: cart_m_per_count, pend_counts_per_rev): a uniform error over one count, variance
 * count^2 / 12 (est_config_quantisation). A changed encoder retunes the filter with it.
 * The measured angle is expected unwrapped (continuous over turns), as the counter gives it.
 */
#ifndef PENDULUM_ESTIMATOR_H
#define PENDULUM_ESTIMATOR_H

#include "pendulum/model.h"
#include "pendulum/q8.h"

#ifdef __cplusplus
extern "C" {
#endif

enum est_kind {
    EST_KALMAN = 0,        /* extended Kalman filter on the nonlinear model */
    EST_DIFFERENTIATOR = 1,/* positions as measured, velocities by a filtered differentiator */
};

/* The filter's states: the model's four, then the cart's bias force and Coulomb level. */
#define EST_NS 6
#define EST_BIAS 4         /* index of b, N: a constant force on the cart, beside the drive's */
#define EST_FRICTION 5     /* index of fc, N: the cart's Coulomb friction level */

struct est_config {
    enum est_kind kind;
    double Tc;             /* update period, s */
    double meas_std_q1;    /* cart position noise, m (one count / sqrt(12)) */
    double meas_std_q2;    /* rod angle noise, rad */
    double accel_std_q1;   /* process noise: unmodelled cart acceleration, m/s^2 */
    double accel_std_q2;   /* process noise: unmodelled rod acceleration, rad/s^2 */
    double diff_cutoff_hz; /* differentiator: first-order low-pass cut-off, Hz */
    double force_std;      /* process noise: unknown force on the cart, N, entering along B
                            * (both axes, correlated); 0 (the default here): none */
    int disturbance;       /* 1: estimate b and fc (Kalman only); 0: b = 0, fc = model.fc */
    double bias_std;       /* random walk of b, N per sqrt(s) */
    double friction_std;   /* random walk of fc, N per sqrt(s) */
    double bias_max;       /* |b| is held within this, N */
    double friction_max;   /* fc is held within [0, this], N */
    double stick_speed;    /* m/s: below this cart speed b and fc are not learned */
};

/** The defaults, with the measurement noise of the encoders of @p q8. */
void est_config_default(struct est_config *c, const struct q8_config *q8);

/** The measurement noise of one count of each encoder of @p q8: std = count / sqrt(12). */
void est_config_quantisation(struct est_config *c, const struct q8_config *q8);

struct est {
    struct est_config cfg;
    struct model_params model; /* model.fc: the friction level the filter starts from */
    double x[MODEL_NX];    /* estimate */
    double d[2];           /* b and fc (EST_BIAS, EST_FRICTION minus MODEL_NX) */
    double P[EST_NS * EST_NS]; /* covariance of (x, b, fc), row-major; the 4 x 4 block of x
                            * alone when the disturbance is not estimated (the rest is 0) */
    double prev_q[2];      /* differentiator memory */
    int missed;            /* differentiator: periods since the last measurement */
    int initialised;
    int held[2];           /* the last update held b, fc (the cart may be stuck or slow) */
    double q_scale;        /* process noise multiplier for the next prediction, >= 1: grown
                            * by an innovation far outside its expected spread */
    double meas_hist[2][2];/* the last two measured positions (cart, rod) */
    int n_hist;            /* how many of them there are, 0..2 */
    double noise_var[2];   /* learned measurement noise variance (cart, rod), >= cfg's */
};

/** P's entry (i, j), for either state (0..EST_NS-1). */
#define EST_P(e, i, j) ((e)->P[(i) * EST_NS + (j)])

/** @return NULL when valid, else what is wrong. */
const char *est_init(struct est *e, const struct est_config *c, const struct model_params *p);

/** Restarts from a known state (the daemon: hanging at rest at start); b and fc start again
 * from 0 and model.fc. */
void est_reset(struct est *e, const double x[MODEL_NX]);

/**
 * The cart coordinate's zero moved by @p dq1 (m; the daemon's homing): every cart position the
 * filter holds moves with it; rates, covariance, disturbance and learned noise are unchanged.
 */
void est_shift_cart(struct est *e, double dq1);

/**
 * One period: predict over Tc with the force @p u_prev applied during the last period (and the
 * estimated b and fc), then correct with the measured positions. Writes the estimate to @p xhat.
 * Does not allocate.
 */
void est_update(struct est *e, double q1_meas, double q2_meas, double u_prev,
                double xhat[MODEL_NX]);

/** The estimated bias force b (N, on the cart, beside the drive's) and Coulomb friction level
 * fc (N): with the disturbance off, 0 and model.fc. Either pointer may be NULL. */
void est_disturbance(const struct est *e, double *bias, double *friction);

#ifdef __cplusplus
}
#endif

#endif
