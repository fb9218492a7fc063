/*
 * State estimation from the quantised positions of the Q8 card. The EKF predicts with the same
 * nonlinear model and RK4 as the reference, so a plant that follows the model is tracked
 * without lag; the differentiator is the fallback that needs no model.
 */
#include "pendulum/estimator.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

/* Normalised innovation squared below which the process noise stays as configured (chi^2 with
 * two degrees of freedom: 1 % of innovations lie above 9.2), and the largest multiplier. */
#define EST_NIS_NORMAL 9.2
#define EST_Q_SCALE_MAX 1000.0
/* Time constant of the learned measurement noise, s. */
#define EST_NOISE_TIME 1.0

void est_config_quantisation(struct est_config *c, const struct q8_config *q8)
{
    /* Quantisation error is uniform over one count: std = count / sqrt(12). */
    c->meas_std_q1 = q8_cart_resolution(q8) / sqrt(12.0);
    c->meas_std_q2 = q8_pend_resolution(q8) / sqrt(12.0);
}

void est_config_default(struct est_config *c, const struct q8_config *q8)
{
    c->kind = EST_KALMAN;
    c->Tc = 0.005;
    est_config_quantisation(c, q8);
    /* Unmodelled accelerations beside the force below: small, since every count of rod noise
     * they let through reaches the force through the rate gain (0.5 and 2 gave 1.5 N rms of
     * chatter in balance, 0.2 and 0.3 with the force noise 0.6 N, tools/demo --lockstep). */
    c->accel_std_q1 = 0.2;
    c->accel_std_q2 = 0.3;
    c->diff_cutoff_hz = 20.0;
    /* An unknown force of a few newtons on the cart (friction that sticks or is not known, a
     * mass error): 4 N took 2 N stick-slip from 0.0039 to 0.0012 rad rms at the same chatter. */
    c->force_std = 4.0;
}

const char *est_init(struct est *e, const struct est_config *c, const struct model_params *p)
{
    const char *bad = model_params_check(p);
    if (bad) {
        return bad;
    }
    if (c->kind != EST_KALMAN && c->kind != EST_DIFFERENTIATOR) {
        return "estimator kind must be kalman or differentiator";
    }
    if (!(c->Tc > 0.0) || !isfinite(c->Tc)) {
        return "estimator Tc must be positive";
    }
    if (!(c->meas_std_q1 > 0.0) || !(c->meas_std_q2 > 0.0) || !isfinite(c->meas_std_q1) ||
        !isfinite(c->meas_std_q2)) {
        return "measurement noise std must be positive";
    }
    if (!(c->accel_std_q1 > 0.0) || !(c->accel_std_q2 > 0.0) || !isfinite(c->accel_std_q1) ||
        !isfinite(c->accel_std_q2)) {
        return "process noise std must be positive";
    }
    if (!(c->force_std >= 0.0) || !isfinite(c->force_std)) {
        return "force noise std must be finite and not negative";
    }
    if (!(c->diff_cutoff_hz > 0.0) || !(c->diff_cutoff_hz < 0.5 / c->Tc)) {
        return "differentiator cut-off must be positive and below the Nyquist frequency";
    }
    memset(e, 0, sizeof *e);
    e->cfg = *c;
    e->model = *p;
    const double x0[MODEL_NX] = {0.0, M_PI, 0.0, 0.0};
    est_reset(e, x0);
    return NULL;
}

void est_reset(struct est *e, const double x[MODEL_NX])
{
    memcpy(e->x, x, sizeof e->x);
    memset(e->P, 0, sizeof e->P);
    /* A known state to within a few counts and a small speed. */
    e->P[0 * 5] = 1e-6;
    e->P[1 * 5] = 1e-5;
    e->P[2 * 5] = 1e-4;
    e->P[3 * 5] = 1e-3;
    e->prev_q[0] = x[0];
    e->prev_q[1] = x[1];
    e->missed = 0;
    e->initialised = 1;
    e->q_scale = 1.0;
    e->n_hist = 0;
    e->noise_var[0] = e->cfg.meas_std_q1 * e->cfg.meas_std_q1;
    e->noise_var[1] = e->cfg.meas_std_q2 * e->cfg.meas_std_q2;
}

void est_shift_cart(struct est *e, double dq1)
{
    e->x[0] += dq1;
    e->prev_q[0] += dq1;
    e->meas_hist[0][0] += dq1;
    e->meas_hist[1][0] += dq1;
}

/* C = A B for 4x4 row-major. */
static void est_mul(const double *A, const double *B, double *C)
{
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            double s = 0.0;
            for (int l = 0; l < 4; l++) {
                s += A[i * 4 + l] * B[l * 4 + j];
            }
            C[i * 4 + j] = s;
        }
    }
}

