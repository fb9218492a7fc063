#include "plausible.h"

#include <math.h>

const char *plaus_verdict_name(enum plaus_verdict v)
{
    static const char *const names[PLAUS_VERDICT_COUNT] = {
        "OK", "REPEAT", "LATE", "BAD", "UNCONFIRMED", "RESTART", "JUMP"};
    return (unsigned)v < PLAUS_VERDICT_COUNT ? names[v] : "?";
}

void plaus_config_default(struct plaus_config *c)
{
    c->confirm = 3;
    c->period_min = 1e-5;
    c->period_max = 1.0;
    c->gap_max = 0.5;
    c->late_max = 64;
    c->restart_seq_max = 1000;
    c->restart_t_max = 1.0;
}

void plaus_init(struct plaus_state *s)
{
    s->story.n = 0;
    s->other.n = 0;
}

static void story_start(struct plaus_story *st, int64_t seq, double t)
{
    st->n = 1;
    st->seq = st->first_seq = seq;
    st->t = st->first_t = t;
    st->period = 0.0;
}

/* Card time ahead by as many periods as the sequence number, to within a quarter period (and a
 * part in a thousand of the span, for a card clock that is not an exact multiple). */
static int in_step(const struct plaus_story *st, int64_t ds, double dt)
{
    return fabs(dt - (double)ds * st->period) <= 0.25 * st->period + 1e-3 * fabs(dt);
}

/* Does (seq, t) continue @p st? */
static int continues(const struct plaus_config *c, const struct plaus_story *st, int64_t seq,
                     double t)
{
    const int64_t ds = seq - st->seq;
    const double dt = t - st->t;
    if (ds < 1 || !(dt > 0.0) || dt > c->gap_max) {
        return 0;
    }
    if (st->period == 0.0) {
        const double p = dt / (double)ds;
        return p >= c->period_min && p <= c->period_max;
    }
    return in_step(st, ds, dt);
}

static void story_extend(struct plaus_story *st, int64_t seq, double t)
{
    if (st->period == 0.0) {
        st->period = (t - st->t) / (double)(seq - st->seq);
    }
    st->n++;
    st->seq = seq;
    st->t = t;
}

enum plaus_verdict plaus_check(const struct plaus_config *c, struct plaus_state *s, int64_t seq,
                               double t_card, int64_t *lost)
{
    *lost = 0;
    if (!isfinite(t_card) || t_card < 0.0 || seq < 0) {
        return PLAUS_BAD;
    }
    struct plaus_story *st = &s->story;
    if (st->n == 0) {
        story_start(st, seq, t_card);
        return PLAUS_OK;
    }
    if (seq == st->seq && t_card == st->t) {
        return PLAUS_REPEAT;
    }
    if (continues(c, st, seq, t_card)) {
        *lost = seq - st->seq - 1;
        story_extend(st, seq, t_card);
        s->other.n = 0;
        return PLAUS_OK;
    }
    const int64_t back = st->seq - seq;
    if (back >= 1 && back <= c->late_max && st->period > 0.0 && in_step(st, back, st->t - t_card)) {
        return PLAUS_LATE;
    }
    struct plaus_story *o = &s->other;
    if (o->n > 0 && seq == o->seq && t_card == o->t) {
        return PLAUS_UNCONFIRMED; /* a repeat of the held story's newest: no confirmation */
    }
    if (o->n > 0 && continues(c, o, seq, t_card)) {
        story_extend(o, seq, t_card);
    } else {
        story_start(o, seq, t_card);
    }
    if (o->n < c->confirm) {
        return PLAUS_UNCONFIRMED;
    }
    const int restart = o->first_seq <= c->restart_seq_max && o->first_t <= c->restart_t_max;
    *st = *o;
    o->n = 0;
    return restart ? PLAUS_RESTART : PLAUS_JUMP;
}
