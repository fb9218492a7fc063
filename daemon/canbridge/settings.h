/* pendulum-canbridge's settings: one table for the INI file, --set, --help, --check-config. */
#ifndef PENDULUM_CANBRIDGE_SETTINGS_H
#define PENDULUM_CANBRIDGE_SETTINGS_H

#include <stdio.h>

#include "bridge.h"
#include "pendulum/config.h"

struct canbridge_settings {
    char interface[16];        /* IFNAMSIZ */
    struct bridge_config b;
    double publish_period;     /* PENDULUM_DRIVE at least this often, s */
    int priority;              /* SCHED_FIFO priority, 0: normal scheduling */
    int lock_memory;
    char lcm_url[256];
};

/** Defaults, then @p config_path (may be NULL), then each of @p sets, then the checks across
 *  keys. @return 0, or -1 with "file:line: section.key: reason" in @p e. */
int canbridge_settings_load(struct canbridge_settings *s, struct cfg *c, const char *config_path,
                            char *const *sets, int nsets, struct cfg_error *e);
void canbridge_settings_help(FILE *f);

#endif
