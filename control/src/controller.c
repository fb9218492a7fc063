/*
 * One control period of the paper's method (section 2): the reference at t, the LTV model
 * along the next N T of it, the closed-form gain of the chosen case, and the feedback around
 * the reference force. The gain is solved every period from the reference itself: no table,
 * so a reference made at run time (after a fall) is controlled like the first.
 */
#include "pendulum/controller.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "pendulum/ltv.h"
#include "pendulum/os.h"

struct ctl {
    struct ctl_config cfg;
    struct model_params model;
    struct ref_trajectory ref;
    struct mpc *mpc;
    double *A;            /* 16 N */
    double *B;            /* 4 N */
    double t_start;       /* time the current reference starts, s */
    double x_int;         /* integral of the cart-position error, m s (case 4) */
    double fc;            /* the cart's Coulomb friction, N, cancelled by feedforward: the
                           * model's at start, then as estimated (ctl_set_disturbance) */
    double fc_vel;        /* the speed over which its feedforward turns its sign, m/s */
    double bias;          /* the estimated bias force on the cart, N, cancelled by feedforward */
    int nx;               /* 4, or 5 in case 4 */
};

#define CTL_ALIGN 64
/* The Coulomb feedforward's sign turns over 2 mm/s, about the estimated cart speed's noise at
 * rest (0.002 m/s rms, tests/control/test_estimator_quiet.cc): sharper chatters at +-fc, wider
 * leaves a dead band in which a stuck cart waits for the feedback alone to exceed the friction
 * (the feedforward at rest is fc tanh(T u / (M friction_speed)): half of fc for 0.7 N of
 * feedback at 0.01 m/s). Measured, 2 N stick-slip not told, lockstep (tools/demo --lockstep
 * --sim-set plant.fc=2): 0.010 m/s 0.0013 rad and 3.9 mm rms (case 3), 0.0021 rad (case 4);
 * 0.005 m/s 0.0011 rad, 2.9 mm, 0.0016 rad; 0.002 m/s 0.0007 rad, 1.4 mm, 0.0011 rad. */
#define CTL_FRICTION_SPEED_DEFAULT 0.002

static size_t ctl_round(size_t n)
{
    return (n + CTL_ALIGN - 1) & ~(size_t)(CTL_ALIGN - 1);
}

static int ctl_capacity(const struct ctl_config *c)
{
    return (int)ceil(c->ref_seconds_max / c->Tc - 1e-9) + 2;
}

void ctl_config_default(struct ctl_config *c)
{
    memset(c, 0, sizeof *c);
    c->mpc_case = MPC_CASE_TERMINAL_WEIGHTED;
    c->solver = MPC_SOLVER_STRUCTURED;
    c->lambda = 0.1;
    c->T = 0.04;
    c->N = 30;
    c->Tc = 0.005;
    for (int i = 0; i < MPC_NX_MAX; i++) {
        c->weights[i] = 1.0;
    }
    c->force_max = 40.0;
    c->friction_speed = CTL_FRICTION_SPEED_DEFAULT;
    ref_config_default(&c->ref);
    c->ref_seconds_max = c->ref.t_max;
}