/* Time update over one period: the state along the model with the force held, and the
 * covariance grown by the linearised dynamics and the process noise, into e->x and e->P. */
static void est_predict(struct est *e, double u_prev)
{
    const double h = e->cfg.Tc;
    double A[16], F[16], FP[16], Ft[16], Bc[4];
    double *P = e->P;

    /* Covariance with the discrete Jacobian at the start of the period, second order: the
     * rod's 4.4 rad/s pole over 5 ms makes the first-order term alone a few per cent off. */
    model_jacobians(&e->model, e->x, u_prev, A, Bc, NULL);
    double A2[16];
    est_mul(A, A, A2);
    for (int i = 0; i < 16; i++) {
        F[i] = (i % 5 == 0 ? 1.0 : 0.0) + h * A[i] + 0.5 * h * h * A2[i];
    }
    model_rk4_step(&e->model, e->x, u_prev, h);
    est_mul(F, e->P, FP);
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            Ft[i * 4 + j] = F[j * 4 + i];
        }
    }
    est_mul(FP, Ft, P);
    /* Piecewise-constant white acceleration on each axis: G = (h^2/2, h). */
    const double sa[2] = {e->cfg.accel_std_q1, e->cfg.accel_std_q2};
    for (int a = 0; a < 2; a++) {
        const double v = sa[a] * sa[a] * e->q_scale;
        P[a * 4 + a] += 0.25 * h * h * h * h * v;
        P[a * 4 + (a + 2)] += 0.5 * h * h * h * v;
        P[(a + 2) * 4 + a] += 0.5 * h * h * h * v;
        P[(a + 2) * 4 + (a + 2)] += h * h * v;
    }
    /* An unknown force on the cart (friction that sticks or slips, a push, a mass error) moves
     * both axes at once, along B: as correlated noise G = (h^2/2 B, h B) the filter reads a cart
     * that lags the model as a force and corrects the rod's rate with it, which independent
     * accelerations cannot do without making the rod's estimate noisy. */
    if (e->cfg.force_std > 0.0) {
        const double v = e->cfg.force_std * e->cfg.force_std * e->q_scale;
        double G[4];
        G[0] = 0.5 * h * h * Bc[2];
        G[1] = 0.5 * h * h * Bc[3];
        G[2] = h * Bc[2];
        G[3] = h * Bc[3];
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) {
                P[i * 4 + j] += v * G[i] * G[j];
            }
        }
    }
}

/*
 * The measurement noise, learned: a second difference of the positions over two periods is
 * the motion's (at most a count or so: 50 rad/s^2 over 5 ms is 0.8 counts) plus 6 times the
 * variance of white noise on them. Its running mean over about a second, / 6, is the noise
 * variance when that exceeds the configured one (the quantisation): a noisy encoder is then
 * trusted less without being told, instead of its noise reaching the force through the rates.
 */
static void est_learn_noise(struct est *e, double q1, double q2)
{
    const double q[2] = {q1, q2};
    const double r0[2] = {e->cfg.meas_std_q1 * e->cfg.meas_std_q1,
                          e->cfg.meas_std_q2 * e->cfg.meas_std_q2};
    if (e->n_hist == 2) {
        const double alpha = e->cfg.Tc / EST_NOISE_TIME;
        for (int a = 0; a < 2; a++) {
            double d2 = q[a] - 2.0 * e->meas_hist[1][a] + e->meas_hist[0][a];
            if (a == 1) {
                d2 = model_wrap_angle(d2);
            }
            /* Clipped at 3 sigma: a kick is one large second difference, noise is many. */
            const double d2sq = fmin(d2 * d2, 9.0 * 6.0 * e->noise_var[a]);
            const double learned = e->noise_var[a] + alpha * (d2sq / 6.0 - e->noise_var[a]);
            e->noise_var[a] = fmax(learned, r0[a]);
        }
    }
    e->meas_hist[0][0] = e->meas_hist[1][0];
    e->meas_hist[0][1] = e->meas_hist[1][1];
    e->meas_hist[1][0] = q1;
    e->meas_hist[1][1] = q2;
    if (e->n_hist < 2) {
        e->n_hist++;
    }
}

