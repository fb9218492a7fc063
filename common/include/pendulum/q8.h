/*
 * The Quanser Q8 I/O card conventions shared by the plant simulator (which emulates the card)
 * and the controller (which decodes what the card gives): encoder counters, the analog output
 * (DAC) and the drive amplifier behind it. SI inside; counts and volts only here.
 *
 * Encoders: quadrature counters of q8_config.counter_bits bits that wrap in [0, 2^bits).
 * The cart counter is zero where the cart stands at power-on, the pendulum counter is zero where
 * the rod hangs at power-on; positive counts are positive q1 (right) and positive q2. The
 * controller decodes
 *   q1 = counts_since_zero * cart_m_per_count,
 *   q2 = pi + counts_since_zero * 2 pi / pend_counts_per_rev,
 * with counts_since_zero accumulated by q8_unwrap_step (shortest wrap-around difference).
 *
 * Force path: volts = force / amp_newton_per_volt, written through a dac_bits DAC over
 * +-dac_volts_max (two's complement code, saturating), and the amplifier turns volts back into
 * newtons with the same gain, saturating at +-amp_force_max.
 */
#ifndef PENDULUM_Q8_H
#define PENDULUM_Q8_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

struct q8_config {
    int counter_bits;            /* encoder counter width, bits (the Q8: 24) */
    double cart_m_per_count;     /* cart travel per encoder count, m */
    int pend_counts_per_rev;     /* pendulum encoder counts per revolution */
    int dac_bits;                /* analog output resolution, bits */
    double dac_volts_max;        /* analog output range +-, V */
    double amp_newton_per_volt;  /* drive amplifier gain, N/V */
    double amp_force_max;        /* drive amplifier saturation, N */
};

/** The PS600 rig: 24-bit counters, 22.75 um and 4096 counts/rev, 16-bit +-10 V, 5 N/V, 45 N. */
void q8_config_default(struct q8_config *c);

/** @return NULL when @p c is usable, else why not (in a buffer of this thread's, good until its
 *  next call). Each member in the range of its row (q8_config.h), and 2^counter_bits >= 2
 *  pend_counts_per_rev (the unwrap's half-turn). */
const char *q8_config_check(const struct q8_config *c);

/** q8_config_check, naming the key of [q8] that is wrong in @p key. */
const char *q8_config_check_key(const struct q8_config *c, const char **key);

struct cfg;
struct cfg_error;
/**
 * q8_config_check_key() for a configuration being loaded: fills @p e against the line that set
 * the key to change (a counter too narrow for the resolution names pend_counts_per_rev when
 * only that was set). @return 0, or -1 with @p e filled.
 */
int q8_config_check_cfg(const struct cfg *c, const struct q8_config *q8, struct cfg_error *e);

/* ---- plant side: what the card measures and what the amplifier does ---- */

/** @p counts reduced into the counter range [0, 2^bits), as the card's counter wraps. */
int32_t q8_wrap_counts(int bits, int64_t counts);

/**
 * Counts since zero of an encoder @p displacement / @p resolution from its zero, with the
 * zero sitting at @p phase (in [0, 1)) of a count: floor(displacement / resolution + phase).
 * Not wrapped.
 */
int64_t q8_quantise(double displacement, double resolution, double phase);

/** Cart travel of one count, m, and pendulum rotation of one count, rad. */
double q8_cart_resolution(const struct q8_config *c);
double q8_pend_resolution(const struct q8_config *c);

/** The DAC code for @p volts (rounded, saturated). @p saturated (may be NULL) is set to 1 when
 *  the request was outside the code range, else 0. NaN gives code 0 and saturated = 1. */
int32_t q8_dac_code(const struct q8_config *c, double volts, int *saturated);

/** The output voltage of DAC code @p code, V. */
double q8_dac_volts(const struct q8_config *c, int32_t code);

/** The volts the card writes for a requested force, before the DAC, V. */
double q8_force_to_volts(const struct q8_config *c, double force);

/** The amplifier's force for an input of @p volts, N, saturated at +-amp_force_max
 *  (@p saturated, may be NULL, set to 1 when clipped). */
double q8_amp_force(const struct q8_config *c, double volts, int *saturated);

/**
 * The whole force path: requested force -> volts -> DAC code -> volts -> amplifier -> force.
 * @p dac_saturated and @p amp_saturated (either may be NULL) report the clips.
 */
double q8_force_path(const struct q8_config *c, double force, int *dac_saturated,
                     int *amp_saturated);

/* ---- controller side: decoding the counters ---- */

/** Accumulates a wrapping counter into an unbounded count since the first reading. */
struct q8_unwrap {
    int64_t total;    /* counts since the zero */
    int32_t last;     /* last raw reading */
    int primed;       /* 0 until the first reading */
};

/** Forgets the history: the next reading counts from the counter's power-on value 0. */
void q8_unwrap_reset(struct q8_unwrap *u);

/**
 * Adds the shortest wrap-around difference between @p raw and the last reading (the first
 * reading counts from raw 0, the counter's power-on value, so that a first reading of
 * 2^bits - 1 means -1).
 * @return the counts since zero.
 */
int64_t q8_unwrap_step(struct q8_unwrap *u, int bits, int32_t raw);

/** Cart position of @p counts since zero, m. */
double q8_cart_position(const struct q8_config *c, int64_t counts);

/** Rod angle of @p counts since zero, rad: pi + counts 2 pi / cpr (zero hangs at pi). */
double q8_pend_angle(const struct q8_config *c, int64_t counts);

#ifdef __cplusplus
}
#endif

#endif
