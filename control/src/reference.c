/*
 * Swing-up reference: energy control of the pivot acceleration (paper, eq. 32-38) with cart
 * centring, then a short LQR phase near upright, simulated on the nonlinear model with the
 * force held over each Tc. Every sample obeys x[k+1] = model_rk4_step(x[k], u[k], Tc) exactly,
 * so the reference is a trajectory of the sampled plant and the controller's feedforward u0 is
 * consistent with its x0.
 */
#include "pendulum/reference.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

/* Above this |wrap(q2)| the catching LQR would need more force than the limit allows and the
 * linearisation is poor, so energy control keeps going until the rod is closer to upright. */
#define REF_CATCH_ANGLE_DEFAULT 0.35
/* Catching needs the energy close to the upright's; otherwise the rod passes upright too fast
 * for the LQR and energy control handles it better on the next swing. */
#define REF_CATCH_ENERGY_DEFAULT 0.2
/* A cart started off centre and moving: first stopped and brought to the centre (a spring of
 * this natural frequency, rad/s, critically damped, at most the pivot acceleration limit)
 * until it is within these (m, m/s), then swung up. */
#define REF_CENTRE_OMEGA 4.0
#define REF_CENTRED_CART 0.05
#define REF_CENTRED_SPEED 0.1
/* The stiffer centring spring of the last tries: the configured gains times these. */
#define REF_STIFF_CENTRE_P 2.0
#define REF_STIFF_CENTRE_D 1.5

const char *ref_status_name(enum ref_status s)
{
    switch (s) {
    case REF_OK:
        return "ok";
    case REF_ERR_ARGUMENT:
        return "argument";
    case REF_ERR_CAPACITY:
        return "capacity";
    case REF_ERR_TRACK:
        return "track";
    case REF_ERR_FORCE:
        return "force";
    case REF_ERR_TIMEOUT:
        return "timeout";
    }
    return "unknown";
}

void ref_config_default(struct ref_config *c)
{
    c->Tc = 0.005;
    c->n_accel = 0.55;
    c->k_energy = 20.0;
    c->k_center_p = 6.0;
    c->k_center_d = 5.0;
    c->track_half = 0.5;
    c->force_max = 40.0;
    c->t_max = 15.0;
    c->upright_angle = 0.01;
    c->upright_rate = 0.05;
    c->upright_cart = 0.02;
    c->catch_angle = REF_CATCH_ANGLE_DEFAULT;
    c->catch_energy = REF_CATCH_ENERGY_DEFAULT;
    c->force_ref_max = 30.0;
}

/* The reason is the check's; @p field (may be NULL) names the member it is about. */
static const char *ref_bad(const char **field, const char *name, const char *why)
{
    if (field) {
        *field = name;
    }
    return why;
}

const char *ref_config_check(const struct ref_config *c, const char **field)
{
    if (!(c->Tc >= REF_TC_MIN) || !(c->Tc <= REF_TC_MAX)) {
        return ref_bad(field, "Tc", "Tc must be in [1e-4, 0.1] s");
    }
    if (!(c->n_accel > 0.0) || !isfinite(c->n_accel)) {
        return ref_bad(field, "n_accel", "n_accel must be positive");
    }
    if (!(c->k_energy > 0.0) || !isfinite(c->k_energy)) {
        return ref_bad(field, "k_energy", "k_energy must be positive (no energy gain: no swing-up)");
    }
    if (!(c->k_center_p >= 0.0) || !isfinite(c->k_center_p)) {
        return ref_bad(field, "k_center_p", "centring gains must be finite and not negative");
    }
    if (!(c->k_center_d >= 0.0) || !isfinite(c->k_center_d)) {
        return ref_bad(field, "k_center_d", "centring gains must be finite and not negative");
    }
    if (!(c->track_half > 0.0) || !isfinite(c->track_half)) {
        return ref_bad(field, "track_half", "track_half must be positive");
    }
    if (!(c->force_max > 0.0) || !isfinite(c->force_max)) {
        return ref_bad(field, "force_max", "force_max must be positive");
    }
    if (!(c->force_ref_max > 0.0) || !(c->force_ref_max <= c->force_max)) {
        return ref_bad(field, "force_ref_max",
                       "force_ref_max must be positive and not above force_max");
    }
    if (!(c->t_max > 0.0) || !isfinite(c->t_max)) {
        return ref_bad(field, "t_max", "t_max must be positive");
    }
    /* The work and the memory a reference may ask for: samples are t_max / Tc + 1. */
    if (!(ceil(c->t_max / c->Tc - 1e-9) + 1.0 <= (double)REF_SAMPLES_MAX)) {
        return ref_bad(field, "t_max", "t_max / Tc is above REF_SAMPLES_MAX (1e5) samples");
    }
    if (!(c->upright_angle > 0.0) || !(c->upright_rate > 0.0) || !(c->upright_cart > 0.0)) {
        return ref_bad(field, "upright_angle",
                       "the truncation set (upright_angle, upright_rate, upright_cart) must be "
                       "positive");
    }
    if (!(c->catch_angle >= 0.0) || !(c->catch_angle < 1.5)) {
        return ref_bad(field, "catch_angle", "catch_angle must be in [0, 1.5) rad");
    }
    if (!(c->catch_energy >= 0.0)) {
        return ref_bad(field, "catch_energy", "catch_energy must not be negative");
    }
    return NULL;
}

