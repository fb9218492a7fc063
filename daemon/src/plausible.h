/*
 * Is a Q8 sample part of the card's story so far? A pure function of the samples' sequence
 * numbers and card times: no clock, no I/O, no allocation (the loop calls it per sample).
 *
 * The story is the newest sample believed, with the card's sample period learned from its
 * first two samples (the simulator's card samples at 1 kHz in real time and at the control
 * period in lockstep; a real card at what it is set to). A sample continues the story when its
 * sequence number is ahead by 1 to a bounded gap and its card time is ahead by as many periods,
 * to within a quarter period. Anything else is held as the start of another story; that story
 * is believed only when @c confirm samples in a row continue it (a card powered up again shows
 * its sequence number and card time near zero over several samples: PLAUS_RESTART; a story
 * elsewhere, such as after an outage longer than the gap, is PLAUS_JUMP). A sample of the
 * believed story between two that continue it breaks the other story off, so one forged sample
 * (a sequence number a million ahead, a replayed early one, a NaN card time) changes nothing.
 */
#ifndef PENDULUMD_PLAUSIBLE_H
#define PENDULUMD_PLAUSIBLE_H

#include <stdint.h>

enum plaus_verdict {
    PLAUS_OK = 0,        /* continues the story: take it */
    PLAUS_REPEAT,        /* the newest sample again (lockstep re-sends what it waits on) */
    PLAUS_LATE,          /* an older sample of the story, overtaken on the way: drop */
    PLAUS_BAD,           /* a card time that is not finite, or negative numbers: drop */
    PLAUS_UNCONFIRMED,   /* does not continue the story: held, dropped until confirmed */
    PLAUS_RESTART,       /* a new story from near zero, confirmed: the card was powered up */
    PLAUS_JUMP,          /* a new story elsewhere, confirmed: taken, without a restart */
    PLAUS_VERDICT_COUNT,
};

const char *plaus_verdict_name(enum plaus_verdict v);

struct plaus_config {
    int confirm;             /* samples in a row that make another story believed (>= 2) */
    double period_min;       /* the card's sample period may be learned within these, s */
    double period_max;
    double gap_max;          /* the longest card time a sample may skip and continue, s */
    int64_t late_max;        /* how many samples back a late one may be */
    int64_t restart_seq_max; /* a new story from at most this sequence number ... */
    double restart_t_max;    /* ... and card time, s, is the card powered up again */
};

/** confirm 3, period 10 us .. 1 s, gap 0.5 s, late 64, restart from seq <= 1000 and 1 s. */
void plaus_config_default(struct plaus_config *c);

struct plaus_story {
    int n;                   /* samples in it: 0 none */
    int64_t seq, first_seq;
    double t, first_t;
    double period;           /* learned: 0 until two samples */
};

struct plaus_state {
    struct plaus_story story;    /* believed */
    struct plaus_story other;    /* held, until confirmed or broken off */
};

void plaus_init(struct plaus_state *s);

/**
 * Judges the sample (@p seq, @p t_card) and updates the state. @p lost gets the samples the
 * story skipped (PLAUS_OK: seq - previous - 1; else 0). The very first sample starts the story.
 */
enum plaus_verdict plaus_check(const struct plaus_config *c, struct plaus_state *s, int64_t seq,
                               double t_card, int64_t *lost);

#endif
