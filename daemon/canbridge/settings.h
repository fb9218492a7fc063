/* pendulum-canbridge's settings: one table for the INI file, --set, --help, --check-config. */
#ifndef PENDULUM_CANBRIDGE_SETTINGS_H
#define PENDULUM_CANBRIDGE_SETTINGS_H

#include <stdio.h>

#include "bridge.h"
#include "pendulum/auth.h"
#include "pendulum/config.h"

struct canbridge_settings {
    char interface[16];        /* IFNAMSIZ */
    struct bridge_config b;
    double publish_period;     /* PENDULUM_DRIVE at least this often, s */
    int priority;              /* SCHED_FIFO priority, 0: normal scheduling */
    int lock_memory;
    char lcm_url[256];
    char commander[24];        /* [bus] the one source to follow (hex id), "": the first heard */
    int64_t commander_id;      /* ... parsed, 0: none */
    double bus_quiet;          /* s without the followed source before another is taken up */
    char key_file[256];        /* [auth] the shared key's file or credential name, "": off */
    struct auth_key key;       /* loaded by canbridge_settings_load */
    double replay_window;      /* [auth] s: how old a signed message may be */
};

/** Defaults, then @p config_path (may be NULL), then each of @p sets, then the checks across
 *  keys. @return 0, or -1 with "file:line: section.key: reason" in @p e. */
int canbridge_settings_load(struct canbridge_settings *s, struct cfg *c, const char *config_path,
                            char *const *sets, int nsets, struct cfg_error *e);
void canbridge_settings_help(FILE *f);

/** The key table itself (@p n rows), for what is made from it (the man page's settings). */
const struct cfg_key *canbridge_settings_table(size_t *n);

/** Zeroes @p s and writes the bridge's defaults, as canbridge_settings_load starts (before the
 *  table's own). */
void canbridge_settings_defaults(struct canbridge_settings *s);

#endif
