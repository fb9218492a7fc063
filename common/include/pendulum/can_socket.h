/*
 * One SocketCAN CAN_RAW socket of the drive link, for both of its ends: the CAN bridge (the
 * master) and the simulator's emulated drive (the slave). Opening it (with a receive filter of
 * the identifiers its owner reads, and error frames if asked), reading what is waiting as
 * co_frame values, writing them, and telling whether the interface is still there and up.
 *
 * Non-blocking throughout: a read or a write never waits. The owner polls cansock_fd().
 *
 * The receive filter is the kernel's (CAN_RAW_FILTER): frames of other identifiers never reach
 * the socket, so that traffic of unrelated nodes costs its owner's loop nothing, however much
 * of it there is.
 */
#ifndef PENDULUM_CAN_SOCKET_H
#define PENDULUM_CAN_SOCKET_H

#include <stddef.h>
#include <stdint.h>

#include "pendulum/canopen.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The largest receive filter a socket takes (identifiers, or id/mask pairs). */
#define CANSOCK_FILTERS_MAX 16

/** Accepted identifiers (11 bit, data frames): those equal to @c id under @c mask (0: every
 *  bit, an exact match). */
struct cansock_filter {
    uint32_t id;
    uint32_t mask;
};

struct can_socket {
    int fd;                    /* -1 while closed */
    char ifname[16];
    int64_t rx, tx;            /* frames read and written */
    int64_t tx_dropped;        /* writes the kernel refused (a full queue: bus-off) */
    int64_t rx_bad;            /* frames of a form the link does not use (extended, RTR, long) */
};

/** A closed socket (fd -1), counters zero. */
void cansock_init(struct can_socket *s);

/**
 * Opens, filters and binds a CAN_RAW socket on @p ifname. @p filters / @p nfilters: the
 * identifiers to receive (at most CANSOCK_FILTERS_MAX; NULL: every frame); @p err_frames: also
 * every error frame (CAN_RAW_ERR_FILTER). A socket bound to an interface that is down opens
 * (its writes fail until the interface is up: see cansock_link_up).
 * @return 0, or one of enum cansock_open_error with the reason in @p msg.
 */
int cansock_open(struct can_socket *s, const char *ifname, const struct cansock_filter *filters,
                 int nfilters, int err_frames, char *msg, size_t msglen);

enum cansock_open_error {
    CANSOCK_NO_CAN = -1,   /* the kernel has no SocketCAN at all */
    CANSOCK_ABSENT = -2,   /* no such interface: it may come later */
    CANSOCK_FAILED = -3,   /* anything else (filter, bind) */
};

/** @return 1 while the interface exists and is up, else 0 (also for a closed socket). */
int cansock_link_up(const struct can_socket *s);

enum cansock_rx {
    CANSOCK_NONE = 0,   /* nothing waiting */
    CANSOCK_FRAME,      /* a data frame in @p f */
    CANSOCK_ERROR,      /* an error frame: its class (CAN_ERR_* bits) and 8 data bytes */
    CANSOCK_BAD,        /* a frame of a form the link does not use, counted in rx_bad */
    CANSOCK_GONE,       /* the interface went away or down: close and open again */
};

/** Reads one frame, if one is waiting. */
enum cansock_rx cansock_read(struct can_socket *s, struct co_frame *f, uint32_t *err_class,
                             uint8_t err_data[8]);

/** Writes one frame. @return 0 sent, -1 refused (counted in tx_dropped; a full queue), -2 the
 *  interface is gone (close and open again). A closed socket counts the frame as dropped. */
int cansock_write(struct can_socket *s, const struct co_frame *f);

static inline int cansock_fd(const struct can_socket *s) { return s->fd; }

void cansock_close(struct can_socket *s);

#ifdef __cplusplus
}
#endif

#endif