size_t ref_memsize(int capacity)
{
    if (capacity < 0) {
        return 0;
    }
    return (size_t)capacity * (MODEL_NX + 1) * sizeof(double);
}

void ref_init(struct ref_trajectory *r, int capacity, void *mem)
{
    memset(r, 0, sizeof *r);
    r->capacity = capacity > 0 ? capacity : 0;
    r->x = (double *)mem;
    r->u = r->x + (size_t)r->capacity * MODEL_NX;
    r->Tc = 0.005;
    ref_set_upright(r, 0.0);
}

void ref_set_upright(struct ref_trajectory *r, double q2_upright)
{
    r->len = 0;
    r->x_end[0] = 0.0;
    r->x_end[1] = 2.0 * M_PI * round(q2_upright / (2.0 * M_PI));
    r->x_end[2] = 0.0;
    r->x_end[3] = 0.0;
    r->status = REF_OK;
    r->t_end = 0.0;
    r->max_abs_force = 0.0;
    r->max_abs_q1 = 0.0;
}

/* Discrete A, B of the model linearised at upright over one hold of h: the exponential series,
 * because a hold of 5 ms on a 4.4 rad/s unstable pole wants better than Euler for the LQR. */
static void ref_discretise(const struct model_params *p, double h, double Ad[16], double Bd[4])
{
    const double xu[MODEL_NX] = {0.0, 0.0, 0.0, 0.0};
    double A[16], B[4], term[16], tmp[16], Ti[16];

    model_jacobians(p, xu, 0.0, A, B, NULL);
    /* Ad = sum (A h)^k / k!, Bd = sum A^k h^(k+1) / (k+1)! B. */
    for (int i = 0; i < 16; i++) {
        term[i] = (i % 5 == 0) ? 1.0 : 0.0;
        Ad[i] = term[i];
        Ti[i] = term[i] * h;
    }
    for (int k = 1; k < 12; k++) {
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) {
                double s = 0.0;
                for (int l = 0; l < 4; l++) {
                    s += term[i * 4 + l] * A[l * 4 + j];
                }
                tmp[i * 4 + j] = s * h / k;
            }
        }
        memcpy(term, tmp, sizeof term);
        for (int i = 0; i < 16; i++) {
            Ad[i] += term[i];
            Ti[i] += term[i] * h / (k + 1);
        }
    }
    for (int i = 0; i < 4; i++) {
        double s = 0.0;
        for (int l = 0; l < 4; l++) {
            s += Ti[i * 4 + l] * B[l];
        }
        Bd[i] = s;
    }
}

