/*
 * The configuration rows of the drive's torque scaling (struct co_scale), for a member @p m of
 * the settings struct @p T in section @p s: the CAN bridge's [drive] (what it commands) and the
 * drive emulator's [can] (what the emulated drive has at power-on) are the same keys with the
 * same ranges; @p max_help says what the torque limit is to that program. One range per key,
 * here; co_scale_check() holds a struct to the same rows. No default text: fill the member
 * with co_scale_default() before cfg_init(), so the rig's values live in one place
 * (common/src/canopen.c).
 */
#ifndef PENDULUM_CANOPEN_CONFIG_H
#define PENDULUM_CANOPEN_CONFIG_H

#include "pendulum/canopen.h"
#include "pendulum/config.h"

#define CO_SCALE_CFG_KEYS(T, m, s, max_help)                                                     \
    CFG_D(T, m.rated_torque, s, "rated_torque", NULL, 1e-6, 1e6, "N m",                          \
          "the motor's rated torque (0x6076): what 1000 per mille means"),                       \
    CFG_D(T, m.force_per_torque, s, "force_per_torque", NULL, 1e-6, 1e6, "N/(N m)",              \
          "cart force per unit motor torque (1 / pulley radius)"),                               \
    CFG_I(T, m.max_permille, s, "max_torque", NULL, 1, 32767, "per mille", max_help)

#endif
