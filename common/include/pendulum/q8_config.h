/*
 * The configuration rows of the Q8 card, for a struct q8_config member @p m of the settings
 * struct @p T in section @p s: the encoders' rows are the daemon's and the simulator's [q8]
 * alike (the card counts what the daemon decodes), the force path's are the simulator's. One
 * range per key, here; q8_config_check() holds a struct to the same rows. No default text:
 * fill the member with q8_config_default() before cfg_init(), so the rig's values live in one
 * place (common/src/q8.c).
 */
#ifndef PENDULUM_Q8_CONFIG_H
#define PENDULUM_Q8_CONFIG_H

#include "pendulum/config.h"
#include "pendulum/q8.h"

/* At least 4 counts a revolution: one line of a quadrature encoder. */
#define Q8_CFG_ENCODER_KEYS(T, m, s)                                                             \
    CFG_I(T, m.counter_bits, s, "counter_bits", NULL, 8, 31, "bits",                             \
          "encoder counter width (counters wrap)"),                                              \
    CFG_D(T, m.cart_m_per_count, s, "cart_m_per_count", NULL, 1e-9, 0.01, "m",                   \
          "cart travel per encoder count"),                                                      \
    CFG_I(T, m.pend_counts_per_rev, s, "pend_counts_per_rev", NULL, 4, 1 << 24, "counts",        \
          "pendulum encoder counts per revolution")

#define Q8_CFG_OUTPUT_KEYS(T, m, s)                                                              \
    CFG_I(T, m.dac_bits, s, "dac_bits", NULL, 2, 24, "bits", "analog output resolution"),        \
    CFG_D(T, m.dac_volts_max, s, "dac_volts_max", NULL, 0.1, 100, "V",                           \
          "analog output range, +-"),                                                            \
    CFG_D(T, m.amp_newton_per_volt, s, "amp_newton_per_volt", NULL, 0.01, 1000, "N/V",           \
          "drive amplifier gain"),                                                               \
    CFG_D(T, m.amp_force_max, s, "amp_force_max", NULL, 0.1, 10000, "N",                         \
          "drive amplifier saturation, +-")

#endif
