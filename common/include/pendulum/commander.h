/*
 * One commander (README.md, "One commander"): who sent a force command or a sample, which
 * source a receiver follows, and which of two controllers on one bus commands.
 *
 * Every sender of force_cmd_t and q8_sample_t chooses a random source id at its start
 * (cmdr_new_id) and stamps each message with it, its start time (us since the Unix epoch) and
 * a counter of its own (the message's seq). Without authentication (auth.h) this identifies
 * honest senders only: a forger can copy any source's id.
 *
 * Pure except cmdr_new_id (getrandom): times are the caller's CLOCK_MONOTONIC in ns.
 */
#ifndef PENDULUM_COMMANDER_H
#define PENDULUM_COMMANDER_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** A fresh random source id from getrandom, never 0. @return 0, or -1 with errno set. */
int cmdr_new_id(int64_t *id);

/** Parses 1 to 16 hex digits (an optional 0x first) into a non-zero id. @return 0 or -1. */
int cmdr_parse_id(const char *s, int64_t *id);

/** The id as 16 hex digits into @p buf (at least 17 bytes). @return buf. */
const char *cmdr_format_id(int64_t id, char *buf);

/**
 * 1 when source a commands before source b: the earlier start, at equal starts the smaller id
 * (as unsigned). An id of 0 is a sender that does not say who it is (an older tool): it never
 * takes precedence.
 */
int cmdr_precedes(int64_t a_start, int64_t a_id, int64_t b_start, int64_t b_id);

/** What a receiver makes of one message (cmdr_follow_check). */
enum cmdr_verdict {
    CMDR_OURS = 0,      /* from the source followed (perhaps just taken up): apply it */
    CMDR_FOREIGN,       /* from another source while the followed one is heard: ignore */
    CMDR_REPLAYED,      /* replay check on: its counter did not advance, or its source started
                           before the one followed; or, with a window (cmdr_follow_window), it
                           was sent before this receiver started: ignore */
};

const char *cmdr_verdict_name(enum cmdr_verdict v);

/**
 * A receiver's view of its commander (the simulator, the CAN bridge) or of its card (the
 * daemon, for samples): it follows the first source heard after the bus was quiet for
 * quiet_ns (or only fixed_id, when that is not 0), and counts the messages of every other.
 * With replay_check (authentication on) the followed source's counter must increase, and a
 * new source is taken up only if it started no earlier than the one followed before.
 *
 * Across restarts: the counter and the source's start catch a recording replayed while this
 * receiver still runs, but a receiver just started knows no source yet, and would take up a
 * recording made before its start as the first source after a quiet bus. With a window
 * (cmdr_follow_window; off after cmdr_follow_init) a message whose utime, the sender's wall
 * clock, is older than this receiver's own start minus the window is refused before anything
 * else (counted in stale), so that nothing sent before a restart of either side is followed
 * after it. This compares two hosts' clocks: they must be synchronised to well within the
 * window (NTP or PTP on both).
 */
struct cmdr_follow {
    int64_t fixed_id;          /* 0: the first after a quiet bus */
    int64_t quiet_ns;
    int replay_check;
    int have;                  /* a source is followed */
    int64_t id, start, last_seq, last_ns;
    int64_t self_start_us;     /* this receiver's start, us since the epoch (CLOCK_REALTIME) */
    int64_t window_us;         /* 0: no stale check */
    int64_t foreign;           /* messages of other sources ignored */
    int64_t foreign_id;        /* the last such source, 0 none */
    int64_t replayed;          /* messages ignored by the replay check */
    int64_t stale;             /* messages ignored as sent before this receiver's start */
    int64_t switches;          /* times another source was taken up after a quiet bus */
};

void cmdr_follow_init(struct cmdr_follow *f, int64_t fixed_id, double quiet_s, int replay_check);

/**
 * Turns the stale check on (@p window_s > 0) or off (0): from now on cmdr_follow_check_sent
 * refuses a message sent (its utime) before @p self_start_us - @p window_s, @p self_start_us
 * being this receiver's start in us of CLOCK_REALTIME. The window allows for the two clocks'
 * difference and for messages in flight at the start (the programs' default is 1 s).
 */
void cmdr_follow_window(struct cmdr_follow *f, int64_t self_start_us, double window_s);

/** One message's source, start and counter, received at @p now_ns. No stale check: that
 *  needs the message's utime (cmdr_follow_check_sent). */
enum cmdr_verdict cmdr_follow_check(struct cmdr_follow *f, int64_t id, int64_t start,
                                    int64_t seq, int64_t now_ns);

/** As cmdr_follow_check, with the message's @p utime_us (the sender's wall clock, us since
 *  the epoch) for the stale check; without a window the same as cmdr_follow_check. */
enum cmdr_verdict cmdr_follow_check_sent(struct cmdr_follow *f, int64_t id, int64_t start,
                                         int64_t seq, int64_t utime_us, int64_t now_ns);

/** Values of ctrl_status_t.COMMANDER_* (checked against the generated type by the test). */
enum cmdr_role {
    CMDR_ALONE = 0,            /* no other controller heard within the timeout */
    CMDR_LEADS = 1,            /* another one is heard, this one commands before it */
    CMDR_YIELDS = 2,           /* another one is heard that commands before this one */
};

const char *cmdr_role_name(enum cmdr_role r);

/**
 * A controller's view of the others on PENDULUM_FORCE. Its own echo (same id and start) is
 * not another. The role is exact for any number of others: this controller yields while any
 * one that commands before it (cmdr_precedes) was heard within the timeout, and leads while
 * any other was; so of several controllers on one bus the one that started first commands,
 * whatever order they are heard in and whichever of them falls silent. For the status, the
 * other named (other_id, other_start) is the one that commands first of those heard, kept
 * while it is heard, and while this controller yields it is one that commands before it.
 */
struct cmdr_rivals {
    int64_t self_id, self_start;
    int64_t timeout_ns;
    int64_t other_id, other_start, other_ns; /* other_id 0 with heard 0: none yet */
    int heard;                 /* another was heard, last at last_ns */
    int64_t last_ns;
    int heard_ahead;           /* one that commands before this one was heard ... */
    int64_t ahead_id, ahead_start, ahead_ns; /* ... the last such, and when */
    int64_t foreign;           /* PENDULUM_FORCE messages of other sources */
};

void cmdr_rivals_init(struct cmdr_rivals *r, int64_t self_id, int64_t self_start,
                      double timeout_s);

/** One PENDULUM_FORCE message's source. @return 1 when it was another's, 0 our own echo. */
int cmdr_rivals_heard(struct cmdr_rivals *r, int64_t id, int64_t start, int64_t now_ns);

/** Whether this controller may command at @p now_ns. */
enum cmdr_role cmdr_rivals_role(const struct cmdr_rivals *r, int64_t now_ns);

#ifdef __cplusplus
}
#endif

#endif
