#include "phase.h"

#include <math.h>

void phase_init(struct phase_lock *p)
{
    *p = (struct phase_lock){.seq = -1};
}

/* One sample's arrival into the phase lock: a prediction error within half a card period is
 * filtered into the phase and the period; a run of misses or a gap starts the lock again. */
void phase_sample(struct phase_lock *p, int64_t seq, double t_card, int64_t arrival)
{
    const int64_t k = seq - p->seq;
    if (p->seq < 0 || k <= 0 || k > PHASE_GAP_MAX) {
        p->period = 0.0;
        goto anchor;
    }
    if (p->period <= 0.0) {
        /* The card's own clock gives the first period; the arrivals refine it. */
        const double dt = (t_card - p->t_card) / (double)k;
        p->period = dt > 0.0 && dt < 1.0 ? dt * 1e9 : 0.0;
        goto anchor;
    }
    const double pred = p->at + (double)k * p->period;
    const double err = (double)arrival - pred;
    if (fabs(err) > 0.5 * p->period) {
        /* A late datagram (or the card has moved): the prediction goes on; only a run of
         * misses starts again. */
        if (++p->misses > PHASE_MISSES_MAX) {
            p->period = 0.0;
            goto anchor;
        }
        p->at = pred;
    } else {
        p->misses = 0;
        p->at = pred + PHASE_KP * err;
        p->period += PHASE_KI * err / (double)k;
        p->fits += p->fits < PHASE_FITS_MIN;
    }
    p->seq = seq;
    p->t_card = t_card;
    return;
anchor:
    p->seq = seq;
    p->at = (double)arrival;
    p->t_card = t_card;
    p->fits = 0;
    p->misses = 0;
}

int phase_locked(const struct phase_lock *p)
{
    return p->period > 0.0 && p->fits >= PHASE_FITS_MIN;
}

int64_t phase_grid(const struct phase_lock *p, int64_t next, double offset_ns)
{
    const double P = p->period;
    double d = fmod((double)next - (p->at + offset_ns), P);
    if (d > 0.5 * P) {
        d -= P;
    } else if (d <= -0.5 * P) {
        d += P;
    }
    return next - (int64_t)llround(d);
}
