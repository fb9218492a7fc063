/* Who sent a message, and whether it is taken: see pendulum/sender.h. */
#include "pendulum/sender.h"

const char *sender_verdict_name(enum sender_verdict v)
{
    switch (v) {
    case SENDER_OURS: return "ours";
    case SENDER_AGAIN: return "again";
    case SENDER_FORGED: return "forged";
    case SENDER_FOREIGN: return "foreign";
    case SENDER_REPLAYED: return "replayed";
    }
    return "unknown";
}

void sender_guard_init(struct sender_guard *g, const struct sender_policy *p)
{
    *g = (struct sender_guard){0};
    g->key = p->key;
    g->follow_unsigned = p->follow_unsigned;
    g->newest_again = p->newest_again;
    /* With a key, counters must advance, and nothing sent before this start (a recording of an
     * earlier run) is followed: checks that mean something only of signed messages. */
    cmdr_follow_init(&g->follow, p->fixed_id, p->quiet_s, p->key->on);
    if (p->key->on) {
        cmdr_follow_window(&g->follow, p->self_start_us, p->window_s);
    }
}

enum sender_verdict sender_check(struct sender_guard *g, const void *buf, size_t len,
                                 const struct sender_stamp *st, int64_t now_ns)
{
    if (!auth_verify(g->key, buf, len)) {
        g->forged++;
        return SENDER_FORGED;
    }
    if (!g->key->on && !g->follow_unsigned) {
        return SENDER_OURS;
    }
    const struct cmdr_follow *f = &g->follow;
    if (g->newest_again && f->have && st->source_id == f->id &&
        st->source_start == f->start && st->seq == f->last_seq) {
        return SENDER_AGAIN;
    }
    switch (cmdr_follow_check_sent(&g->follow, st->source_id, st->source_start, st->seq,
                                   st->utime, now_ns)) {
    case CMDR_OURS:
        return SENDER_OURS;
    case CMDR_FOREIGN:
        return SENDER_FOREIGN;
    case CMDR_REPLAYED:
        break;
    }
    return SENDER_REPLAYED;
}
