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

/*
 * What the model does not know about the cart: a bias force b and the Coulomb level fc, as two
 * more states of this filter (random walks), rather than a disturbance observer beside it or an
 * adaptive law on the controller's error. Why: the filter already holds the model, the force
 * applied and the covariance of everything it believes, so the same innovations give b and fc
 * with the right weights against the rates and the positions, and nothing else needs a
 * bandwidth of its own. And the friction keeps its structure: its sign turns with the cart's
 * direction within a period, faster than any observer of one lumped force follows (such an
 * observer lags each reversal by its bandwidth, and a stuck cart winds it up against the
 * controller's own force), so only its level is learned, slowly, while the feedforward turns
 * its sign at once (control/src/controller.c, ctl_friction). b is what stays: a cable, a slope,
 * an amplifier offset. The fast rest (the stick itself, a push) is the force noise along B.
 * Both start uncertain (EST_*_SD0), so that a rig's few newtons are found within a second of
 * a swing-up's start (the cart then travels fast both ways, where fc and b are told apart).
 * Then b may drift by 0.5 N per sqrt(s): a 2 N step is followed within 1.5 s
 * (tests/control/test_disturbance.cc). fc changes with temperature and wear, slowly: 0.02 N per
 * sqrt(s), which keeps what the filter cannot tell apart from drifting (0.5 N per sqrt(s) let a
 * frictionless plant's 0 N drift to 1.1 N in 15 s of balance: the feedforward's chatter then
 * doubled the rms force).
 */
#define EST_BIAS_STD_DEFAULT 0.5
#define EST_FRICTION_STD_DEFAULT 0.02
/* Their spread at a reset: nothing known, of the size of a rig's (a few newtons). */
#define EST_BIAS_SD0 2.0
#define EST_FRICTION_SD0 2.0
/* Below a friction level of this, N, the bias is learned at any cart speed: a stuck cart's
 * force is at most the friction's, so a windup is bounded by it, and a mismatch that the
 * swing-up put into the bias (rod mass +20 %: -0.26 N, the cart 2.6 mm off centre in balance)
 * is taken out again while balancing (0.4 mm). */
#define EST_STICK_FRICTION 0.5
/* Below this cart speed b and fc are held: the cart may be stuck, and where it slides this
 * slowly the model's smoothed friction, fc tanh(q1dot / fc_vel), is short of the plant's full
 * level (76 % at fc_vel, 0.01 m/s), a shortfall the filter would put into fc: held below
 * 0.01 m/s, 2 N was learned as 2.5-2.8 N while balancing; below 0.03 m/s (tanh 0.995), as 2.00. */
#define EST_STICK_SPEED_DEFAULT 0.03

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
    c->disturbance = 1;
    c->bias_std = EST_BIAS_STD_DEFAULT;
    c->friction_std = EST_FRICTION_STD_DEFAULT;
    c->bias_max = 10.0;
    c->friction_max = 10.0;
    c->stick_speed = EST_STICK_SPEED_DEFAULT;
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
    if (c->disturbance != 0 && c->disturbance != 1) {
        return "disturbance must be 0 or 1";
    }
    if (!(c->bias_std >= 0.0) || !isfinite(c->bias_std) || !(c->friction_std >= 0.0) ||
        !isfinite(c->friction_std)) {
        return "disturbance noise std must be finite and not negative";
    }
    if (!(c->bias_max >= 0.0) || !isfinite(c->bias_max) || !(c->friction_max >= 0.0) ||
        !isfinite(c->friction_max)) {
        return "disturbance limits must be finite and not negative";
    }
    if (!(c->stick_speed >= 0.0) || !isfinite(c->stick_speed)) {
        return "stick speed must be finite and not negative";
    }
    if (c->disturbance && !(p->fc <= c->friction_max)) {
        return "the model's Coulomb friction fc is above the estimator's friction limit";
    }
    memset(e, 0, sizeof *e);
    e->cfg = *c;
    e->model = *p;
    const double x0[MODEL_NX] = {0.0, M_PI, 0.0, 0.0};
    est_reset(e, x0);
    return NULL;
}

/* The disturbance is a state of the filter only for the Kalman kind, and when asked for. */
static int est_learns(const struct est *e)
{
    return e->cfg.disturbance && e->cfg.kind == EST_KALMAN;
}