const char *ctl_config_check(const struct ctl_config *c)
{
    if (c->mpc_case < MPC_CASE_FREE_END || c->mpc_case > MPC_CASE_INTEGRATOR) {
        return "mpc_case must be 1, 2, 3 or 4";
    }
    if (c->solver != MPC_SOLVER_DENSE && c->solver != MPC_SOLVER_STRUCTURED) {
        return "solver must be dense or structured";
    }
    if (!(c->lambda >= 0.0) || !isfinite(c->lambda)) {
        return "lambda must be finite and not negative";
    }
    if (!(c->Tc > 0.0) || !isfinite(c->Tc)) {
        return "Tc must be positive";
    }
    if (!(c->T >= c->Tc) || !isfinite(c->T)) {
        return "T must be at least Tc";
    }
    const double ratio = c->T / c->Tc;
    if (fabs(ratio - round(ratio)) > 1e-9 * ratio) {
        return "T must be a multiple of Tc";
    }
    if (c->N < 1 || c->N > MPC_HORIZON_MAX) {
        return "N must be between 1 and MPC_HORIZON_MAX (200)";
    }
    for (int i = 0; i < mpc_nx(c->mpc_case); i++) {
        if (!(c->weights[i] > 0.0) || !isfinite(c->weights[i])) {
            return "state weights must be positive and finite";
        }
    }
    if (!(c->force_max > 0.0) || !isfinite(c->force_max)) {
        return "force_max must be positive";
    }
    if (!(c->friction_speed > 0.0) || !isfinite(c->friction_speed)) {
        return "friction_speed must be positive";
    }
    if (!(c->ref_seconds_max > 0.0) || !(c->ref_seconds_max / c->Tc < 1e7)) {
        return "ref_seconds_max must be positive (and below 1e7 periods)";
    }
    if (fabs(c->ref.Tc - c->Tc) > 1e-12) {
        return "ref.Tc must equal Tc (the reference is the force the loop holds over Tc)";
    }
    if (c->ref.t_max > c->ref_seconds_max) {
        return "ref.t_max must not exceed ref_seconds_max";
    }
    if (!(c->ref.force_max <= c->force_max)) {
        return "ref.force_max must not exceed force_max";
    }
    if (!(c->ref.force_ref_max > 0.0) || !(c->ref.force_ref_max <= c->ref.force_max)) {
        return "the reference's force limit must be positive and within the force limit";
    }
    return NULL;
}

static struct mpc_dims ctl_dims(const struct ctl_config *c)
{
    struct mpc_dims d;
    d.horizon = c->N;
    d.mpc_case = c->mpc_case;
    d.solver = c->solver;
    return d;
}

size_t ctl_memsize(const struct ctl_config *c)
{
    if (ctl_config_check(c)) {
        return 0;
    }
    const struct mpc_dims d = ctl_dims(c);
    const size_t m = mpc_memsize(&d);
    if (m == 0) {
        return 0;
    }
    /* Slack for aligning the caller's pointer, then the parts, each on 64 bytes. */
    return CTL_ALIGN + ctl_round(sizeof(struct ctl)) + ctl_round(ref_memsize(ctl_capacity(c))) +
           ctl_round(16 * (size_t)c->N * sizeof(double)) +
           ctl_round(4 * (size_t)c->N * sizeof(double)) + ctl_round(m);
}

const char *ctl_create(const struct ctl_config *c, const struct model_params *p, void *mem,
                       struct ctl **out)
{
    if (!out) {
        return "out must not be NULL";
    }
    *out = NULL;
    const char *bad = ctl_config_check(c);
    if (bad) {
        return bad;
    }
    bad = model_params_check(p);
    if (bad) {
        return bad;
    }
    if (!mem) {
        return "memory must not be NULL";
    }
    unsigned char *base = (unsigned char *)(((uintptr_t)mem + CTL_ALIGN - 1) &
                                            ~(uintptr_t)(CTL_ALIGN - 1));
    struct ctl *k = (struct ctl *)base;
    memset(k, 0, sizeof *k);
    unsigned char *at = base + ctl_round(sizeof(struct ctl));
    const int cap = ctl_capacity(c);
    ref_init(&k->ref, cap, at);
    at += ctl_round(ref_memsize(cap));
    k->A = (double *)at;
    at += ctl_round(16 * (size_t)c->N * sizeof(double));
    k->B = (double *)at;
    at += ctl_round(4 * (size_t)c->N * sizeof(double));
    const struct mpc_dims d = ctl_dims(c);
    if (mpc_create(&d, at, &k->mpc) != MPC_OK) {
        return "the MPC solver could not be created for these dimensions";
    }
    k->cfg = *c;
    k->model = *p;
    /* Coulomb friction is cancelled by a feedforward on the estimated cart velocity
     * (ctl_friction), so the reference and the LTV model along it are made on the plant
     * without it: a stiff smoothed sign in the Jacobian would read as fc / fc_vel of damping
     * at rest (300 N s/m for 3 N), multiply the gains and saturate the force. */
    k->fc = p->fc;
    k->fc_vel = c->friction_speed;
    k->model.fc = 0.0;
    k->nx = mpc_nx(c->mpc_case);
    k->ref.Tc = c->Tc;
    ref_set_upright(&k->ref, 0.0);
    *out = k;
    return NULL;
}