/* Infinite-horizon discrete LQR gain by Riccati iteration (single input, so no inversion). */
static void ref_lqr(const struct model_params *p, double h, double K[4])
{
    static const double Qw[4] = {20.0, 40.0, 1.0, 1.0};
    const double R = 0.05;
    double Ad[16], Bd[4], P[16], PA[16], PB[4], Pn[16];

    ref_discretise(p, h, Ad, Bd);
    memset(P, 0, sizeof P);
    for (int i = 0; i < 4; i++) {
        P[i * 5] = Qw[i];
    }
    for (int it = 0; it < 20000; it++) {
        double bpb = R;
        for (int i = 0; i < 4; i++) {
            double s = 0.0;
            for (int l = 0; l < 4; l++) {
                s += P[i * 4 + l] * Bd[l];
            }
            PB[i] = s;
            for (int j = 0; j < 4; j++) {
                double t = 0.0;
                for (int l = 0; l < 4; l++) {
                    t += P[i * 4 + l] * Ad[l * 4 + j];
                }
                PA[i * 4 + j] = t;
            }
        }
        for (int i = 0; i < 4; i++) {
            bpb += Bd[i] * PB[i];
        }
        /* K = (R + B'PB)^-1 B'PA */
        for (int j = 0; j < 4; j++) {
            double s = 0.0;
            for (int l = 0; l < 4; l++) {
                s += Bd[l] * PA[l * 4 + j];
            }
            K[j] = s / bpb;
        }
        double apb[4];
        for (int i = 0; i < 4; i++) {
            double t = 0.0;
            for (int l = 0; l < 4; l++) {
                t += Ad[l * 4 + i] * PB[l];
            }
            apb[i] = t;
        }
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) {
                double apa = 0.0;
                for (int l = 0; l < 4; l++) {
                    apa += Ad[l * 4 + i] * PA[l * 4 + j];
                }
                Pn[i * 4 + j] = (i == j ? Qw[i] : 0.0) + apa - apb[i] * K[j];
            }
        }
        /* Symmetrise: rounding would otherwise grow an antisymmetric part without bound. */
        double change = 0.0;
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) {
                const double v = 0.5 * (Pn[i * 4 + j] + Pn[j * 4 + i]);
                change = fmax(change, fabs(v - P[i * 4 + j]));
                P[i * 4 + j] = v;
            }
        }
        if (change < 1e-12 * (1.0 + fabs(P[5]))) {
            break;
        }
    }
}

static double ref_sat(double v, double lim)
{
    if (v > lim) {
        return lim;
    }
    if (v < -lim) {
        return -lim;
    }
    return v;
}

/* The energy-control force of eq. 38 with the centring term, before the force limit. */
static double ref_energy_force(const struct ref_config *c, const struct model_params *p,
                               const double x[MODEL_NX])
{
    const double amax = c->n_accel * p->g;
    const double E = model_energy(p, x);
    const double w = x[3] * cos(x[1]);
    /* dE/dt = -m1 ls a q2dot cos q2: a of the sign of E w pumps energy in while E < 0 and out
     * while E > 0. Near rest any sign starts the swing: the first push of energy control is
     * the longest (the swing is slow at small amplitude), so aim it towards the centre. */
    double sgn = (w >= 0.0) ? 1.0 : -1.0;
    if (fabs(w) < 1e-3) {
        sgn = (x[0] > 0.0) ? 1.0 : -1.0;
    }
    double a = ref_sat(c->k_energy * E * sgn, amax);
    /* Energy control alone lets the cart drift; a spring and damper towards the centre keeps it
     * on the track at the price of a slower swing-up. */
    a -= c->k_center_p * x[0] + c->k_center_d * x[2];
    a = ref_sat(a, amax);
    return model_force_for_accel(p, x, a);
}

static int ref_in_truncation_set(const struct ref_config *c, const double x[MODEL_NX])
{
    return fabs(model_wrap_angle(x[1])) < c->upright_angle && fabs(x[3]) < c->upright_rate &&
           fabs(x[0]) < c->upright_cart && fabs(x[2]) < c->upright_cart;
}

/* The pivot acceleration that stops the cart and brings it to the centre, ignoring the rod: a
 * critically damped spring of REF_CENTRE_OMEGA, at most the energy control's own limit. */
static double ref_centre_force(const struct ref_config *c, const struct model_params *p,
                               const double x[MODEL_NX])
{
    const double w = REF_CENTRE_OMEGA;
    const double a = ref_sat(-w * w * x[0] - 2.0 * w * x[2], c->n_accel * p->g);
    return model_force_for_accel(p, x, a);
}

static int ref_centred(const double x[MODEL_NX])
{
    return fabs(x[0]) < REF_CENTRED_CART && fabs(x[2]) < REF_CENTRED_SPEED;
}

