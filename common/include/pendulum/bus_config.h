/*
 * The configuration rows every program on the bus shares: [lcm] url, [bus] commander and
 * quiet for a receiver that follows one commander (the plant simulator, the CAN bridge),
 * [auth] key_file and replay_window for all three, and their checks after loading, reported
 * against the line that set the key. One home for their names, ranges and help, as
 * model_config.h is for the model's.
 */
#ifndef PENDULUM_BUS_CONFIG_H
#define PENDULUM_BUS_CONFIG_H

#include <stdint.h>

#include "pendulum/auth.h"
#include "pendulum/config.h"

/* For member `lcm_url` (char[N]) of T: the bus every program is on. */
#define BUS_CFG_LCM_URL(T)                                                                       \
    CFG_S(T, lcm_url, "lcm", "url", "", "LCM URL (empty: $LCM_DEFAULT_URL or liblcm's default)")

/* For members `commander` (char[24], a hex source id or "") and `bus_quiet` (double, s) of T. */
#define BUS_CFG_FOLLOW_KEYS(T)                                                                   \
    CFG_S(T, commander, "bus", "commander", "",                                                  \
          "the controller to take PENDULUM_FORCE from: its source id (16 hex digits, "           \
          "ctrl_status_t.source_id); empty: the first heard after a quiet bus"),                 \
    CFG_D(T, bus_quiet, "bus", "quiet", "0.5", 0.01, 60, "s",                                    \
          "the followed controller unheard this long: the next one heard is followed")

/* For member `key_file` (char[256]) of T; @p signed_msgs names what the key signs here. */
#define BUS_CFG_AUTH_KEY(T, signed_msgs)                                                         \
    CFG_S(T, key_file, "auth", "key_file", "",                                                   \
          "shared key of HMAC-SHA256 over " signed_msgs " (16 to 4096 bytes; a name without "    \
          "'/' is a systemd credential in $CREDENTIALS_DIRECTORY); empty: off")

/* For member `replay_window` (double, s) of T: how old a signed message may be. */
#define BUS_CFG_REPLAY_WINDOW(T)                                                                 \
    CFG_D(T, replay_window, "auth", "replay_window", "1", 0.01, 3600, "s",                       \
          "with a key: a signed message whose utime is older than this before the receiver's "   \
          "start (an operator command: before now) is a replay; the hosts' clocks must agree "   \
          "within it")

/**
 * Parses [bus] commander @p commander into @p id (0 when empty).
 * @return 0, or -1 with @p e filled against the line that set bus.commander.
 */
int bus_cfg_commander_fail(const struct cfg *c, const char *commander, int64_t *id,
                           struct cfg_error *e);

/**
 * Loads the shared key named by [auth] key_file @p key_file into @p k (off when empty). Call it
 * at start, before privileges are dropped or the credential directory goes.
 * @return 0, or -1 with @p e filled against the line that set auth.key_file.
 */
int bus_cfg_key_fail(const struct cfg *c, const char *key_file, struct auth_key *k,
                     struct cfg_error *e);

#endif
