/*
 * The emulated drive (drive_can.h, pure) on a SocketCAN interface, for the simulator's loop:
 * what the bus brings goes to the drive's logic, what it queues goes on the bus, each TPDO
 * right after the SYNC it answers.
 */
#ifndef PENDULUM_SIM_DRIVE_LINK_H
#define PENDULUM_SIM_DRIVE_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "drive_can.h"
#include "pendulum/can_socket.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Opens @p s on @p ifname for drive @p d. @return 0, or -1 with the reason in @p msg. */
int dcan_link_open(struct can_socket *s, const struct dcan *d, const char *ifname, char *msg,
                   size_t msglen);

/**
 * Reads what is waiting on @p s (non-blocking; at most 64 frames), runs dcan_tick, sends tx[].
 * @return the number of SYNCs acted on. @p want_seen (may be NULL) is set to 1 when any of them
 * applied the sample sequence @p want_seq (several SYNCs may come in one call: the awaited one
 * need not be the last), else left as it was.
 */
int dcan_link_service(struct dcan *d, struct can_socket *s, int64_t now_ns, uint32_t want_seq,
                      int *want_seen);

#ifdef __cplusplus
}
#endif

#endif
