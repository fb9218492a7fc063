/*
 * The card's sample clock as this host sees it (the loop's phase lock, README "Timing"): the
 * arrivals of the card's samples (CLOCK_MONOTONIC, ns) filtered into a phase and a period, so
 * that the next arrival can be predicted and the loop's deadlines put a fixed offset after it.
 * Pure: the caller supplies every time.
 */
#ifndef PENDULUMD_PHASE_H
#define PENDULUMD_PHASE_H

#include <stdint.h>

/* The phase lock on the card's samples: a proportional-integral filter of each arrival's
 * error against the prediction. At 1 kHz the phase follows in about 16 samples and the period
 * in about a second, slow enough that one late datagram moves the phase by a few us. */
#define PHASE_KP (1.0 / 16.0)
#define PHASE_KI (1.0 / 1024.0)
/* Samples that fit before the deadlines follow the card; samples in a row off the prediction
 * by more than half a card period, or a gap of more samples than this, start again. */
#define PHASE_FITS_MIN 50
#define PHASE_MISSES_MAX 20
#define PHASE_GAP_MAX 100

/* The card's sample clock as this host sees it: when the samples arrive (CLOCK_MONOTONIC),
 * filtered, so that the next arrival can be predicted. */
struct phase_lock {
    int64_t seq;                 /* the sample `at` stands for; -1 none */
    double at;                   /* its arrival, as filtered, ns */
    double t_card;               /* its card time, s */
    double period;               /* the card's period on this host's clock, ns; 0 unknown */
    int fits;                    /* samples that fitted since the lock started (up to the minimum) */
    int misses;                  /* samples in a row more than half a period off the prediction */
};

/** No sample yet: the first one anchors the lock. */
void phase_init(struct phase_lock *p);

/** Sample @p seq with card time @p t_card (s) arrived at @p arrival (ns). */
void phase_sample(struct phase_lock *p, int64_t seq, double t_card, int64_t arrival);

/** 1 once the period is known and PHASE_FITS_MIN samples in a row have fitted. */
int phase_locked(const struct phase_lock *p);

/**
 * The deadline @p next moved onto the card's grid: the nearest time that is @p offset_ns after
 * a predicted arrival, a shift of at most half a card period. Call only when phase_locked().
 */
int64_t phase_grid(const struct phase_lock *p, int64_t next, double offset_ns);

#endif
