#include "pendulum/commander.h"

#include <errno.h>
#include <stdio.h>
#include <sys/random.h>

int cmdr_new_id(int64_t *id)
{
    uint64_t v = 0;
    while (v == 0) {
        ssize_t n = getrandom(&v, sizeof v, 0);
        if (n < 0 && errno == EINTR) {
            continue;
        }
        if (n != (ssize_t)sizeof v) {
            return -1;
        }
    }
    *id = (int64_t)v;
    return 0;
}

int cmdr_parse_id(const char *s, int64_t *id)
{
    if (s[0] == '0' && (s[1] == 'x' || s[1] == 'X')) {
        s += 2;
    }
    uint64_t v = 0;
    int n = 0;
    for (; *s; s++, n++) {
        const char c = *s;
        int d;
        if (c >= '0' && c <= '9') {
            d = c - '0';
        } else if (c >= 'a' && c <= 'f') {
            d = c - 'a' + 10;
        } else if (c >= 'A' && c <= 'F') {
            d = c - 'A' + 10;
        } else {
            return -1;
        }
        if (n >= 16) {
            return -1;
        }
        v = v << 4 | (uint64_t)d;
    }
    if (n == 0 || v == 0) {
        return -1;
    }
    *id = (int64_t)v;
    return 0;
}

const char *cmdr_format_id(int64_t id, char *buf)
{
    snprintf(buf, 17, "%016llx", (unsigned long long)(uint64_t)id);
    return buf;
}

int cmdr_precedes(int64_t a_start, int64_t a_id, int64_t b_start, int64_t b_id)
{
    if (a_id == 0) {
        return 0;
    }
    if (b_id == 0) {
        return 1;
    }
    if (a_start != b_start) {
        return a_start < b_start;
    }
    return (uint64_t)a_id < (uint64_t)b_id;
}

const char *cmdr_verdict_name(enum cmdr_verdict v)
{
    switch (v) {
    case CMDR_OURS: return "ours";
    case CMDR_FOREIGN: return "foreign";
    case CMDR_REPLAYED: return "replayed";
    }
    return "unknown";
}

void cmdr_follow_init(struct cmdr_follow *f, int64_t fixed_id, double quiet_s, int replay_check)
{
    *f = (struct cmdr_follow){0};
    f->fixed_id = fixed_id;
    f->quiet_ns = (int64_t)(quiet_s * 1e9);
    f->replay_check = replay_check;
}

void cmdr_follow_window(struct cmdr_follow *f, int64_t self_start_us, double window_s)
{
    f->self_start_us = self_start_us;
    f->window_us = window_s > 0 ? (int64_t)(window_s * 1e6) : 0;
}

static void take_up(struct cmdr_follow *f, int64_t id, int64_t start, int64_t seq, int64_t now)
{
    if (f->have && (id != f->id || start != f->start)) {
        f->switches++;
    }
    f->have = 1;
    f->id = id;
    f->start = start;
    f->last_seq = seq;
    f->last_ns = now;
}

static enum cmdr_verdict foreign(struct cmdr_follow *f, int64_t id)
{
    f->foreign++;
    f->foreign_id = id;
    return CMDR_FOREIGN;
}

enum cmdr_verdict cmdr_follow_check(struct cmdr_follow *f, int64_t id, int64_t start,
                                    int64_t seq, int64_t now_ns)
{
    const int same = f->have && id == f->id && start == f->start;
    if (same) {
        if (f->replay_check && seq <= f->last_seq) {
            f->replayed++;
            return CMDR_REPLAYED;
        }
        f->last_seq = seq;
        f->last_ns = now_ns;
        return CMDR_OURS;
    }
    if (f->fixed_id != 0 && id != f->fixed_id) {
        return foreign(f, id);
    }
    /* The followed source is still heard: whoever else speaks is not the commander. */
    if (f->have && now_ns - f->last_ns <= f->quiet_ns) {
        return foreign(f, id);
    }
    /* An old recording played back after a quiet bus started before what it would replace. */
    if (f->replay_check && f->have && start < f->start) {
        f->replayed++;
        return CMDR_REPLAYED;
    }
    take_up(f, id, start, seq, now_ns);
    return CMDR_OURS;
}

enum cmdr_verdict cmdr_follow_check_sent(struct cmdr_follow *f, int64_t id, int64_t start,
                                         int64_t seq, int64_t utime_us, int64_t now_ns)
{
    /* Sent before this receiver started: a recording, whoever's it is. It changes nothing,
     * not even when the followed source was last heard. */
    if (f->window_us > 0 && utime_us < f->self_start_us - f->window_us) {
        f->stale++;
        return CMDR_REPLAYED;
    }
    return cmdr_follow_check(f, id, start, seq, now_ns);
}

const char *cmdr_role_name(enum cmdr_role r)
{
    switch (r) {
    case CMDR_ALONE: return "alone";
    case CMDR_LEADS: return "leads";
    case CMDR_YIELDS: return "yields";
    }
    return "unknown";
}

void cmdr_rivals_init(struct cmdr_rivals *r, int64_t self_id, int64_t self_start,
                      double timeout_s)
{
    *r = (struct cmdr_rivals){0};
    r->self_id = self_id;
    r->self_start = self_start;
    r->timeout_ns = (int64_t)(timeout_s * 1e9);
}

static int fresh(const struct cmdr_rivals *r, int64_t ns, int64_t now_ns)
{
    return now_ns - ns <= r->timeout_ns;
}

static void name_other(struct cmdr_rivals *r, int64_t id, int64_t start, int64_t ns)
{
    r->other_id = id;
    r->other_start = start;
    r->other_ns = ns;
}

int cmdr_rivals_heard(struct cmdr_rivals *r, int64_t id, int64_t start, int64_t now_ns)
{
    if (id == r->self_id && start == r->self_start) {
        return 0;
    }
    r->foreign++;
    const int stale = !r->heard || !fresh(r, r->other_ns, now_ns);
    const int same = r->heard && id == r->other_id && start == r->other_start;
    r->heard = 1;
    r->last_ns = now_ns;
    if (cmdr_precedes(start, id, r->self_start, r->self_id)) {
        r->heard_ahead = 1;
        r->ahead_id = id;
        r->ahead_start = start;
        r->ahead_ns = now_ns;
    }
    if (stale || same || cmdr_precedes(start, id, r->other_start, r->other_id)) {
        name_other(r, id, start, now_ns);
    }
    /* While one that commands before us is heard, the one named is such a one (the first
     * commander named may have gone quiet while a later one of them still speaks). */
    if (r->heard_ahead && fresh(r, r->ahead_ns, now_ns) &&
        !cmdr_precedes(r->other_start, r->other_id, r->self_start, r->self_id)) {
        name_other(r, r->ahead_id, r->ahead_start, r->ahead_ns);
    }
    return 1;
}

enum cmdr_role cmdr_rivals_role(const struct cmdr_rivals *r, int64_t now_ns)
{
    if (r->heard_ahead && fresh(r, r->ahead_ns, now_ns)) {
        return CMDR_YIELDS;
    }
    return r->heard && fresh(r, r->last_ns, now_ns) ? CMDR_LEADS : CMDR_ALONE;
}
