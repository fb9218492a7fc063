/*
 * What the real-time loop and the status thread hand each other, without locks: a seqlock
 * snapshot of the latest period, single-producer single-consumer rings of per-period timings and
 * of events (loop to status), one of operator commands (status to loop), and a few atomics.
 */
#ifndef PENDULUMD_SHARED_H
#define PENDULUMD_SHARED_H

#include <stdatomic.h>
#include <stdint.h>
#include <string.h>

#include "pendulum/controller.h"
#include "pendulum/lcm_rx.h"

struct loop_counters {
    int64_t periods;
    int64_t overruns;
    int64_t samples_received;
    int64_t samples_stale;
    int64_t samples_lost;
    int64_t samples_reordered;
    int64_t samples_implausible; /* dropped by the plausibility check (plausible.h) */
    int64_t msgs_malformed;
    int64_t swingups;
    int64_t faults;
    int64_t retries_left;
    int64_t loop_allocations;   /* heap allocations made by the loop thread since it started */
    int64_t loop_page_faults;   /* page faults taken by the loop thread since it started */
    int64_t phase_locks;        /* times the loop's wake-up was locked to the card's samples */
    int64_t sender_failed;      /* 1: no sender thread, the loop sent PENDULUM_FORCE itself */
    int64_t forces_superseded;  /* commands replaced by a newer one before the sender sent them */
    int64_t sample_waits;       /* in phase: periods that waited for a late sample */
    struct lcm_rx_counters rx;  /* the loop's receive socket (lcm_rx.h) */
};

/* One commander (README.md): who this daemon is on PENDULUM_FORCE, who else is heard there, and
 * what authentication refused. */
struct loop_commander {
    int64_t source_id, source_start;
    int role;                   /* enum cmdr_role (ctrl_status_t.COMMANDER_*) */
    int64_t other_id, other_start;  /* the other controller last kept, 0: none heard */
    int64_t forces_foreign;
    int64_t msgs_forged, msgs_replayed;
};

struct loop_snapshot {
    int mode;
    int fault_code;
    char reason[128];
    double t;                   /* loop time, s */
    double x_est[4];
    double t_sample;            /* card time of the sample behind x_est, s */
    double dist_bias;           /* the estimated bias force on the cart, N (est_disturbance) */
    double dist_friction;       /* ... and its Coulomb friction level, N */
    struct ctl_output out;
    int have_output;
    int phase_locked;           /* the deadlines follow the card's samples (else free-running) */
    double card_period;         /* the card's sample period on this host's clock, s (0: unknown) */
    struct loop_counters n;
    struct loop_commander cmdr;
};

/*
 * A seqlock over one TYPE, written by one thread and read by any: PREFIX_lock, PREFIX_write, and
 * PREFIX_read (1 with a consistent copy, 0 when the writer was busy: try again, or keep the
 * last copy).
 */
#define SEQLOCK(prefix, type)                                                                 \
    struct prefix##_lock {                                                                    \
        atomic_uint seq;                                                                      \
        type data;                                                                            \
    };                                                                                        \
    static inline void prefix##_write(struct prefix##_lock *l, const type *s)                 \
    {                                                                                         \
        unsigned v = atomic_load_explicit(&l->seq, memory_order_relaxed);                     \
        atomic_store_explicit(&l->seq, v + 1, memory_order_relaxed);                          \
        atomic_thread_fence(memory_order_release);                                            \
        memcpy(&l->data, s, sizeof *s);                                                       \
        atomic_thread_fence(memory_order_release);                                            \
        atomic_store_explicit(&l->seq, v + 2, memory_order_release);                          \
    }                                                                                         \
    static inline int prefix##_read(struct prefix##_lock *l, type *out)                       \
    {                                                                                         \
        unsigned v1 = atomic_load_explicit(&l->seq, memory_order_acquire);                    \
        if (v1 & 1u) {                                                                        \
            return 0;                                                                         \
        }                                                                                     \
        memcpy(out, &l->data, sizeof *out);                                                   \
        atomic_thread_fence(memory_order_acquire);                                            \
        return atomic_load_explicit(&l->seq, memory_order_relaxed) == v1;                     \
    }

SEQLOCK(snapshot, struct loop_snapshot)

/* The drive link as the CAN bridge's last PENDULUM_DRIVE says, decoded by the status thread (its
 * strings' decoding allocates), read by the loop every period. */
struct drive_view {
    int fault;                  /* the bridge reports FAULT or FAULT_REACTION */
    int code;                   /* the drive's CiA 402 error code */
    int link_fault;             /* drive_status_t.LINK_* */
    int reset_required;         /* the drive is HALTED until an operator FAULT_RESET */
    int last_reset;             /* drive_status_t.RESET_*: how the last fault ended */
    char reason[128];           /* the bridge's words for the fault ("" none) */
};

SEQLOCK(drive, struct drive_view)

/*
 * One single-producer single-consumer ring of SIZE items of TYPE, lock-free: PREFIX_ring, with
 * PREFIX_push (0, or -1 when full: the item is dropped and counted in `dropped`) and PREFIX_pop
 * (1 with the oldest item, 0 when empty). head is written by the producer alone, tail by the
 * consumer alone; the release/acquire pairs hand the item over with the index.
 */
