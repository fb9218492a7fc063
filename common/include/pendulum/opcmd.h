/*
 * Who may give an operator command (operator_cmd_t on PENDULUM_OPERATOR): the one check the
 * daemon and the CAN bridge make of each, so that both obey the same commands.
 *
 * Without a key (auth.key_file empty) every command counts, as on a loopback bus. With one, a
 * command counts only when its MAC verifies (auth.h), its utime is within the replay window of
 * the receiver's own clock, and its (source, counter) was not seen before: operators come and go
 * (each tools/ctl run is a source of its own), so the last OPCMD_SOURCES sources are remembered,
 * and a copy of a command is refused whether it is played again at once or later. The hosts'
 * clocks must agree within the window (chrony).
 *
 * Pure: the caller decodes the message and passes its raw bytes and fields, and the clock.
 */
#ifndef PENDULUM_OPCMD_H
#define PENDULUM_OPCMD_H

#include <stddef.h>
#include <stdint.h>

#include "pendulum/auth.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OPCMD_SOURCES 16

enum opcmd_verdict {
    OPCMD_OK = 0,       /* obey it */
    OPCMD_FORGED,       /* its MAC does not verify */
    OPCMD_REPLAYED,     /* a copy: its counter did not advance for its source, or its utime is
                           outside the window */
};

struct opcmd_guard {
    const struct auth_key *key;   /* not owned; off: every command is OPCMD_OK */
    int64_t window_us;
    struct {
        int64_t id, start, seq;
    } seen[OPCMD_SOURCES];
    int nseen, next;
    int64_t forged, replayed;     /* refused, by reason */
};

/** @p key may be off; @p window_s > 0. */
void opcmd_guard_init(struct opcmd_guard *g, const struct auth_key *key, double window_s);

/** One command: its encoded bytes (MAC last) and its fields; @p now_us the receiver's wall
 *  clock. Counts what it refuses. */
enum opcmd_verdict opcmd_check(struct opcmd_guard *g, const uint8_t *buf, size_t len,
                               int64_t source_id, int64_t source_start, int64_t seq,
                               int64_t utime, int64_t now_us);

const char *opcmd_verdict_name(enum opcmd_verdict v);

#ifdef __cplusplus
}
#endif

#endif
