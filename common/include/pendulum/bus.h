/*
 * The one bounded LCM drain of the daemon and the simulator: handles what the socket holds now,
 * without waiting, at most a given number of messages, so that a flood cannot hold up a loop.
 * Loop-safe as far as liblcm is: no sleep, no poll timeout.
 */
#ifndef PENDULUM_BUS_H
#define PENDULUM_BUS_H

#include <lcm/lcm.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Handles up to @p max queued messages of @p lcm. @return how many it handled. */
int bus_drain(lcm_t *lcm, int max);

#ifdef __cplusplus
}
#endif

#endif
