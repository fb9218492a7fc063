#include "judge.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

double judge_wrap(double a)
{
    /* numpy's floor remainder (npy_divmod): fmod, moved into the divisor's sign. */
    const double two_pi = 2.0 * M_PI;
    double m = fmod(a + M_PI, two_pi);
    if (m != 0.0) {
        if (m < 0.0) {
            m += two_pi;
        }
    } else {
        m = 0.0;
    }
    return m - M_PI;
}

size_t judge_window(const struct judge_config *c, double interval)
{
    /* Every sample of the last `last` seconds, with one to spare for rounding at each end. */
    return (size_t)floor(c->last / interval) + 2;
}

int judge_init(struct judge *j, const struct judge_config *c, double interval)
{
    memset(j, 0, sizeof *j);
    j->cfg = *c;
    j->cap = judge_window(c, interval);
    j->ring = calloc(j->cap, sizeof *j->ring);
    if (!j->ring) {
        return -1;
    }
    j->first_up = NAN;
    j->inside_since = NAN;
    return 0;
}

void judge_add(struct judge *j, double t, const double x[4], double force, int at_endstop)
{
    const double angle = judge_wrap(x[1]);
    if (j->n == 0) {
        j->t0 = t;
    }
    j->n++;
    j->t_end = t;
    if (fabs(angle) < j->cfg.up_band) {
        if (isnan(j->first_up)) {
            j->first_up = t - j->t0;
        }
        if (isnan(j->inside_since)) {
            j->inside_since = t - j->t0;
        }
    } else {
        j->inside_since = NAN;
    }
    j->max_abs_cart = fmax(j->max_abs_cart, fabs(x[0]));
    j->max_abs_force = fmax(j->max_abs_force, fabs(force));
    j->endstop_samples += at_endstop != 0;

    struct judge_entry *e = &j->ring[(j->head + j->len) % j->cap];
    if (j->len == j->cap) {
        j->head = (j->head + 1) % j->cap;
    } else {
        j->len++;
    }
    e->t = t;
    e->angle = angle;
    e->cart = x[0];
    e->force = force;
}

void judge_report(const struct judge *j, struct judge_figures *r)
{
    memset(r, 0, sizeof *r);
    r->samples = j->n;
    r->endstop_samples = j->endstop_samples;
    if (j->n == 0) {
        r->t_end = r->swingup_time = r->up_time = NAN;
        r->rms_angle_last = r->max_angle_last = r->rms_cart_last = r->rms_force_last = NAN;
        r->max_abs_cart = r->max_abs_force = NAN;
        return;
    }
    r->t_end = j->t_end;
    r->swingup_time = j->first_up;
    r->up_time = j->inside_since;
    r->max_abs_cart = j->max_abs_cart;
    r->max_abs_force = j->max_abs_force;
    /* The window as a recorder takes it: every sample with t >= t_end - last. */
    const double from = j->t_end - j->cfg.last;
    double sa = 0.0, sc = 0.0, sf = 0.0, max_angle = 0.0;
    size_t n = 0;
    for (size_t i = j->len; i-- > 0;) {
        const struct judge_entry *e = &j->ring[(j->head + i) % j->cap];
        if (!(e->t >= from)) {
            break;
        }
        sa += e->angle * e->angle;
        sc += e->cart * e->cart;
        sf += e->force * e->force;
        max_angle = fmax(max_angle, fabs(e->angle));
        n++;
    }
    r->rms_angle_last = sqrt(sa / (double)n);
    r->rms_cart_last = sqrt(sc / (double)n);
    r->rms_force_last = sqrt(sf / (double)n);
    r->max_angle_last = max_angle;
    r->upright_at_end = max_angle < j->cfg.end_band;
}

void judge_finalise(struct judge *j)
{
    free(j->ring);
    j->ring = NULL;
}
