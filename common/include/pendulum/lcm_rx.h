/*
 * Receiving LCM messages without liblcm: the project's own reader of LCM's udpm wire format
 * (LCM's lcm/udpm_util.h and lcm_udpm.c; "LCM UDP Multicast Protocol Description").
 *
 * Why our own: liblcm's udpm provider allocates whatever size the first fragment of a message
 * claims (up to LCM_MAX_MESSAGE_SIZE), in its own thread, and hands the buffer to the thread
 * that calls lcm_handle to free; under mlockall(MCL_FUTURE) every such allocation is made
 * resident and locked, and its free lands in the real-time loop. Its subscription queues hold
 * 30 messages and drop the rest without counting. A patched liblcm would be a fork to keep; the
 * wire format is small and stable, so reading it is less code than either. Publishing stays
 * with liblcm (a publish-only lcm_t opens no receive socket and starts no thread), and
 * lcm-logger, lcm-spy and the Python tools on the same host keep working unchanged: this socket
 * joins the same group and port with SO_REUSEADDR and SO_REUSEPORT, as liblcm's does, and
 * multicast gives every such socket its own copy.
 *
 * What it guarantees:
 * - No allocation after lcm_rx_open: the caller supplies struct lcm_rx (datagram buffers and
 *   fragment reassembly slots are inside it). A datagram larger than a buffer is truncated by
 *   the kernel (MSG_TRUNC) and counted as oversized.
 * - Every subscription names its message type: a message longer than msg_max_size() of the
 *   type, or a first fragment that claims more, is dropped and counted before anything is
 *   copied; a message that fails msg_check() is counted as malformed; the handler sees only
 *   messages that decode with the generated decoder without its unchecked allocation.
 * - Every datagram that arrives is counted in one of the counters below; what the kernel
 *   dropped before it, for a full socket buffer, comes from SO_RXQ_OVFL.
 * - The arrival time handed to a handler (lcm_recv_buf_t.recv_utime, us of CLOCK_REALTIME as
 *   liblcm stamps it) is the kernel's receive time (SO_TIMESTAMPNS), not the time a drain got
 *   to it.
 *
 * Drain, not reader thread: the caller reads the socket when it is ready for messages, in its
 * own thread, until the socket is empty. Work is a few microseconds a datagram and the socket
 * buffer bounds what can wait, so the newest sample is always among what a drain reads, without
 * a fixed message budget; a time limit guards against a sender faster than the drain (counted
 * as drains_cut). No thread of ours competes with the loop for the two cores.
 *
 * Not thread-safe: one thread drains one struct lcm_rx. Handlers run inside lcm_rx_drain /
 * lcm_rx_handle_one, in that thread.
 */
#ifndef PENDULUM_LCM_RX_H
#define PENDULUM_LCM_RX_H

#include <lcm/lcm.h>
#include <stddef.h>
#include <stdint.h>

