#include "pendulum/q8.h"

#include <stdio.h>
#include <string.h>

#include "pendulum/q8_config.h"

#include <math.h>
#include <stddef.h>

void q8_config_default(struct q8_config *c)
{
    c->counter_bits = 24;
    c->cart_m_per_count = 22.75e-6;
    c->pend_counts_per_rev = 4096;
    c->dac_bits = 16;
    c->dac_volts_max = 10.0;
    /* 5 N/V puts the controller's 40 N limit at 8 V, inside both the DAC and the amplifier. */
    c->amp_newton_per_volt = 5.0;
    c->amp_force_max = 45.0;
}

/* The rows both programs' tables embed (q8_config.h), over a struct q8_config alone. */
struct q8_alone {
    struct q8_config q8;
};
static const struct cfg_key q8_rows[] = {
    Q8_CFG_ENCODER_KEYS(struct q8_alone, q8, "q8"),
    Q8_CFG_OUTPUT_KEYS(struct q8_alone, q8, "q8"),
};

/* The first setting that is wrong: its key in @p key, the reason returned. */
const char *q8_config_check_key(const struct q8_config *c, const char **key)
{
    static _Thread_local char why[160];
    const char *bad = cfg_check_ranges(q8_rows, sizeof q8_rows / sizeof q8_rows[0], c, why,
                                       sizeof why);
    if (!bad && (int64_t)c->pend_counts_per_rev > ((int64_t)1 << (c->counter_bits - 1))) {
        /* q8_unwrap_step takes the shortest way round the counter: only a counter that holds two
         * revolutions tells every move of up to half a turn either way, whatever a gap lasted. */
        bad = "counter_bits";
        snprintf(why, sizeof why, "counter_bits is too small for pend_counts_per_rev: the "
                 "counter must hold two revolutions (2^counter_bits >= 2 pend_counts_per_rev)");
    }
    if (key && bad) {
        *key = bad;
    }
    return bad ? why : NULL;
}

int q8_config_check_cfg(const struct cfg *c, const struct q8_config *q8, struct cfg_error *e)
{
    const char *key = NULL;
    const char *why = q8_config_check_key(q8, &key);
    if (!why) {
        return 0;
    }
    /* The counter too narrow for the resolution: the key the file set is the one to name. */
    if (!strcmp(key, "counter_bits") && cfg_is_set(c, "q8", "pend_counts_per_rev") &&
        !cfg_is_set(c, "q8", "counter_bits")) {
        key = "pend_counts_per_rev";
    }
    return cfg_fail(c, "q8", key, e, "%s", why);
}

const char *q8_config_check(const struct q8_config *c)
{
    return q8_config_check_key(c, NULL);
}

int32_t q8_wrap_counts(int bits, int64_t counts)
{
    const int64_t mask = ((int64_t)1 << bits) - 1;
    /* Two's complement masking is the counter's own modulo arithmetic, negatives included. */
    return (int32_t)(counts & mask);
}

int64_t q8_quantise(double displacement, double resolution, double phase)
{
    const double v = floor(displacement / resolution + phase);
    /* A NaN or absurd position must not become undefined behaviour in the cast. */
    if (!(v > -4.0e18 && v < 4.0e18)) {
        return 0;
    }
    return (int64_t)v;
}

double q8_cart_resolution(const struct q8_config *c)
{
    return c->cart_m_per_count;
}

double q8_pend_resolution(const struct q8_config *c)
{
    return 2.0 * M_PI / c->pend_counts_per_rev;
}

static double dac_lsb(const struct q8_config *c)
{
    return 2.0 * c->dac_volts_max / (double)((int64_t)1 << c->dac_bits);
}

int32_t q8_dac_code(const struct q8_config *c, double volts, int *saturated)
{
    const int32_t hi = (int32_t)(((int64_t)1 << (c->dac_bits - 1)) - 1);
    const int32_t lo = -hi - 1;
    int sat = 0;
    int32_t code;

    if (isnan(volts)) {
        /* The card cannot output NaN; the safe reading of one is no drive at all. */
        code = 0;
        sat = 1;
    } else {
        const double r = nearbyint(volts / dac_lsb(c));
        if (r > hi) {
            code = hi;
            sat = 1;
        } else if (r < lo) {
            code = lo;
            sat = 1;
        } else {
            code = (int32_t)r;
        }
    }
    if (saturated) {
        *saturated = sat;
    }
    return code;
}

double q8_dac_volts(const struct q8_config *c, int32_t code)
{
    return code * dac_lsb(c);
}

double q8_force_to_volts(const struct q8_config *c, double force)
{
    return force / c->amp_newton_per_volt;
}

double q8_amp_force(const struct q8_config *c, double volts, int *saturated)
{
    double f = volts * c->amp_newton_per_volt;
    int sat = 0;
    if (f > c->amp_force_max) {
        f = c->amp_force_max;
        sat = 1;
    } else if (f < -c->amp_force_max) {
        f = -c->amp_force_max;
        sat = 1;
    }
    if (saturated) {
        *saturated = sat;
    }
    return f;
}

double q8_force_path(const struct q8_config *c, double force, int *dac_saturated,
                     int *amp_saturated)
{
    const int32_t code = q8_dac_code(c, q8_force_to_volts(c, force), dac_saturated);
    return q8_amp_force(c, q8_dac_volts(c, code), amp_saturated);
}

void q8_unwrap_reset(struct q8_unwrap *u)
{
    u->total = 0;
    u->last = 0;
    u->primed = 0;
}

int64_t q8_unwrap_step(struct q8_unwrap *u, int bits, int32_t raw)
{
    const int64_t range = (int64_t)1 << bits;
    const int64_t r = (int64_t)q8_wrap_counts(bits, raw);
    /* The counter starts at 0 at power-on, so the first reading is a difference from 0. */
    const int64_t prev = u->primed ? (int64_t)u->last : 0;
    int64_t d = (r - prev) & (range - 1);
    if (d >= range / 2) {
        d -= range;
    }
    u->total += d;
    u->last = (int32_t)r;
    u->primed = 1;
    return u->total;
}

double q8_cart_position(const struct q8_config *c, int64_t counts)
{
    return (double)counts * c->cart_m_per_count;
}

double q8_pend_angle(const struct q8_config *c, int64_t counts)
{
    return M_PI + (double)counts * q8_pend_resolution(c);
}
