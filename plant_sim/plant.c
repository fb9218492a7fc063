#include "plant.h"

#include <math.h>
#include <string.h>

/* ---- generator ---- */

void rng_seed(struct rng *r, uint64_t seed, uint64_t stream)
{
    /* Streams far apart in splitmix64's sequence: one seed, independent scenarios. */
    r->s = seed * 0x9E3779B97F4A7C15ull + stream * 0xD1B54A32D192ED03ull + 1;
}

uint64_t rng_next(struct rng *r)
{
    uint64_t z = (r->s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

double rng_uniform(struct rng *r)
{
    return (double)(rng_next(r) >> 11) * 0x1.0p-53;
}

double rng_normal(struct rng *r)
{
    /* 1 - u keeps the logarithm finite. */
    const double u1 = 1.0 - rng_uniform(r);
    const double u2 = rng_uniform(r);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

/* ---- plant ---- */

void plant_init(struct plant *pl, const struct sim_config *cfg)
{
    memset(pl, 0, sizeof *pl);
    pl->cfg = cfg;
    pl->p = cfg->plant;
    pl->fc = cfg->plant.fc;
    if (cfg->coulomb == SIM_COULOMB_STICK) {
        /* The plant's own stick-slip friction replaces the model's smoothed one. */
        pl->p.fc = 0.0;
    }
    memcpy(pl->x, cfg->x0, sizeof pl->x);
    pl->stop = cfg->track_half + cfg->track_margin;
    /* The card counts from where the cart stands and the rod hangs when it is powered on. A
     * start away from hanging is then a rod moved there after power-on: its zero is the hanging
     * position nearest the start, so the controller's q2 = pi + counts 2 pi / cpr holds. */
    pl->zero[0] = cfg->x0[0];
    if (cfg->pend_zero == SIM_PEND_ZERO_HANGING) {
        pl->zero[1] = M_PI * (2.0 * nearbyint((cfg->x0[1] - M_PI) / (2.0 * M_PI)) + 1.0);
    } else {
        pl->zero[1] = cfg->x0[1];
    }
    rng_seed(&pl->rng_noise, (uint64_t)cfg->seed, 1);
    rng_seed(&pl->rng_loss, (uint64_t)cfg->seed, 2);
    rng_seed(&pl->rng_delay, (uint64_t)cfg->seed, 3);
}

int plant_command(struct plant *pl, double force, int enable)
{
    int dac_sat = 0;
    int amp_sat = 0;
    const double requested = enable ? force : 0.0;

    pl->force_cmd = force;
    pl->force = q8_force_path(&pl->cfg->q8, requested, &dac_sat, &amp_sat);
    pl->dac_saturated = dac_sat;
    pl->count.dac_saturated += dac_sat;
    pl->count.amp_saturated += amp_sat;
    return dac_sat || amp_sat;
}

void plant_drive_force(struct plant *pl, double force)
{
    pl->force_cmd = force;
    pl->force = force;
    pl->dac_saturated = 0;
}

/* Times are compared half a step early so that a scripted time on the step grid is hit exactly
 * once whatever the rounding of t. */
static int time_reached(const struct plant *pl, double t_event)
{
    return pl->t + 0.5 * pl->cfg->step >= t_event;
}

double plant_push(const struct plant *pl, double t)
{
    const struct sim_config *c = pl->cfg;
    const double ts = t + 0.5 * c->step;
    if (c->push_force != 0.0 && ts >= c->push_time && ts < c->push_time + c->push_duration) {
        return c->push_force;
    }
    return 0.0;
}

/* A point mass on the rod: new total mass, centre of gravity and inertia about it. */
static void add_tip_mass(struct model_params *p, double mass, double dist)
{
    const double m = p->m1 + mass;
    const double ls = (p->m1 * p->ls + mass * dist) / m;
    const double a = p->ls - ls;
    const double b = dist - ls;
    p->theta = p->theta + p->m1 * a * a + mass * b * b;
    p->m1 = m;
    p->ls = ls;
}

static void apply_change(struct plant *pl)
{
    const struct sim_config *c = pl->cfg;
    if (pl->changed || (c->change_m0_add == 0.0 && c->change_tip_mass == 0.0) ||
        !time_reached(pl, c->change_time)) {
        return;
    }
    /* The mass appears moving with the body it joins: velocities are kept. */
    pl->p.m0 += c->change_m0_add;
    if (c->change_tip_mass > 0.0) {
        add_tip_mass(&pl->p, c->change_tip_mass, c->change_tip_distance);
    }
    pl->changed = 1;
}

/* The rod alone while the cart is held at a stop: J q2dd = m1 ls g sin q2 - c q2dot. */
static void rod_f(const struct model_params *p, const double y[2], double yd[2])
{
    yd[0] = y[1];
    yd[1] = (p->m1 * p->ls * p->g * sin(y[0]) - p->c * y[1]) / model_pivot_inertia(p);
}

static void rod_rk4(const struct model_params *p, double x[4], double h)
{
    double y[2] = {x[1], x[3]};
    double k1[2], k2[2], k3[2], k4[2], yt[2];
    rod_f(p, y, k1);
    for (int i = 0; i < 2; i++) {
        yt[i] = y[i] + 0.5 * h * k1[i];
    }
    rod_f(p, yt, k2);
    for (int i = 0; i < 2; i++) {
        yt[i] = y[i] + 0.5 * h * k2[i];
    }
    rod_f(p, yt, k3);
    for (int i = 0; i < 2; i++) {
        yt[i] = y[i] + h * k3[i];
    }
    rod_f(p, yt, k4);
    x[1] = y[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
    x[3] = y[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
    x[2] = 0.0;
}

/*
 * An inelastic stop is an impulse on the cart coordinate only, so the rod's generalised
 * momentum p2 = m1 ls cos(q2) q1dot + J q2dot is the same before and after: stopping the cart
 * hands its share of that momentum to the rod, which swings on.
 */
static void impact(struct plant *pl, int side)
{
    const double mlc = pl->p.m1 * pl->p.ls * cos(pl->x[1]);
    const double J = model_pivot_inertia(&pl->p);
    pl->x[0] = side * pl->stop;
    if (side * pl->x[2] > 0.0) {
        pl->x[3] += mlc / J * pl->x[2];
    }
    pl->x[2] = 0.0;
    pl->contact = side;
    pl->hit = 1;
    pl->count.endstop_hits++;
}

/* The friction force that holds the cart still now, N: from the cart row of eq. 30 with
 * q1ddot = 0 and the rod swinging about a fixed pivot. */
static double holding_friction(const struct plant *pl, double u)
{
    const struct model_params *p = &pl->p;
    const double ml = p->m1 * p->ls;
    double y[2] = {pl->x[1], pl->x[3]};
    double yd[2];
    rod_f(p, y, yd);
    return ml * cos(pl->x[1]) * yd[1] - u - ml * sin(pl->x[1]) * pl->x[3] * pl->x[3];
}

/* The sign of the cart's acceleration at rest without Coulomb friction. */
static int slip_direction(const struct plant *pl, double u)
{
    double xd[4];
    const double xs[4] = {pl->x[0], pl->x[1], 0.0, pl->x[3]};
    model_f(&pl->p, xs, u, xd);
    return (xd[2] > 0.0) - (xd[2] < 0.0);
}

void plant_step(struct plant *pl)
{
    const double h = pl->cfg->step;
    const double fc = pl->cfg->coulomb == SIM_COULOMB_STICK ? pl->fc : 0.0;

    apply_change(pl);
    const double u = pl->force + pl->cfg->bias + plant_push(pl, pl->t);
    pl->hit = 0;

    if (pl->contact != 0) {
        /* Still pressed into the stop? Then the stop's reaction keeps the cart there. */
        if (pl->contact * slip_direction(pl, u) >= 0) {
            rod_rk4(&pl->p, pl->x, h);
            goto done;
        }
        pl->contact = 0;
    }
    int dir = (pl->x[2] > 0.0) - (pl->x[2] < 0.0);
    if (fc > 0.0 && dir == 0) {
        /* Stiction: at rest the cart stays until the force needed to hold it exceeds fc. */
        if (fabs(holding_friction(pl, u)) <= fc) {
            pl->sticking = 1;
            rod_rk4(&pl->p, pl->x, h);
            goto done;
        }
        dir = slip_direction(pl, u);
    }
    pl->sticking = 0;
    model_rk4_step(&pl->p, pl->x, u - fc * dir, h);
    if (fc > 0.0 && dir != 0 && pl->x[2] * dir < 0.0) {
        /* Friction stops the cart, it does not push it back: the velocity ends at zero. */
        pl->x[2] = 0.0;
    }
    if (pl->x[0] > pl->stop) {
        impact(pl, +1);
    } else if (pl->x[0] < -pl->stop) {
        impact(pl, -1);
    }
done:
    pl->steps++;
    /* From the step count, not by accumulation, so that long runs keep an exact time grid. */
    pl->t = (double)pl->steps * h;
}

static int glitch_active(const struct plant *pl)
{
    const struct sim_config *c = pl->cfg;
    return c->glitch_mode != SIM_GLITCH_NONE && time_reached(pl, c->glitch_start) &&
           !time_reached(pl, c->glitch_start + c->glitch_duration);
}

static int burst_active(const struct plant *pl)
{
    const struct sim_config *c = pl->cfg;
    return c->loss_burst_duration > 0.0 && time_reached(pl, c->loss_burst_start) &&
           !time_reached(pl, c->loss_burst_start + c->loss_burst_duration);
}

void plant_read(struct plant *pl, struct plant_reading *r)
{
    const struct sim_config *c = pl->cfg;
    const double res[2] = {q8_cart_resolution(&c->q8), q8_pend_resolution(&c->q8)};
    const double sd[2] = {c->noise_cart, c->noise_pend};
    int64_t n[2];

    for (int i = 0; i < 2; i++) {
        double d = pl->x[i] - pl->zero[i];
        if (sd[i] > 0.0) {
            d += sd[i] * rng_normal(&pl->rng_noise);
        }
        n[i] = q8_quantise(d, res[i], c->enc_phase);
    }
    if (glitch_active(pl)) {
        for (int i = 0; i < 2; i++) {
            const int hit = c->glitch_channel == SIM_CH_BOTH || c->glitch_channel == i;
            if (!hit) {
                continue;
            }
            if (c->glitch_mode == SIM_GLITCH_JUMP) {
                n[i] += c->glitch_jump;
            } else {
                if (!pl->stuck_valid) {
                    pl->stuck[i] = q8_wrap_counts(c->q8.counter_bits, n[i]);
                }
                n[i] = pl->stuck[i];
            }
        }
        pl->stuck_valid = 1;
    } else {
        pl->stuck_valid = 0;
    }
    r->t = pl->t;
    r->enc[0] = q8_wrap_counts(c->q8.counter_bits, n[0]);
    r->enc[1] = q8_wrap_counts(c->q8.counter_bits, n[1]);
    r->flags = pl->dac_saturated ? PLANT_Q8_DAC_SATURATED : 0;
}

int plant_sample_lost(struct plant *pl)
{
    const struct sim_config *c = pl->cfg;
    int lost = burst_active(pl);
    if (c->loss_percent > 0.0) {
        /* Drawn for every sample, burst or not, so that a burst does not shift later losses. */
        lost |= rng_uniform(&pl->rng_loss) * 100.0 < c->loss_percent;
    }
    return lost;
}

double plant_sample_delay(struct plant *pl)
{
    const struct sim_config *c = pl->cfg;
    double d = c->delay_mean;
    if (c->delay_jitter > 0.0) {
        d += c->delay_jitter * (2.0 * rng_uniform(&pl->rng_delay) - 1.0);
    }
    return d > 0.0 ? d : 0.0;
}

int32_t plant_flags(const struct plant *pl)
{
    int32_t f = 0;
    if (pl->contact < 0) {
        f |= PLANT_FLAG_ENDSTOP_LEFT;
    } else if (pl->contact > 0) {
        f |= PLANT_FLAG_ENDSTOP_RIGHT;
    }
    const struct sim_config *c = pl->cfg;
    const int change_due = (c->change_m0_add != 0.0 || c->change_tip_mass != 0.0) &&
                           time_reached(pl, c->change_time);
    if (glitch_active(pl) || burst_active(pl) || pl->changed || change_due) {
        f |= PLANT_FLAG_FAULT;
    }
    if (plant_push(pl, pl->t) != 0.0) {
        f |= PLANT_FLAG_PUSH;
    }
    return f;
}

double plant_total_energy(const struct model_params *p, const double x[4])
{
    const double M = p->m0 + p->m1;
    const double mlc = p->m1 * p->ls * cos(x[1]);
    const double J = model_pivot_inertia(p);
    const double T = 0.5 * M * x[2] * x[2] + mlc * x[2] * x[3] + 0.5 * J * x[3] * x[3];
    return T + p->m1 * p->g * p->ls * cos(x[1]);
}