enum ref_status ctl_start_swingup(struct ctl *k, const double x[MODEL_NX], double t_now)
{
    const enum ref_status st = ref_generate(&k->cfg.ref, &k->model, x, &k->ref);
    k->t_start = t_now;
    k->x_int = 0.0;
    if (st != REF_OK) {
        /* No feasible swing-up: hold the hanging equilibrium nearest to x with the cart in
         * the middle, the one reference that is safe from anywhere below the horizontal.
         * Balancing upright from here would throw the rod round. */
        ref_set_upright(&k->ref, x[1]);
        k->ref.x_end[1] = 2.0 * M_PI * floor(x[1] / (2.0 * M_PI)) + M_PI;
        k->ref.status = st;
    }
    return st;
}

void ctl_start_balance(struct ctl *k, const double x[MODEL_NX], double t_now)
{
    ref_set_upright(&k->ref, x[1]);
    k->t_start = t_now;
    k->x_int = 0.0;
}

size_t ctl_plan_memsize(const struct ctl_config *c)
{
    if (ctl_config_check(c)) {
        return 0;
    }
    return CTL_ALIGN + ref_memsize(ctl_capacity(c));
}

const char *ctl_plan_init(const struct ctl_config *c, struct ctl_plan *p, void *mem)
{
    const char *bad = ctl_config_check(c);
    if (bad) {
        return bad;
    }
    if (!p || !mem) {
        return "plan and memory must not be NULL";
    }
    void *at = (void *)(((uintptr_t)mem + CTL_ALIGN - 1) & ~(uintptr_t)(CTL_ALIGN - 1));
    ref_init(&p->ref, ctl_capacity(c), at);
    p->ref.Tc = c->Tc;
    p->status = REF_ERR_ARGUMENT;
    return NULL;
}

enum ref_status ctl_plan_swingup(const struct ctl *k, const double x[MODEL_NX],
                                 struct ctl_plan *p)
{
    p->status = ref_generate(&k->cfg.ref, &k->model, x, &p->ref);
    return p->status;
}

void ctl_plan_adopt(struct ctl *k, struct ctl_plan *p, double t_start)
{
    /* Both buffers have the capacity of this configuration: exchanging them is safe. */
    const struct ref_trajectory spare = k->ref;
    k->ref = p->ref;
    p->ref = spare;
    p->status = REF_ERR_ARGUMENT;
    k->t_start = t_start;
    k->x_int = 0.0;
}

void ctl_set_disturbance(struct ctl *k, double bias, double friction)
{
    if (isfinite(bias)) {
        k->bias = bias;
    }
    if (isfinite(friction) && friction >= 0.0) {
        k->fc = friction;
    }
}

const struct ref_trajectory *ctl_reference(const struct ctl *k)
{
    return &k->ref;
}

/*
 * Why a feedforward and not a lumped disturbance state or the integrator alone: the friction
 * force is known in size (configured, identified, or its level estimated: est_disturbance) and
 * its sign changes with the cart's direction in one period, faster than any observer of a
 * slowly varying force follows; an integrator winds while the cart sticks and overshoots when
 * it breaks away (the stick-slip limit cycle of case 4). The sign comes from the estimated velocity, smoothed over fc_vel so that the estimate's
 * noise near rest does not chatter at +-fc; near rest the force asked for decides the
 * direction (the velocity a prediction step ahead), so a stuck cart is pushed loose by a small
 * feedback force instead of waiting until the feedback alone exceeds fc. Measured, 2 N
 * stick-slip, case 3: 0.0086 rad / 30 mm rms without, 0.0026 / 6 mm on the velocity alone,
 * 0.0012 / 4.5 mm with the step ahead (tests/daemon/test_quality.py).
 */
