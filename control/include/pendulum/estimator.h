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
};

/** The defaults, with the measurement noise of the encoders of @p q8. */
void est_config_default(struct est_config *c, const struct q8_config *q8);

/** The measurement noise of one count of each encoder of @p q8: std = count / sqrt(12). */
void est_config_quantisation(struct est_config *c, const struct q8_config *q8);

struct est {
    struct est_config cfg;
    struct model_params model;
    double x[MODEL_NX];    /* estimate */
    double P[MODEL_NX * MODEL_NX];
    double prev_q[2];      /* differentiator memory */
    int missed;            /* differentiator: periods since the last measurement */
    int initialised;
    double q_scale;        /* process noise multiplier for the next prediction, >= 1: grown
                            * by an innovation far outside its expected spread */
    double meas_hist[2][2];/* the last two measured positions (cart, rod) */
    int n_hist;            /* how many of them there are, 0..2 */
    double noise_var[2];   /* learned measurement noise variance (cart, rod), >= cfg's */
};

/** @return NULL when valid, else what is wrong. */
const char *est_init(struct est *e, const struct est_config *c, const struct model_params *p);

/** Restarts from a known state (the daemon: hanging at rest at start). */
void est_reset(struct est *e, const double x[MODEL_NX]);

/**
 * The cart coordinate's zero moved by @p dq1 (m; the daemon's homing): every cart position the
 * filter holds moves with it; rates, covariance and learned noise are unchanged.
 */
void est_shift_cart(struct est *e, double dq1);

/**
 * One period: predict over Tc with the force @p u_prev applied during the last period, then
 * correct with the measured positions. Writes the estimate to @p xhat. Does not allocate.
 */
void est_update(struct est *e, double q1_meas, double q2_meas, double u_prev,
                double xhat[MODEL_NX]);

#ifdef __cplusplus
}
#endif

#endif
