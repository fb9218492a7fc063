/*
 * Who sent a message that moves the cart or changes what a program believes, and whether it is
 * to be taken: the one receive path behind the programs' handlers of force_cmd_t (the simulator,
 * the CAN bridge), q8_sample_t (the daemon's loop) and drive_status_t (the daemon's status side).
 *
 * The handler decodes the message with its generated decoder (a failure is its own count, in
 * its own words), then asks sender_check, which in this order
 *   1. authenticates the datagram as it came (auth.h: with a key, its MAC; off, anything passes),
 *   2. follows one source (commander.h): the configured one, or the first heard after a quiet
 *      bus; with a key, its counter must advance and nothing sent before this receiver started
 *      (minus the replay window) is taken,
 * and counts what it refuses: forged here, foreign, replayed and stale in the follower.
 * What differs between the receivers is said once, in their struct sender_policy.
 *
 * Pure (HMAC and counters); allocates nothing: it may run in the 200 Hz loop.
 */
#ifndef PENDULUM_SENDER_H
#define PENDULUM_SENDER_H

#include <stddef.h>
#include <stdint.h>

#include "pendulum/auth.h"
#include "pendulum/commander.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The fields of every signed type that say who sent it, when, and its counter. */
struct sender_stamp {
    int64_t utime;          /* the sender's wall clock, us since the epoch */
    int64_t seq;
    int64_t source_id, source_start;
};

/** The stamp of a decoded message @p m of any signed type (force_cmd_t, q8_sample_t, ...). */
#define SENDER_STAMP(m) \
    ((struct sender_stamp){(m).utime, (m).seq, (m).source_id, (m).source_start})

/* What a receiver takes, decided at its start. */
struct sender_policy {
    const struct auth_key *key; /* not owned, outlives the guard; may be off */
    int64_t fixed_id;           /* follow only this source; 0: the first heard after a quiet bus */
    double quiet_s;             /* the source followed unheard this long: the next is taken up */
    double window_s;            /* with a key: sent before self_start_us - window_s is a
                                   recording, refused (0: no such check) */
    int64_t self_start_us;      /* this receiver's start, us of CLOCK_REALTIME */
    int follow_unsigned;        /* without a key, follow one source too; 0: without a key every
                                   message is taken (the daemon's card: one card, and its
                                   restart is the plausibility check's to judge) */
    int newest_again;           /* the source's newest message once more is SENDER_AGAIN, not a
                                   replay (lockstep re-sends the sample it waits on) */
};

enum sender_verdict {
    SENDER_OURS = 0,        /* from the source followed (perhaps just taken up): take it */
    SENDER_AGAIN,           /* newest_again: the message last taken, once more */
    SENDER_FORGED,          /* with a key: its MAC does not verify */
    SENDER_FOREIGN,         /* another source while the one followed is heard */
    SENDER_REPLAYED,        /* with a key: its counter did not advance, its source started
                               before the one followed, or it was sent before this receiver
                               started (commander.h, cmdr_follow_check_sent) */
};

const char *sender_verdict_name(enum sender_verdict v);

struct sender_guard {
    const struct auth_key *key;
    int follow_unsigned, newest_again;
    struct cmdr_follow follow;  /* the source followed (id, start) and the others' counts
                                   (foreign, foreign_id, replayed, stale, switches) */
    int64_t forged;             /* messages whose MAC did not verify */
};

void sender_guard_init(struct sender_guard *g, const struct sender_policy *p);

/**
 * One decoded message: @p buf, @p len its datagram as it came (the MAC is its last 32 bytes),
 * @p st its stamp, @p now_ns the receiver's CLOCK_MONOTONIC. Counts what it refuses.
 */
enum sender_verdict sender_check(struct sender_guard *g, const void *buf, size_t len,
                                 const struct sender_stamp *st, int64_t now_ns);

#ifdef __cplusplus
}
#endif

#endif