static double ctl_friction(const struct ctl *k, double v, double u)
{
    if (k->fc <= 0.0) {
        return 0.0;
    }
    /* The velocity one prediction step T ahead under the force asked for, as if free. */
    const double M = k->model.m0 + k->model.m1;
    return k->fc * tanh((v + k->cfg.T * u / M) / k->fc_vel);
}

enum mpc_status ctl_step(struct ctl *k, double t_now, const double xhat[MODEL_NX],
                         struct ctl_output *out)
{
    const struct ctl_config *c = &k->cfg;
    double u0;

    const int64_t t0 = os_mono_ns();
    memset(out, 0, sizeof *out);
    out->t_ref = t_now - k->t_start;
    out->n_gain = k->nx;
    ref_at(&k->ref, out->t_ref, out->x_ref, &u0);
    out->u_ff = u0;
    out->on_swingup = k->ref.len > 0 && out->t_ref < k->ref.t_end;

    for (int i = 0; i < MODEL_NX; i++) {
        out->dx[i] = xhat[i] - out->x_ref[i];
    }
    out->dx[1] = model_wrap_angle(out->dx[1]);
    if (k->nx == MPC_NX_MAX) {
        out->dx[4] = k->x_int;
    }

    const int64_t t1 = os_mono_ns();
    out->ns_reference = t1 - t0;
    ltv_build(&k->model, &k->ref, out->t_ref, c->T, c->N, k->A, k->B);
    const int64_t t2 = os_mono_ns();
    out->ns_jacobians = t2 - t1;
    struct mpc_settings s;
    s.lambda = c->lambda;
    s.T = c->T;
    s.weights = c->weights;
    out->status = mpc_solve(k->mpc, &s, k->A, k->B, out->dx, out->khat, NULL, NULL);
    if (out->status != MPC_OK) {
        /* The contract: no force from a failed solve; the supervisor decides what next. */
        out->u = 0.0;
        out->u_fb = 0.0;
        out->ns_solve = os_mono_ns() - t2;
        return out->status;
    }
    double fb = 0.0;
    for (int i = 0; i < k->nx; i++) {
        fb -= out->khat[i] * out->dx[i];
    }
    out->u_fb = fb;
    /* The disturbance is cancelled where it acts, on the cart: the force the plant feels is then
     * u0 + fb, the force the LTV model along the reference (linearised at u0) predicts with, so
     * the prediction needs no offset of its own. */
    const double uf = ctl_friction(k, xhat[2], u0 + fb) - k->bias;
    out->u_ff = u0 + uf;
    double u = u0 + uf + fb;
    if (!isfinite(u)) {
        /* Checked before the limit, which would turn an infinity into a full-scale force. */
        out->u = 0.0;
        out->status = MPC_ERR_NONFINITE;
        out->ns_solve = os_mono_ns() - t2;
        return out->status;
    }
    int saturated = 0;
    if (u > c->force_max) {
        u = c->force_max;
        saturated = 1;
    } else if (u < -c->force_max) {
        u = -c->force_max;
        saturated = 1;
    }
    out->u = u;
    /* Nor while the cart sticks (at rest against less force than the friction holds): the
     * error then stays whatever the integral does, and the wound-up integral throws the cart
     * when it breaks away: the stick-slip limit cycle of case 4. */
    const int stuck = k->fc > 0.0 && fabs(xhat[2]) < k->fc_vel && fabs(u0 + fb) < k->fc;
    if (k->nx == MPC_NX_MAX && !saturated && !stuck) {
        /* Integrate over the coming period; not while saturated, so that the integrator does
         * not wind up against the force limit. */
        k->x_int += c->Tc * out->dx[0];
    }
    out->ns_solve = os_mono_ns() - t2;
    return MPC_OK;
}
