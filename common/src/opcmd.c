/* Who may give an operator command: see pendulum/opcmd.h. */
#include "pendulum/opcmd.h"

#include <string.h>

void opcmd_guard_init(struct opcmd_guard *g, const struct auth_key *key, double window_s)
{
    memset(g, 0, sizeof *g);
    g->key = key;
    g->window_us = (int64_t)(window_s * 1e6);
}

const char *opcmd_verdict_name(enum opcmd_verdict v)
{
    switch (v) {
    case OPCMD_OK: return "ok";
    case OPCMD_FORGED: return "forged";
    case OPCMD_REPLAYED: return "replayed";
    }
    return "unknown";
}

enum opcmd_verdict opcmd_check(struct opcmd_guard *g, const uint8_t *buf, size_t len,
                               int64_t source_id, int64_t source_start, int64_t seq,
                               int64_t utime, int64_t now_us)
{
    if (!g->key || !g->key->on) {
        return OPCMD_OK;
    }
    if (!auth_verify(g->key, buf, len)) {
        g->forged++;
        return OPCMD_FORGED;
    }
    const int64_t age = now_us - utime;
    if (age > g->window_us || age < -g->window_us) {
        g->replayed++;
        return OPCMD_REPLAYED;
    }
    for (int i = 0; i < g->nseen; i++) {
        if (g->seen[i].id == source_id && g->seen[i].start == source_start) {
            if (seq <= g->seen[i].seq) {
                g->replayed++;
                return OPCMD_REPLAYED;
            }
            g->seen[i].seq = seq;
            return OPCMD_OK;
        }
    }
    /* A source not among the last ones: its command is fresh (within the window) and signed.
     * A source forgotten and replayed inside the window would pass: the table holds more
     * sources than operators send commands in a window. */
    g->seen[g->next].id = source_id;
    g->seen[g->next].start = source_start;
    g->seen[g->next].seq = seq;
    g->next = (g->next + 1) % OPCMD_SOURCES;
    if (g->nseen < OPCMD_SOURCES) {
        g->nseen++;
    }
    return OPCMD_OK;
}