void est_reset(struct est *e, const double x[MODEL_NX])
{
    memcpy(e->x, x, sizeof e->x);
    memset(e->P, 0, sizeof e->P);
    /* A known state to within a few counts and a small speed. */
    EST_P(e, 0, 0) = 1e-6;
    EST_P(e, 1, 1) = 1e-5;
    EST_P(e, 2, 2) = 1e-4;
    EST_P(e, 3, 3) = 1e-3;
    e->d[0] = 0.0;
    e->d[1] = e->model.fc;
    if (est_learns(e)) {
        /* Not known at all: about the size of what the tests plant (2-3 N). */
        EST_P(e, EST_BIAS, EST_BIAS) = EST_BIAS_SD0 * EST_BIAS_SD0;
        EST_P(e, EST_FRICTION, EST_FRICTION) = EST_FRICTION_SD0 * EST_FRICTION_SD0;
    }
    e->prev_q[0] = x[0];
    e->prev_q[1] = x[1];
    e->missed = 0;
    e->initialised = 1;
    e->held[0] = 0;
    e->held[1] = 0;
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

void est_disturbance(const struct est *e, double *bias, double *friction)
{
    if (bias) {
        *bias = e->d[0];
    }
    if (friction) {
        *friction = e->d[1];
    }
}

/* C = A B for n x n row-major (n = EST_NS). */
static void est_mul(const double *A, const double *B, double *C)
{
    for (int i = 0; i < EST_NS; i++) {
        for (int j = 0; j < EST_NS; j++) {
            double s = 0.0;
            for (int l = 0; l < EST_NS; l++) {
                s += A[i * EST_NS + l] * B[l * EST_NS + j];
            }
            C[i * EST_NS + j] = s;
        }
    }
}

/* The model the filter predicts with: its friction level is the estimated one. */
static void est_model(const struct est *e, struct model_params *m)
{
    *m = e->model;
    m->fc = e->d[1];
}

/* Time update over one period: the state along the model with the force held (the drive's
 * and the bias), and the covariance grown by the linearised dynamics and the process noise,
 * into e->x and e->P. b and fc are constant in the model: random walks in the noise. */
static void est_predict(struct est *e, double u_prev)
{
    const double h = e->cfg.Tc;
    enum { N = EST_NS };
    double A[16], Bc[4], A6[N * N], A2[N * N], A3[N * N], F[N * N], FP[N * N], Ft[N * N];
    double *P = e->P;
    struct model_params m;
    est_model(e, &m);
    const double u = u_prev + e->d[0];

    /* Covariance with the discrete Jacobian at the start of the period, to third order: the
     * rod's 4.4 rad/s pole over 5 ms makes the first-order term alone a few per cent off, and
     * the bias's way into the cart's position (h^2/2 B, then h^3/6 A B through the cart's
     * damping) needs the third for 0.1 % (tests/control/test_estimator.cc). */
    model_jacobians(&m, e->x, u, A, Bc, NULL);
    memset(A6, 0, sizeof A6);
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            A6[i * N + j] = A[i * 4 + j];
        }
    }
    if (est_learns(e)) {
        /* b enters as the force does; fc as -fc tanh(q1dot / fc_vel) does. */
        const double th = tanh(e->x[2] / m.fc_vel);
        for (int i = 2; i < 4; i++) {
            A6[i * N + EST_BIAS] = Bc[i];
            A6[i * N + EST_FRICTION] = -th * Bc[i];
        }
    }
    est_mul(A6, A6, A2);
    est_mul(A2, A6, A3);
    for (int i = 0; i < N * N; i++) {
        F[i] = (i % (N + 1) == 0 ? 1.0 : 0.0) + h * A6[i] + 0.5 * h * h * A2[i] +
               (h * h * h / 6.0) * A3[i];
    }
    model_rk4_step(&m, e->x, u, h);
    est_mul(F, P, FP);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) {
            Ft[i * N + j] = F[j * N + i];
        }
    }
    est_mul(FP, Ft, P);
    /* Piecewise-constant white acceleration on each axis: G = (h^2/2, h). */
    const double sa[2] = {e->cfg.accel_std_q1, e->cfg.accel_std_q2};
    for (int a = 0; a < 2; a++) {
        const double v = sa[a] * sa[a] * e->q_scale;
        P[a * N + a] += 0.25 * h * h * h * h * v;
        P[a * N + (a + 2)] += 0.5 * h * h * h * v;
        P[(a + 2) * N + a] += 0.5 * h * h * h * v;
        P[(a + 2) * N + (a + 2)] += h * h * v;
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
                P[i * N + j] += v * G[i] * G[j];
            }
        }
    }
    /* b and fc drift only while they can be learned (est_kalman says when). */
    if (est_learns(e) && !e->held[0]) {
        P[EST_BIAS * N + EST_BIAS] += h * e->cfg.bias_std * e->cfg.bias_std;
    }
    if (est_learns(e) && !e->held[1]) {
        P[EST_FRICTION * N + EST_FRICTION] += h * e->cfg.friction_std * e->cfg.friction_std;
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

/* b and fc within their limits: a state the physics bounds (fc >= 0), and a limit on what an
 * odd stretch of data can make the feedforward do. */
static void est_clamp_disturbance(struct est *e)
{
    e->d[0] = fmax(-e->cfg.bias_max, fmin(e->cfg.bias_max, e->d[0]));
    e->d[1] = fmax(0.0, fmin(e->cfg.friction_max, e->d[1]));
}

static void est_kalman(struct est *e, double q1, double q2, double u_prev)
{
    enum { N = EST_NS };
    est_predict(e, u_prev);
    double Pn[N * N];
    memcpy(Pn, e->P, sizeof Pn);

    est_learn_noise(e, q1, q2);
    /* Update with H = [I 0]: S = P[0:2,0:2] + R, K = P[:,0:2] S^-1. */
    const double r1 = e->noise_var[0];
    const double r2 = e->noise_var[1];
    const double s00 = Pn[0] + r1, s01 = Pn[1], s10 = Pn[N], s11 = Pn[N + 1] + r2;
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
    /* Anti-windup: a cart that may be stuck (stick-slip holds it while the force on it is
     * below the friction's level) tells nothing of b, and the force that holds it is the
     * controller's own: learning it would feed the controller's force back into its
     * feedforward. Nor does a cart that slides slowly tell fc: the model's smoothed friction is
     * short of the full level there. So b and fc are learned only while the cart surely slides,
     * faster than stick_speed by two standard deviations of its estimated speed (noisy encoders
     * widen that), b also while the friction is too small to hold the cart (below
     * EST_STICK_FRICTION, where a windup is bounded by that friction). Nor from an innovation
     * far outside its spread (a push, a stall, a sample taken late: in real time, before this,
     * the swing-up's late samples put 2.8 N into b and 1.5 N into fc on a nominal plant). A held
     * state has a zero gain (a Schmidt update, which the Joseph form below keeps consistent)
     * and does not drift (est_predict). */
    const int sliding = fabs(e->x[2]) > e->cfg.stick_speed + 2.0 * sqrt(Pn[2 * N + 2]);
    const int odd = nis > EST_NIS_NORMAL;
    e->held[0] = est_learns(e) && ((!sliding && e->d[1] >= EST_STICK_FRICTION) || odd);
    e->held[1] = est_learns(e) && (!sliding || odd);
    double K[N][2];
    memset(K, 0, sizeof K);
    for (int i = 0; i < N; i++) {
        if (i >= MODEL_NX && (!est_learns(e) || e->held[i - MODEL_NX])) {
            continue;
        }
        K[i][0] = Pn[i * N + 0] * i00 + Pn[i * N + 1] * i10;
        K[i][1] = Pn[i * N + 0] * i01 + Pn[i * N + 1] * i11;
    }
    for (int i = 0; i < MODEL_NX; i++) {
        e->x[i] += K[i][0] * y0 + K[i][1] * y1;
    }
    if (est_learns(e)) {
        for (int i = MODEL_NX; i < N; i++) {
            e->d[i - MODEL_NX] += K[i][0] * y0 + K[i][1] * y1;
        }
        est_clamp_disturbance(e);
    }
    /* Joseph form: P stays symmetric positive definite with the tiny R of the quantisation,
     * and right for any gain (the held rows' zero too). */
    double IKH[N * N], T1[N * N], T2[N * N];
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) {
            double v = (i == j) ? 1.0 : 0.0;
            if (j < 2) {
                v -= K[i][j];
            }
            IKH[i * N + j] = v;
        }
    }
    est_mul(IKH, Pn, T1);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) {
            T2[i * N + j] = IKH[j * N + i];
        }
    }
    est_mul(T1, T2, e->P);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) {
            e->P[i * N + j] += K[i][0] * r1 * K[j][0] + K[i][1] * r2 * K[j][1];
        }
    }
    for (int i = 0; i < N; i++) {
        for (int j = i + 1; j < N; j++) {
            const double v = 0.5 * (e->P[i * N + j] + e->P[j * N + i]);
            e->P[i * N + j] = v;
            e->P[j * N + i] = v;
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
        if (!(isfinite(e->d[0]) && isfinite(e->d[1]))) {
            e->d[0] = 0.0;
            e->d[1] = e->model.fc;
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
    if (!(isfinite(e->x[0]) && isfinite(e->x[1]) && isfinite(e->x[2]) && isfinite(e->x[3]) &&
          isfinite(e->d[0]) && isfinite(e->d[1]))) {
        const double x0[MODEL_NX] = {q1_meas, q2_meas, 0.0, 0.0};
        est_reset(e, x0);
    }
    memcpy(xhat, e->x, sizeof e->x);
}