static enum ref_status ref_generate_once(const struct ref_config *c,
                                        const struct model_params *p, const double x0[MODEL_NX],
                                        double catch_angle, int rising_only, int centre_first,
                                        const double K[4], struct ref_trajectory *r)
{
    /* The upright rod's unstable mode is z = e + q2dot / omega (as in the daemon's balance
     * region): small while the rod rises towards upright, large while it falls away. */
    const double omega = sqrt(p->m1 * p->g * p->ls / model_pivot_inertia(p));
    double x[MODEL_NX];
    int catching = 0;

    r->len = 0;
    r->t_end = 0.0;
    r->max_abs_force = 0.0;
    r->max_abs_q1 = 0.0;
    if (ref_config_check(c, NULL) || model_params_check(p)) {
        r->status = REF_ERR_ARGUMENT;
        return r->status;
    }
    for (int i = 0; i < MODEL_NX; i++) {
        if (!isfinite(x0[i])) {
            r->status = REF_ERR_ARGUMENT;
            return r->status;
        }
    }
    r->Tc = c->Tc;
    const double steps = ceil(c->t_max / c->Tc - 1e-9);
    if (steps + 1.0 > (double)r->capacity) {
        r->status = REF_ERR_CAPACITY;
        return r->status;
    }
    if (fabs(x0[0]) >= c->track_half) {
        r->status = REF_ERR_TRACK;
        return r->status;
    }
    memcpy(x, x0, sizeof x);
    int centring = centre_first;
    const int kmax = (int)steps;
    enum ref_status st = REF_ERR_TIMEOUT;
    for (int k = 0; k <= kmax; k++) {
        double *xk = r->x + (size_t)k * MODEL_NX;
        memcpy(xk, x, sizeof x);
        r->len = k + 1;
        r->max_abs_q1 = fmax(r->max_abs_q1, fabs(x[0]));
        if (fabs(x[0]) >= c->track_half) {
            r->u[k] = 0.0;
            st = REF_ERR_TRACK;
            break;
        }
        if (ref_in_truncation_set(c, x)) {
            /* The last sample is the truncation point; the controller's reference jumps from
             * it to x_end, which the truncation set keeps small. */
            r->u[k] = 0.0;
            st = REF_OK;
            break;
        }
        if (k == kmax) {
            r->u[k] = 0.0;
            break;
        }
        const double e = model_wrap_angle(x[1]);
        centring = centring && !ref_centred(x);
        if (!centring && !catching && catch_angle > 0.0 && fabs(e) < catch_angle &&
            fabs(model_energy(p, x)) < c->catch_energy &&
            (!rising_only || fabs(e + x[3] / omega) < catch_angle)) {
            /* Latched: once caught, energy control would only fight the LQR. */
            catching = 1;
        }
        double u;
        if (centring) {
            u = ref_centre_force(c, p, x);
        } else if (catching) {
            const double d[4] = {x[0], e, x[2], x[3]};
            u = -(K[0] * d[0] + K[1] * d[1] + K[2] * d[2] + K[3] * d[3]);
        } else {
            u = ref_energy_force(c, p, x);
        }
        if (!isfinite(u)) {
            st = REF_ERR_FORCE;
            r->u[k] = 0.0;
            break;
        }
        /* The reference keeps force_max - force_ref_max for the feedback around it. */
        u = ref_sat(u, c->force_ref_max);
        r->u[k] = u;
        r->max_abs_force = fmax(r->max_abs_force, fabs(u));
        model_rk4_step(p, x, u, c->Tc);
    }
    r->t_end = (r->len - 1) * c->Tc;
    const double *xl = r->x + (size_t)(r->len - 1) * MODEL_NX;
    r->x_end[0] = 0.0;
    r->x_end[1] = 2.0 * M_PI * round(xl[1] / (2.0 * M_PI));
    r->x_end[2] = 0.0;
    r->x_end[3] = 0.0;
    r->status = st;
    return st;
}