#include "pendulum/msg_guard.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The largest message any subscription may bound itself to, bytes (every type of the project
 * is far below: msg_max_size), and the longest channel name (LCM's own limit). */
#define LCM_RX_MSG_MAX 1024
#define LCM_RX_CHANNEL_MAX 63
#define LCM_RX_SUBS_MAX 4
/* Datagrams read per recvmmsg call, messages that may be in reassembly at once, and the
 * fragments one message may have. */
#define LCM_RX_BATCH 16
#define LCM_RX_FRAG_SLOTS 4
#define LCM_RX_FRAGS_MAX 64
/* A header of 20 bytes, a channel with its NUL, the largest message: anything longer cannot be
 * a message we take. One byte more, so that a datagram of exactly this size is told apart from a
 * truncated one. */
#define LCM_RX_DGRAM_MAX (20 + LCM_RX_CHANNEL_MAX + 1 + LCM_RX_MSG_MAX + 1)

struct lcm_rx_counters {
    int64_t datagrams;        /* read from the socket */
    int64_t delivered;        /* messages handed to a handler */
    int64_t not_lcm;          /* no LC02/LC03 magic, a header that does not fit, a bad channel */
    int64_t foreign;          /* well-formed, on a channel not subscribed here (normal traffic) */
    int64_t oversized;        /* on a subscribed channel, longer (or claimed longer) than its
                               * type's largest legal message: dropped before any copy */
    int64_t malformed;        /* on a subscribed channel, failed msg_check() */
    int64_t fragments_bad;    /* a fragment that does not fit its message (past its size, a
                               * duplicate, a bad number), or a message whose fragments do not
                               * tile it (a gap, an overlap, out of their order) */
    int64_t reassemblies_lost;/* a message in reassembly pushed out before it was complete */
    int64_t kernel_drops;     /* datagrams the kernel dropped: socket buffer full (SO_RXQ_OVFL) */
    int64_t drains_cut;       /* drains that stopped at their time limit with data left */
};

typedef void (*lcm_rx_handler_t)(const lcm_recv_buf_t *rbuf, const char *channel, void *user);

struct lcm_rx_sub {
    char channel[LCM_RX_CHANNEL_MAX + 1];
    enum msg_type type;
    int max_size;
    int checked;              /* msg_check() before the handler (else the size bound only) */
    lcm_rx_handler_t handler;
    void *user;
    int64_t dropped;          /* oversized + malformed on this channel */
};

struct lcm_rx_frag {
    int used;
    uint32_t from_addr;       /* sender, network order */
    uint16_t from_port;
    uint32_t seqno;
    uint32_t size;            /* the whole message, bytes */
    uint16_t count;           /* fragments in the message */
    uint64_t have;            /* bitmap of the fragments received (at most 64) */
    uint16_t from[LCM_RX_FRAGS_MAX], to[LCM_RX_FRAGS_MAX]; /* each one's bytes [from, to) */
    int sub;                  /* subscription, -1 while fragment 0 is still missing */
    int64_t recv_utime;
    uint64_t age;             /* for replacing the oldest slot */
    uint8_t data[LCM_RX_MSG_MAX];
};

/* Caller-supplied memory; the members are the module's own. */
struct lcm_rx {
    int fd;
    int nsubs;
    struct lcm_rx_sub subs[LCM_RX_SUBS_MAX];
    struct lcm_rx_frag frag[LCM_RX_FRAG_SLOTS];
    uint64_t frag_clock;
    struct lcm_rx_counters n;
    int rcvbuf;               /* the socket buffer the kernel granted, bytes */
    int largest;              /* the largest max_size of the subscriptions, bytes */
    int len[LCM_RX_BATCH];    /* datagram lengths as read */
    int flags[LCM_RX_BATCH];
    int64_t stamp_us[LCM_RX_BATCH];
    uint32_t from_addr[LCM_RX_BATCH];
    uint16_t from_port[LCM_RX_BATCH];
    uint8_t buf[LCM_RX_BATCH][LCM_RX_DGRAM_MAX];
    uint8_t ctl[LCM_RX_BATCH][128];
};

/**
 * Opens the receive socket of the udpm URL @p url (empty or NULL: $LCM_DEFAULT_URL, else
 * liblcm's default udpm://239.255.76.67:7667), non-blocking. Its recv_buf_size option sets the
 * socket buffer (SO_RCVBUFFORCE when allowed); without it the buffer is 2 MiB, as liblcm asks.
 * @return NULL, or why not (a static string: not udpm, a bad address, a socket error); then
 * nothing is left open.
 */
const char *lcm_rx_open(struct lcm_rx *rx, const char *url);

/**
 * Delivers messages on @p channel (exact name) of type @p type to @p handler, which gets
 * the encoded message (fingerprint first) after msg_check() passed.
 * @return 0, or -1 when the table is full or the channel name too long.
 */
int lcm_rx_subscribe(struct lcm_rx *rx, const char *channel, enum msg_type type,
                     lcm_rx_handler_t handler, void *user);

/**
 * As lcm_rx_subscribe, but without msg_check(): the handler gets every short (unfragmented)
 * message that fits the datagram buffer (LCM_RX_MSG_MAX), and judges it itself; fragments are
 * still bounded by msg_max_size(type). For a type without strings, whose generated decoder
 * allocates nothing, when the handler tells another type (longer, say) from damage.
 */
int lcm_rx_subscribe_unchecked(struct lcm_rx *rx, const char *channel, enum msg_type type,
                               lcm_rx_handler_t handler, void *user);

/** The socket, for poll(): readable when a datagram waits. -1 when closed. */
int lcm_rx_fd(const struct lcm_rx *rx);

/**
 * Reads and handles every datagram the socket holds, without waiting, until it is empty or
 * CLOCK_MONOTONIC passes @p limit_ns (0: no limit). @return messages delivered.
 */
int lcm_rx_drain(struct lcm_rx *rx, int64_t limit_ns);

/**
 * Reads datagrams, without waiting, until one message is delivered or the socket is empty:
 * lockstep's one message a pass. @return 1 when a message was delivered, else 0.
 */
int lcm_rx_handle_one(struct lcm_rx *rx);

/** What was read, dropped and delivered so far. */
const struct lcm_rx_counters *lcm_rx_counters(const struct lcm_rx *rx);

/** Oversized or malformed messages dropped on the subscription @p channel; 0 for no such. */
int64_t lcm_rx_dropped(const struct lcm_rx *rx, const char *channel);

/** Closes the socket; the struct may be opened again. */
void lcm_rx_close(struct lcm_rx *rx);

#ifdef __cplusplus
}
#endif

#endif