static void est_kalman(struct est *e, double q1, double q2, double u_prev)
{
    est_predict(e, u_prev);
    double Pn[16];
    memcpy(Pn, e->P, sizeof Pn);

    est_learn_noise(e, q1, q2);
    /* Update with H = [I 0]: S = P[0:2,0:2] + R, K = P[:,0:2] S^-1. */
    const double r1 = e->noise_var[0];
    const double r2 = e->noise_var[1];
    const double s00 = Pn[0] + r1, s01 = Pn[1], s10 = Pn[4], s11 = Pn[5] + r2;
    const double det = s00 * s11 - s01 * s10;
    const double i00 = s11 / det, i01 = -s01 / det, i10 = -s10 / det, i11 = s00 / det;
    /* The measured angle is unwrapped (a continuous count), but compare modulo 2 pi anyway so
     * that a reset to a different turn does not look like a 2 pi error. */
    const double y0 = q1 - e->x[0];
    const double y1 = model_wrap_angle(q2 - e->x[1]);
    /* The process noise is small so that quantisation does not reach the force; a kick or a
     * push the model did not see shows as an innovation many sigma out, and then the next
     * predictions take proportionally more process noise until the filter has caught up. */
    const double nis = y0 * (i00 * y0 + i01 * y1) + y1 * (i10 * y0 + i11 * y1);
    e->q_scale = fmin(fmax(nis / EST_NIS_NORMAL, 1.0), EST_Q_SCALE_MAX);
    double K[4][2];
    for (int i = 0; i < 4; i++) {
        K[i][0] = Pn[i * 4 + 0] * i00 + Pn[i * 4 + 1] * i10;
        K[i][1] = Pn[i * 4 + 0] * i01 + Pn[i * 4 + 1] * i11;
        e->x[i] += K[i][0] * y0 + K[i][1] * y1;
    }
    /* Joseph form: P stays symmetric positive definite with the tiny R of the quantisation. */
    double IKH[16], T1[16], T2[16];
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            double v = (i == j) ? 1.0 : 0.0;
            if (j < 2) {
                v -= K[i][j];
            }
            IKH[i * 4 + j] = v;
        }
    }
    est_mul(IKH, Pn, T1);
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            T2[i * 4 + j] = IKH[j * 4 + i];
        }
    }
    est_mul(T1, T2, e->P);
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            e->P[i * 4 + j] += K[i][0] * r1 * K[j][0] + K[i][1] * r2 * K[j][1];
        }
    }
    for (int i = 0; i < 4; i++) {
        for (int j = i + 1; j < 4; j++) {
            const double v = 0.5 * (e->P[i * 4 + j] + e->P[j * 4 + i]);
            e->P[i * 4 + j] = v;
            e->P[j * 4 + i] = v;
        }
    }
}

static void est_differentiate(struct est *e, double q1, double q2)
{
    /* The difference spans the periods without a measurement too. */
    const double h = e->cfg.Tc * (double)(1 + e->missed);
    e->missed = 0;
    /* Exact discretisation of a first-order low-pass at the cut-off. */
    const double alpha = 1.0 - exp(-2.0 * M_PI * e->cfg.diff_cutoff_hz * h);
    const double v1 = (q1 - e->prev_q[0]) / h;
    const double v2 = model_wrap_angle(q2 - e->prev_q[1]) / h;
    e->x[0] = q1;
    e->x[1] = q2;
    e->x[2] += alpha * (v1 - e->x[2]);
    e->x[3] += alpha * (v2 - e->x[3]);
    e->prev_q[0] = q1;
    e->prev_q[1] = q2;
}

void est_update(struct est *e, double q1_meas, double q2_meas, double u_prev,
                double xhat[MODEL_NX])
{
    if (!isfinite(q1_meas) || !isfinite(q2_meas)) {
        /* A lost sample: carry the model forward, its uncertainty growing (the differentiator
         * holds, and remembers the gap), rather than correct with garbage. */
        if (e->initialised && e->cfg.kind == EST_KALMAN) {
            est_predict(e, u_prev);
        } else if (e->initialised) {
            e->missed++;
        }
        if (!(isfinite(e->x[0]) && isfinite(e->x[1]) && isfinite(e->x[2]) && isfinite(e->x[3]))) {
            memset(e->x, 0, sizeof e->x);
            e->x[1] = M_PI;
        }
        memcpy(xhat, e->x, sizeof e->x);
        return;
    }
    if (!e->initialised) {
        const double x0[MODEL_NX] = {q1_meas, q2_meas, 0.0, 0.0};
        est_reset(e, x0);
    } else if (e->cfg.kind == EST_KALMAN) {
        est_kalman(e, q1_meas, q2_meas, u_prev);
    } else {
        est_differentiate(e, q1_meas, q2_meas);
    }
    /* A diverged filter must not hand NaN to the controller: start again from the measurement. */
    if (!(isfinite(e->x[0]) && isfinite(e->x[1]) && isfinite(e->x[2]) && isfinite(e->x[3]))) {
        const double x0[MODEL_NX] = {q1_meas, q2_meas, 0.0, 0.0};
        est_reset(e, x0);
    }
    memcpy(xhat, e->x, sizeof e->x);
}