#define SPSC_RING(prefix, type, size)                                                         \
    struct prefix##_ring {                                                                    \
        atomic_uint head;                                                                     \
        atomic_uint tail;                                                                     \
        atomic_long dropped;                                                                  \
        type item[size];                                                                      \
    };                                                                                        \
    static inline int prefix##_push(struct prefix##_ring *r, const type *v)                   \
    {                                                                                         \
        unsigned h = atomic_load_explicit(&r->head, memory_order_relaxed);                    \
        unsigned tl = atomic_load_explicit(&r->tail, memory_order_acquire);                   \
        if (h - tl >= (size)) {                                                               \
            atomic_fetch_add_explicit(&r->dropped, 1, memory_order_relaxed);                  \
            return -1;                                                                        \
        }                                                                                     \
        r->item[h % (size)] = *v;                                                             \
        atomic_store_explicit(&r->head, h + 1, memory_order_release);                         \
        return 0;                                                                             \
    }                                                                                         \
    static inline int prefix##_pop(struct prefix##_ring *r, type *v)                          \
    {                                                                                         \
        unsigned tl = atomic_load_explicit(&r->tail, memory_order_relaxed);                   \
        unsigned h = atomic_load_explicit(&r->head, memory_order_acquire);                    \
        if (tl == h) {                                                                        \
            return 0;                                                                         \
        }                                                                                     \
        *v = r->item[tl % (size)];                                                            \
        atomic_store_explicit(&r->tail, tl + 1, memory_order_release);                        \
        return 1;                                                                             \
    }

#define TIMING_RING 4096  /* 20 s of periods at 200 Hz: the status thread drains it at 10 Hz */

/* Where a period's compute time goes, in the order of the work. What the parts do not cover
 * (the supervisor, the snapshot, the loop's bookkeeping) is the compute time minus their sum. */
enum loop_part {
    LOOP_PART_TAKE = 0,         /* draining the socket (lcm_rx), the samples' decoding excluded */
    LOOP_PART_DECODE,           /* decoding PENDULUM_Q8, and the counts to SI */
    LOOP_PART_ESTIMATE,         /* the state estimate */
    LOOP_PART_REFERENCE,        /* the reference at the period's time (ctl_step) */
    LOOP_PART_JACOBIANS,        /* A_k, B_k along the reference (ctl_step) */
    LOOP_PART_SOLVE,            /* the closed-form gain and the force (ctl_step) */
    LOOP_PART_PUBLISH,          /* PENDULUM_FORCE encoded and sent */
    LOOP_PARTS
};

struct timing {
    int32_t latency_ns;         /* wake-up time minus deadline */
    int32_t compute_ns;         /* work of the period */
    /* A fresh sample answered in SWINGUP or BALANCE (real time only), else -1: how long it had
     * been on this host when the period took it (CLOCK_MONOTONIC). */
    int32_t sample_age_ns;
    int32_t part_ns[LOOP_PARTS];
};

SPSC_RING(timing, struct timing, TIMING_RING)

/* The sample-to-force latency of each such sample, its utime to the utime of the
 * PENDULUM_FORCE that answers it (the wall clock both programs stamp), ns: pushed by whichever
 * thread sends the force (the loop, or its sender), taken by the status thread. */
SPSC_RING(latency, int32_t, TIMING_RING)

/* One change of mode, fault code or reason (ctrl_event_t), loop to status thread. */
struct loop_event {
    double t;                   /* loop time, s */
    int64_t period;             /* loop period it was made in */
    int from_mode, to_mode;     /* ctrl_status_t.MODE_* */
    int fault_code;
    int command;                /* operator_cmd_t.CMD_* that caused it, 0 none */
    char reason[128];
};

/* Events come a few a second at most; 64 cover a status thread held up for seconds. An event
 * the loop cannot hand over (the ring full) is counted in events.dropped. */
#define EVENT_RING 64

SPSC_RING(event, struct loop_event, EVENT_RING)

/* Operator commands (operator_cmd_t.CMD_*), status thread to loop, one taken per period. */
#define COMMAND_RING 16

SPSC_RING(command, int, COMMAND_RING)

struct loop_shared {
    atomic_int stop;            /* set by the main thread: send zero and leave */
    atomic_int ready;           /* the loop has started its periods (sd_notify READY=1) */
    atomic_int exited;          /* the loop has sent its last zero and left */
    atomic_uint_fast64_t heartbeat;  /* +1 at every wake-up of the loop */
    /* The drive link (struct drive_view), and when its last status arrived: CLOCK_MONOTONIC of
     * the datagram as the kernel stamped it, so that the status thread's own delay in taking
     * it does not add to the drive's silence. 0: none yet. */
    struct drive_lock drive;
    atomic_llong drive_seen_ns;
    /* PENDULUM_DRIVE messages refused: not decoded; with a key, without a valid MAC; from
     * another bridge than the one followed; replayed. */
    atomic_long drive_malformed, drive_forged, drive_foreign, drive_replayed;
    /* Another controller publishes forces on the bus (set by its detection; 0 until then). */
    atomic_int second_commander;
    /* An eventfd (non-blocking) the loop writes after each event: wakes the status thread
     * at once. -1: none, the status thread finds the events at its next pass. */
    int event_fd;
    struct event_ring events;
    struct command_ring commands;
    atomic_long commands_malformed; /* PENDULUM_OPERATOR messages not understood */
    atomic_long commands_forged;    /* ... with a key, without a valid MAC */
    atomic_long commands_replayed;  /* ... with a key, a copy or too old (opcmd.h) */
    struct snapshot_lock snap;
    struct timing_ring timing;
    struct latency_ring sample_to_force;
    /* Lockstep: the status period (loop periods / status_every) last published; the loop waits
     * for it at each, so that PENDULUM_CTRL does not depend on how fast the run goes. */
    atomic_llong status_slot;
    char rx_error[128];         /* why the loop could not open LCM (read after the join) */
};

#endif