enum ref_status ref_generate(const struct ref_config *c, const struct model_params *p,
                             const double x0[MODEL_NX], struct ref_trajectory *r)
{
    double K[4];
    enum ref_status st;

    r->len = 0;
    if (ref_config_check(c, NULL) || model_params_check(p)) {
        r->status = REF_ERR_ARGUMENT;
        return r->status;
    }
    ref_lqr(p, c->Tc, K);
    /* A rod caught while it falls away from upright fast, or with the cart off-centre, can
     * drive the LQR off the track; a smaller catch region lets energy control take it round
     * once more instead. Near upright and falling away (0.1 rad at 1 rad/s), the first two
     * catch it at once and lose the track, and the smallest is never reached: energy control
     * brings the rod back to turn about 0.1 rad short of upright, again and again. Only then
     * is the catch kept to a rod rising towards upright (its unstable mode small too), which
     * lets it fall, go round once and be caught as it turns. A reference that plans without it
     * is the same as before. Each 15 s simulation costs well under a millisecond. */
    static const struct {
        double scale;
        int rising_only;
    } catches[] = {{1.0, 0}, {0.5, 0}, {0.25, 0}, {1.0, 1}, {0.5, 1}, {0.25, 1}};
    /* A cart started off centre and moving (a fall caught late, SAFE's recovery after a
     * re-centring, a rig powered on with the cart anywhere) leaves the track under energy
     * control, whose centring spring is soft so that the swing is not slowed: such a plan first
     * stops the cart and brings it to the centre, and swings up from there; failing that, the
     * same with a stiffer centring spring throughout. Measured over the full sweep of
     * tests/daemon/test_start_grid.cc (the cart within 0.45 m at up to 1 m/s, the rod within
     * 0.8 rad and 4 rad/s of upright or anywhere at up to 6 rad/s; the starts the cart cannot
     * stop from are the supervisor's): 2834 of 38967 had no reference before, 86 with the
     * centring first alone (ref_config_default, the grid's states as they are), none with the
     * stiffer spring too. Starts that planned before plan the same. */
    struct ref_config stiff = *c;
    stiff.k_center_p *= REF_STIFF_CENTRE_P;
    stiff.k_center_d *= REF_STIFF_CENTRE_D;
    const struct ref_config *gains[] = {c, &stiff};
    for (size_t g = 0; g < sizeof gains / sizeof gains[0]; g++) {
        for (int centre_first = 0; centre_first <= 1; centre_first++) {
            for (size_t i = 0; i < sizeof catches / sizeof catches[0]; i++) {
                st = ref_generate_once(gains[g], p, x0, catches[i].scale * c->catch_angle,
                                       catches[i].rising_only, centre_first, K, r);
                if (st != REF_ERR_TRACK && st != REF_ERR_TIMEOUT) {
                    return st;
                }
            }
        }
    }
    return st;
}

int ref_cart_stops_inside(double q1, double v, double a_max, double limit)
{
    if (!(a_max > 0.0) || q1 * v <= 0.0) {
        return 1;
    }
    return fabs(q1) + v * v / (2.0 * a_max) <= limit;
}

void ref_at(const struct ref_trajectory *r, double t, double x[MODEL_NX], double *u)
{
    if (r->len <= 0 || t > r->t_end || !(t == t)) {
        memcpy(x, r->x_end, sizeof r->x_end);
        if (u) {
            *u = 0.0;
        }
        return;
    }
    if (t <= 0.0) {
        memcpy(x, r->x, MODEL_NX * sizeof(double));
        if (u) {
            *u = r->u[0];
        }
        return;
    }
    const double s = t / r->Tc;
    /* t = k Tc computed by the caller may land a hair below the grid point: that is still
     * sample k, whose force is held from there on. */
    /* s > 0 here, so truncation is floor(), without the call baseline x86-64 makes of it. */
    int k = (int)(s + 1e-9);
    if (k >= r->len - 1) {
        /* t == t_end within rounding: the last sample. */
        k = r->len - 1;
        memcpy(x, r->x + (size_t)k * MODEL_NX, MODEL_NX * sizeof(double));
        if (u) {
            *u = r->u[k];
        }
        return;
    }
    const double d = s - k;
    const double f = d > 0.0 ? d : 0.0;
    const double *a = r->x + (size_t)k * MODEL_NX;
    const double *b = a + MODEL_NX;
    for (int i = 0; i < MODEL_NX; i++) {
        x[i] = a[i] + f * (b[i] - a[i]);
    }
    if (u) {
        *u = r->u[k];
    }
}
