#include "loop.h"

#include <errno.h>
#include <lcm/lcm.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <sys/resource.h>
#include <unistd.h>

#include "pendulum/alloc_count.h"
#include "pendulum/auth.h"
#include "pendulum/commander.h"
#include "pendulum/estimator.h"
#include "pendulum/lcm_rx.h"
#include "pendulum/os.h"
#include "pendulum/q8.h"
#include "pendulum/sender.h"
#include "phase.h"
#include "plausible.h"
#include "planner.h"
#include "supervisor.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_force_cmd_t.h"
#include "pendulum_q8_sample_t.h"

/* A drain reads the socket until it is empty (lcm_rx.h); this only guards against a sender
 * faster than the drain, so that a flood cannot take the period. */
#define DRAIN_LIMIT_NS 1000000
/* Lockstep: the longest wait for the status side to publish a status period's snapshot. */
#define STATUS_WAIT_NS 50000000
/* After a gap the estimate is carried across at most this many periods of the plant's time
 * (0.2 s at 200 Hz): bounded work in the period that follows. */
#define GAP_PREDICT_MAX 40
/* Free-running, how much of a small error against the card's clock the loop's time takes up
 * per period (the sampling phase wanders across a card period and must add no jitter). */
#define CARD_DRIFT_GAIN 0.01
/* A sample's card time within this of the loop's grid is on it, s. */
#define GRID_TOL 1e-9
/* The loop's period must be a whole number of the card's, to this fraction, for a phase. */
#define PHASE_RATIO_TOL 0.01

struct sent_force {
    pendulum_force_cmd_t m;      /* utime is stamped by the sender, as it sends */
    int64_t sample_utime;        /* the sample it answers; with measure */
    int measure;                 /* a sample-to-force latency to report */
};

/* PENDULUM_FORCE from a thread of its own at the loop's priority (real time): on loopback
 * multicast a send delivers to every subscriber's socket and wakes its reader inside the
 * system call, tens of us that the loop need not spend. The sender stamps utime as it sends,
 * so the sample-to-force latency includes the hand-over. One slot, the newest command wins:
 * after a stall the drive wants the latest force, not the queue of those it missed. */
struct sender {
    pthread_t thread;
    int started;
    sem_t wake;
    atomic_int stop;
    atomic_uint seq;             /* seqlock over item, written by the loop: odd while writing */
    struct sent_force item;
    unsigned sent;               /* the sender's: seq of the command it sent last */
    atomic_long superseded;      /* commands a newer one replaced before the sender took them */
    lcm_t *lcm;
    const struct auth_key *key;
    struct loop_shared *sh;
};

struct loop {
    const struct daemon_settings *s;
    struct loop_shared *sh;
    lcm_t *lcm;                  /* publishing only: it opens no receive socket, no thread */
    struct lcm_rx rx;            /* PENDULUM_Q8, PENDULUM_FORCE: bounded, preallocated */
    int stop_fd;                 /* eventfd loop_stop writes: ends lockstep's wait for a sample */
    struct ctl *ctl;
    void *ctl_mem;
    struct est est;
    struct planner *planner;

    /* The newest sample, filled by the LCM handler. */
    pendulum_q8_sample_t sample;
    int64_t sample_seq_seen;     /* newest seq handled; -1 none */
    int fresh;                   /* a new sample arrived since the last period */
    int64_t sample_arrival_ns;   /* CLOCK_MONOTONIC arrival of the newest sample */
    int64_t mono_minus_wall_ns;  /* this drain's CLOCK_MONOTONIC minus the wall clock */
    struct phase_lock pll;       /* the card's sample clock, from the arrivals */
    int plant_restarted;         /* the card's story started again from zero (plausible.h) */
    int have_plant;
    int64_t unconfirmed_seq;     /* lockstep: a sample held by the plausibility check */
    struct plaus_config plc;
    struct plaus_state pls;

    /* Encoder zeroing and unwrapping. */
    struct q8_unwrap uw_cart, uw_pend;
    int zeroed;
    double cart_offset;          /* m: q1 = the counter's position + this (the supervisor's zero) */

    /* The supervisor: its configuration and state (modes, reasons, timers, retries). */
    struct sup_config supc;
    struct sup_state sup;

    double t;                    /* loop time, s: Tc a period, kept on the card's clock */
    double est_card;             /* the card's time the estimate stands for, s */
    double card_to_loop;         /* loop time minus card time at the zero, s */
    double u_prev;               /* force sent last period */
    int64_t force_seq;
    int64_t plan_wait_ns;        /* lockstep: this period's wait for the planner and status */
    int64_t status_every;        /* lockstep: loop periods per PENDULUM_CTRL */
    struct timing tm;            /* this period's figures, made as it runs */
    int64_t use_age_ns;          /* this period took a fresh sample this old; -1 none */
    int64_t answered_seq;        /* the newest sample a force has answered; -1 none */
    struct sender send;          /* real time with loop.publish_thread */

    struct loop_snapshot snap;
    struct ctl_output out;       /* the last solve */
    int last_control;            /* the last period solved on the active reference */
    enum mpc_status last_status; /* ... with this status */

    struct drive_view drive;     /* the drive link, as last read (sense_drive) */

    /* One commander: the others on PENDULUM_FORCE; with authentication, the card followed. */
    struct cmdr_rivals rivals;
    struct sender_guard card;
    struct rusage ru0;
    int64_t alloc0;
};

/* The newest sample (l->sample) has arrived at @p arrival_ns (CLOCK_MONOTONIC): the one fact
 * about the receive path that the deadlines and the sample's age need. */
static void loop_sample_arrived(struct loop *l, int64_t arrival_ns)
{
    l->sample_arrival_ns = arrival_ns;
    phase_sample(&l->pll, l->sample.seq, l->sample.t_card, arrival_ns);
}

/* The deadlines may follow the card: locked, samples coming, and a whole number of card
 * periods in the loop's. */
static int deadline_follows_card(const struct loop *l, int64_t now)
{
    const struct phase_lock *p = &l->pll;
    if (!l->s->phase_lock || !phase_locked(p) ||
        (double)(now - l->sample_arrival_ns) > l->s->stale_timeout * 1e9) {
        return 0;
    }
    const double ratio = l->s->period * 1e9 / p->period;
    return ratio > 0.5 && fabs(ratio - round(ratio)) < PHASE_RATIO_TOL * ratio;
}

/* The deadline @p next moved onto the card's grid: the nearest time that is the phase offset
 * after a predicted arrival (a shift of at most half a card period). Free-running, as it is. */
static int64_t align_deadline(struct loop *l, int64_t next, int64_t now)
{
    const int locked = deadline_follows_card(l, now);
    if (locked && !l->snap.phase_locked) {
        l->snap.n.phase_locks++;
    }
    l->snap.phase_locked = locked;
    l->snap.card_period = l->pll.period * 1e-9;
    if (!locked) {
        return next;
    }
    return phase_grid(&l->pll, next, l->s->phase_offset * 1e9);
}

/* With authentication on, a sample counts only with the card's MAC and a counter that advances
 * (a card powered up again is a new source, started later); lockstep's copy of the newest
 * sample (on_q8 answers it once more) changes nothing. Off: every sample is trusted. */
static int sample_trusted(struct loop *l, const lcm_recv_buf_t *rbuf,
                          const pendulum_q8_sample_t *m)
{
    switch (sender_check(&l->card, rbuf->data, rbuf->data_size, &SENDER_STAMP(*m),
                         os_mono_ns())) {
    case SENDER_OURS:
    case SENDER_AGAIN:
        return 1;
    case SENDER_FORGED:
        l->snap.cmdr.msgs_forged++;
        return 0;
    case SENDER_FOREIGN:
    case SENDER_REPLAYED:
        break;
    }
    l->snap.cmdr.msgs_replayed++;
    return 0;
}

static void on_q8(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct loop *l = user;
    pendulum_q8_sample_t m;
    (void)channel;
    const int64_t t0 = os_mono_ns();
    const int bad = pendulum_q8_sample_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0;
    l->tm.part_ns[LOOP_PART_DECODE] += (int32_t)(os_mono_ns() - t0);
    if (bad) {
        l->snap.n.msgs_malformed++;
        return;
    }
    if (!sample_trusted(l, rbuf, &m)) {
        return;
    }
    int64_t lost = 0;
    switch (plaus_check(&l->plc, &l->pls, m.seq, m.t_card, &lost)) {
    case PLAUS_OK:
        l->snap.n.samples_lost += lost;
        break;
    case PLAUS_REPEAT:
        /* Lockstep re-sends a sample it is still waiting on: answer it again, unless the
         * first copy is still to be handled in this same drain. */
        if (l->s->lockstep && !l->fresh) {
            l->fresh = 2;
        }
        return;
    case PLAUS_LATE:
        /* Overtaken on the way (a late datagram): older than what we have, dropped. */
        l->snap.n.samples_reordered++;
        return;
    case PLAUS_BAD:
    case PLAUS_UNCONFIRMED:
    case PLAUS_VERDICT_COUNT:
        /* Not (yet) the card's story: a forgery, or the first samples of a restarted card. */
        l->snap.n.samples_implausible++;
        if (l->s->lockstep && !l->fresh) {
            l->unconfirmed_seq = m.seq;
            l->fresh = 3;
        }
        return;
    case PLAUS_RESTART:
        /* The card's story started again near zero, confirmed: it was powered up again. */
        l->plant_restarted = 1;
        break;
    case PLAUS_JUMP:
        /* Another story, confirmed (after an outage): taken as it is. */
        break;
    }
    l->sample = m;
    l->sample_seq_seen = m.seq;
    l->fresh = 1;
    l->have_plant = 1;
    /* Arrival as the kernel stamped the datagram (SO_TIMESTAMPNS, lcm_rx.h: the wall clock,
     * turned into CLOCK_MONOTONIC with this drain's offset), not when this period got to it:
     * the age of the plant's silence must not be short by up to a period. */
    loop_sample_arrived(l, rbuf->recv_utime * 1000 + l->mono_minus_wall_ns);
    l->snap.n.samples_received++;
}

/* PENDULUM_FORCE carries our own commands back, and those of any other controller on the
 * bus: its source id and start say which (sense() decides who commands); the malformed are
 * counted. With authentication on, a force without a valid MAC is a forgery, not a rival. */
static void on_force_echo(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct loop *l = user;
    pendulum_force_cmd_t m;
    (void)channel;
    if (pendulum_force_cmd_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0) {
        l->snap.n.msgs_malformed++;
        return;
    }
    if (!auth_verify(&l->s->key, rbuf->data, rbuf->data_size)) {
        l->snap.cmdr.msgs_forged++;
        return;
    }
    if (cmdr_rivals_heard(&l->rivals, m.source_id, m.source_start, os_mono_ns())) {
        l->snap.cmdr.forces_foreign = l->rivals.foreign;
    }
}

/* A stall of seconds must not wrap the 32-bit figures into small or negative ones. */
static int32_t clamp_ns(int64_t ns)
{
    return ns > INT32_MAX ? INT32_MAX : ns < INT32_MIN ? INT32_MIN : (int32_t)ns;
}

struct loop *loop_init(const struct daemon_settings *s, struct loop_shared *sh, char *msg,
                       size_t msglen)
{
    struct loop *l = calloc(1, sizeof *l);
    if (!l) {
        snprintf(msg, msglen, "out of memory");
        return NULL;
    }
    l->s = s;
    l->sh = sh;
    l->sample_seq_seen = -1;
    l->answered_seq = -1;
    phase_init(&l->pll);
    l->use_age_ns = -1;
    l->force_seq = 0;
    l->rx.fd = -1;
    l->stop_fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    if (l->stop_fd < 0) {
        snprintf(msg, msglen, "eventfd: %s", strerror(errno));
        goto fail;
    }
    l->status_every = settings_status_every(s);
    plaus_config_default(&l->plc);
    plaus_init(&l->pls);
    /* Who this daemon is on PENDULUM_FORCE: a random id and its start, for its whole life. */
    int64_t id;
    if (cmdr_new_id(&id) != 0) {
        snprintf(msg, msglen, "getrandom: no source id");
        goto fail;
    }
    l->snap.cmdr.source_id = id;
    l->snap.cmdr.source_start = os_wall_us();
    cmdr_rivals_init(&l->rivals, id, l->snap.cmdr.source_start, s->commander_timeout);
    const struct sender_policy card = {.key = &s->key, .quiet_s = s->commander_timeout,
        .window_s = s->replay_window, .self_start_us = l->snap.cmdr.source_start, .newest_again = 1};
    sender_guard_init(&l->card, &card);
    /* The status side may publish before the first period: with who we are, already. */
    snapshot_write(&sh->snap, &l->snap);
    settings_sup_config(s, &l->supc);
    sup_init(&l->supc, &l->sup);

    struct ctl_config cc;
    settings_ctl_config(s, &cc);
    size_t n = ctl_memsize(&cc);
    /* 64-byte alignment: the solver's fixed-size Eigen blocks like it. */
    if (posix_memalign(&l->ctl_mem, 64, n) != 0) {
        l->ctl_mem = NULL;
        snprintf(msg, msglen, "cannot allocate %zu bytes for the controller", n);
        goto fail;
    }
    memset(l->ctl_mem, 0, n);
    const char *why = ctl_create(&cc, &s->model, l->ctl_mem, &l->ctl);
    if (why) {
        snprintf(msg, msglen, "controller: %s", why);
        goto fail;
    }
    why = est_init(&l->est, &s->est, &s->model);
    if (why) {
        snprintf(msg, msglen, "estimator: %s", why);
        goto fail;
    }
    est_disturbance(&l->est, &l->snap.dist_bias, &l->snap.dist_friction);
    l->planner = planner_init(&cc, l->ctl, s->period, s->lockstep, msg, msglen);
    if (!l->planner) {
        goto fail;
    }
    l->snap.n.retries_left = l->sup.retries_left;
    return l;

fail:
    loop_finalise(l);
    return NULL;
}

void loop_finalise(struct loop *l)
{
    if (!l) {
        return;
    }
    planner_finalise(l->planner);
    lcm_rx_close(&l->rx);
    if (l->stop_fd >= 0) {
        close(l->stop_fd);
    }
    if (l->lcm) {
        lcm_destroy(l->lcm);
    }
    free(l->ctl_mem);
    free(l);
}

/* Stamps, encodes (on the stack: the generated _publish() would malloc a buffer) and sends
 * one command; its sample-to-force latency when asked. */
static void send_force(lcm_t *lcm, const struct auth_key *key, struct loop_shared *sh,
                       struct sent_force *f)
{
    f->m.utime = os_wall_us();
    uint8_t buf[160];
    int len = pendulum_force_cmd_t_encode(buf, 0, sizeof buf, &f->m);
    if (len > 0) {
        auth_sign(key, buf, (size_t)len);
        lcm_publish(lcm, "PENDULUM_FORCE", buf, (unsigned)len);
    }
    if (f->measure) {
        const int32_t s2f = clamp_ns((f->m.utime - f->sample_utime) * 1000);
        latency_push(&sh->sample_to_force, &s2f);
    }
}

static void *sender_main(void *arg)
{
    struct sender *q = arg;
    for (;;) {
        while (sem_wait(&q->wake) != 0 && errno == EINTR) {
        }
        struct sent_force f;
        unsigned v;
        do {
            /* The loop writes a slot of some 100 bytes: a retry is rare and short. */
            v = atomic_load_explicit(&q->seq, memory_order_acquire);
            memcpy(&f, &q->item, sizeof f);
            atomic_thread_fence(memory_order_acquire);
        } while ((v & 1u) || atomic_load_explicit(&q->seq, memory_order_relaxed) != v);
        if (v != q->sent) {
            atomic_fetch_add_explicit(&q->superseded, (long)((v - q->sent) / 2u) - 1,
                                      memory_order_relaxed);
            q->sent = v;
            send_force(q->lcm, q->key, q->sh, &f);
        }
        if (atomic_load(&q->stop)) {
            return NULL;
        }
    }
}

/* The sender, started from the loop's thread so that it inherits its real-time priority.
 * @return 0, or -1 (the loop then sends inline). */
static int sender_start(struct loop *l)
{
    struct sender *q = &l->send;
    q->lcm = l->lcm;
    q->key = &l->s->key;
    q->sh = l->sh;
    if (sem_init(&q->wake, 0, 0) != 0) {
        return -1;
    }
    if (pthread_create(&q->thread, NULL, sender_main, q) != 0) {
        sem_destroy(&q->wake);
        return -1;
    }
    q->started = 1;
    return 0;
}

/* Sends what is queued and ends the sender: the loop's own last commands come after. */
static void sender_stop(struct loop *l)
{
    struct sender *q = &l->send;
    if (!q->started) {
        return;
    }
    atomic_store(&q->stop, 1);
    sem_post(&q->wake);
    pthread_join(q->thread, NULL);
    sem_destroy(&q->wake);
    q->started = 0;
}

static void publish_force_for(struct loop *l, int64_t sample_seq, double force, int enable)
{
    const int64_t t0 = os_mono_ns();
    struct sent_force f = {
        .m = {.seq = l->force_seq++,
              .sample_seq = sample_seq,
              .force = enable ? force : 0.0,
              .mode = (int8_t)l->sup.mode,
              .enable = (int8_t)enable,
              .source_id = l->snap.cmdr.source_id,
              .source_start = l->snap.cmdr.source_start},
        .sample_utime = l->sample.utime,
    };
    /* The first answer to a fresh sample while controlling: what the plant feels. */
    if (l->use_age_ns >= 0 && l->answered_seq != f.m.sample_seq &&
        (l->sup.mode == PENDULUM_CTRL_STATUS_T_MODE_SWINGUP ||
         l->sup.mode == PENDULUM_CTRL_STATUS_T_MODE_BALANCE)) {
        l->tm.sample_age_ns = clamp_ns(l->use_age_ns);
        f.measure = 1;
    }
    l->answered_seq = f.m.sample_seq;
    l->u_prev = f.m.force;
    struct sender *q = &l->send;
    if (q->started) {
        const unsigned v = atomic_load_explicit(&q->seq, memory_order_relaxed);
        atomic_store_explicit(&q->seq, v + 1, memory_order_relaxed);
        atomic_thread_fence(memory_order_release);
        memcpy(&q->item, &f, sizeof f);
        atomic_thread_fence(memory_order_release);
        atomic_store_explicit(&q->seq, v + 2, memory_order_release);
        sem_post(&q->wake);
    } else {
        send_force(l->lcm, &l->s->key, l->sh, &f);
    }
    l->tm.part_ns[LOOP_PART_PUBLISH] += (int32_t)(os_mono_ns() - t0);
}

static void publish_force(struct loop *l, double force, int enable)
{
    publish_force_for(l, l->sample_seq_seen, force, enable);
}

/* Handles every datagram the socket holds, without waiting; the newest sample is among them. */
static void drain(struct loop *l)
{
    const int64_t t0 = os_mono_ns();
    l->mono_minus_wall_ns = t0 - os_wall_us() * 1000;
    const int32_t decode0 = l->tm.part_ns[LOOP_PART_DECODE];
    lcm_rx_drain(&l->rx, t0 + DRAIN_LIMIT_NS);
    l->snap.n.rx = *lcm_rx_counters(&l->rx);
    l->tm.part_ns[LOOP_PART_TAKE] +=
        (int32_t)(os_mono_ns() - t0) - (l->tm.part_ns[LOOP_PART_DECODE] - decode0);
}

/* The newest sample's counters in SI, through the unwrapping of the 24-bit counters. */
static void decode_sample(struct loop *l, double *q1, double *q2)
{
    const int64_t t0 = os_mono_ns();
    const struct q8_config *q8 = &l->s->q8;
    *q1 = q8_cart_position(q8, q8_unwrap_step(&l->uw_cart, q8->counter_bits, l->sample.enc_cart)) +
          l->cart_offset;
    *q2 = q8_pend_angle(q8, q8_unwrap_step(&l->uw_pend, q8->counter_bits, l->sample.enc_pend));
    l->tm.part_ns[LOOP_PART_DECODE] += (int32_t)(os_mono_ns() - t0);
}

/* How a drive fault ended, as the bridge says (drive_status_t.RESET_*). */
static const char *drive_reset_words(int last_reset)
{
    switch (last_reset) {
    case PENDULUM_DRIVE_STATUS_T_RESET_OPERATOR: return "reset by the operator";
    case PENDULUM_DRIVE_STATUS_T_RESET_AUTO: return "reset automatically (bridge.auto_reset)";
    case PENDULUM_DRIVE_STATUS_T_RESET_LINK: return "the link recovered by itself";
    default: return "cleared";
    }
}

/* The drive link as the status side last took it (a copy kept when the writer is busy). */
static void sense_drive(struct loop *l, struct sup_input *in)
{
    const int was = l->drive.fault;
    drive_read(&l->sh->drive, &l->drive);
    in->drive_fault = l->drive.fault;
    in->drive_code = l->drive.code;
    in->drive_reason = l->drive.reason;
    in->drive_back = was && !l->drive.fault ? drive_reset_words(l->drive.last_reset) : NULL;
}

/* Sense: what came in since the last period (samples, drive, operator), as supervisor input. */
static void sense(struct loop *l, struct sup_input *in)
{
    memset(in, 0, sizeof *in);
    if (!l->fresh && l->have_plant) {
        l->snap.n.samples_stale++;
    }
    in->have_plant = l->have_plant;
    /* In lockstep the samples are the clock: a sample is never late. */
    in->sample_age = l->have_plant && !l->s->lockstep
                         ? fmax(0.0, (double)(os_mono_ns() - l->sample_arrival_ns) * 1e-9)
                         : 0.0;
    if (l->plant_restarted) {
        l->plant_restarted = 0;
        l->zeroed = 0;
        in->plant_restarted = 1;
    }
    struct loop_shared *sh = l->sh;
    sense_drive(l, in);
    const long long seen = atomic_load_explicit(&sh->drive_seen_ns, memory_order_relaxed);
    in->drive_age = seen ? (double)(os_mono_ns() - seen) * 1e-9 : INFINITY;
    /* Another controller that started earlier commands this bus: this one refuses. */
    const enum cmdr_role role = cmdr_rivals_role(&l->rivals, os_mono_ns());
    l->snap.cmdr.role = role;
    l->snap.cmdr.other_id = l->rivals.other_id;
    l->snap.cmdr.other_start = l->rivals.other_start;
    in->second_commander = atomic_load_explicit(&sh->second_commander, memory_order_relaxed) ||
                           role == CMDR_YIELDS;
    int command = 0;
    command_pop(&sh->commands, &command);
    in->command = (enum sup_command)command;
}

/* Counts to SI and the state estimate; the loop's time kept on the card's clock. */
static void estimate_sample(struct loop *l, struct sup_input *in);

static void estimate(struct loop *l, struct sup_input *in)
{
    const int64_t t0 = os_mono_ns();
    const int32_t decode0 = l->tm.part_ns[LOOP_PART_DECODE];
    estimate_sample(l, in);
    l->tm.part_ns[LOOP_PART_ESTIMATE] +=
        (int32_t)(os_mono_ns() - t0) - (l->tm.part_ns[LOOP_PART_DECODE] - decode0);
}

static void estimate_sample(struct loop *l, struct sup_input *in)
{
    const struct daemon_settings *s = l->s;
    const double Tc = s->period;
    double x[4] = {0.0, 0.0, 0.0, 0.0};
    l->use_age_ns = -1;
    if (!l->have_plant) {
        in->t = l->t;
        return;
    }
    /* The zero is the card's power-on: cart centred, rod hanging (q2 = pi). Without a fresh
     * sample the estimator only predicts, with the force it was given: a gap in the samples
     * does not freeze the estimate. */
    const int fresh = l->fresh != 0;
    l->fresh = 0;
    if (fresh && !s->lockstep) {
        l->use_age_ns = os_mono_ns() - l->sample_arrival_ns;
    }
    if (!l->zeroed) {
        q8_unwrap_reset(&l->uw_cart);
        q8_unwrap_reset(&l->uw_pend);
        decode_sample(l, &x[0], &x[1]);
        est_reset(&l->est, x);
        l->zeroed = 1;
        l->est_card = l->sample.t_card;
        l->card_to_loop = l->t - l->sample.t_card;
        l->snap.t_sample = l->sample.t_card;
    } else {
        /* The estimate lives on the card's clock, the plant's time: it is carried forward by
         * as much as the card's time advanced since it (one period, normally; a whole stall
         * of this process when the plant ran on; little when the plant stood still as well,
         * as a simulator on a stalled host does), under the force last sent for as long as
         * the drive holds a command, then none. Without a sample it predicts one period. */
        int64_t steps = 1;
        double h_last = Tc;
        if (fresh) {
            const double dt = l->sample.t_card - l->est_card;
            steps = llround(dt / Tc);
            steps = steps < 1 ? 1 : steps > GAP_PREDICT_MAX + 1 ? GAP_PREDICT_MAX + 1 : steps;
            /* The sample is corrected at the time it was taken: a card whose period does not
             * divide the loop's (500 Hz against 200 Hz, 2.5 samples a period) gives the newest
             * sample 4 and 6 ms apart by turns, and taken a period apart each, the rates swing
             * by the position's error over a period, every other period (the force chattered
             * by +-10 N). Off the grid by less than a nanosecond is on it. */
            h_last = dt - (double)(steps - 1) * Tc;
            h_last = fabs(h_last - Tc) < GRID_TOL || !(h_last > 0.0) ? Tc : h_last;
        }
        for (int64_t i = 0; i < steps; i++) {
            const double since_command = (double)(i + 1) * Tc;
            const double u = since_command <= s->force_hold + 1e-9 ? l->u_prev : 0.0;
            if (i < steps - 1 || !fresh) {
                est_update(&l->est, NAN, NAN, u, x);
            } else {
                double q1, q2;
                decode_sample(l, &q1, &q2);
                est_update_after(&l->est, h_last, q1, q2, u, x);
            }
        }
        if (fresh) {
            l->est_card = l->sample.t_card;
            l->snap.t_sample = l->sample.t_card;
            /* So does the reference's time: the loop's time is kept at the card's plus the
             * offset of the two at the zero. A jump between them (a stall of either process;
             * right after one, a sample from its start delivered first) is taken at once. In
             * phase with the card, the sample taken on time is the one latched the offset
             * before the wake-up, every period: its time is the loop's, taken whole. Free
             * running (or a sample late), the sampling phase wanders across a card period and
             * a small error is pulled in slowly, so that it adds no jitter. */
            const double err = l->sample.t_card + l->card_to_loop - l->t;
            const int on_time = l->snap.phase_locked &&
                                (double)l->use_age_ns <
                                    (s->phase_offset + 0.5 * l->snap.card_period) * 1e9;
            if (!s->lockstep) {
                l->t += fabs(err) > s->stale_timeout || on_time ? err : CARD_DRIFT_GAIN * err;
            }
        } else {
            l->est_card += Tc;
        }
    }
    memcpy(l->snap.x_est, x, sizeof x);
    memcpy(in->x, x, sizeof x);
    in->t = l->t;
    /* What the model does not know, fed forward from this period on (the estimator's). */
    est_disturbance(&l->est, &l->snap.dist_bias, &l->snap.dist_friction);
    ctl_set_disturbance(l->ctl, l->snap.dist_bias, l->snap.dist_friction);
}

/* An eventfd write never blocks (EFD_NONBLOCK; its counter cannot fill at this rate). */
static void wake_status(struct loop *l)
{
    if (l->sh->event_fd >= 0) {
        const uint64_t one = 1;
        ssize_t w = write(l->sh->event_fd, &one, sizeof one);
        (void)w;
    }
}

/* Lockstep runs as fast as the plant answers: at each status period of loop periods the
 * status side is woken and the loop waits (at most STATUS_WAIT_NS, counted as pacing like the
 * planner's wait) until it has published this snapshot, so that every status period gets its
 * PENDULUM_CTRL however loaded the host is. */
static void await_status(struct loop *l, int64_t slot)
{
    const int64_t t0 = os_mono_ns();
    wake_status(l);
    while (atomic_load_explicit(&l->sh->status_slot, memory_order_acquire) < slot &&
           !atomic_load_explicit(&l->sh->stop, memory_order_relaxed) &&
           os_mono_ns() - t0 < STATUS_WAIT_NS) {
        os_sleep_until(os_mono_ns() + 20000);
    }
    l->plan_wait_ns += os_mono_ns() - t0;
}

static void push_event(struct loop *l, int from_mode, int command)
{
    struct loop_event e = {
        .t = l->t,
        .period = l->snap.n.periods,
        .from_mode = from_mode,
        .to_mode = l->sup.mode,
        .fault_code = l->sup.fault_code,
        .command = command,
    };
    memcpy(e.reason, l->sup.reason, sizeof e.reason);
    if (event_push(&l->sh->events, &e) == 0) {
        wake_status(l);
    }
}

/* Supervise: the plan's progress and the last solve join the inputs; the supervisor decides. */
static void supervise(struct loop *l, struct sup_input *in, struct sup_output *out)
{
    in->plan = planner_poll(l->planner, l->t, &in->plan_status, &l->plan_wait_ns);
    in->last_control = l->last_control;
    in->solve_status = l->last_status;
    in->on_swingup = l->out.on_swingup;
    in->track_error = l->out.dx[1];
    sup_step(&l->supc, &l->sup, in, out);
    l->snap.n.swingups += out->swingup_started;
    l->snap.n.faults += out->fault_entered;
    l->snap.n.retries_left = l->sup.retries_left;
    if (out->event) {
        push_event(l, out->from_mode, in->command);
    }
}

/* The time the estimate stands for, on the loop's clock: the reference is read there, so that
 * the state and its reference are of one instant. In phase with the card, and in lockstep, the
 * loop's time itself; free-running, up to a card period off it (a sample taken between two
 * wake-ups), and the reference's rates times that would be an error of the state's. */
static double estimate_time(const struct loop *l)
{
    return l->zeroed ? l->est_card + l->card_to_loop : l->t;
}

/* The state a plan is made for: the estimate predicted over the lead under the zero force the
 * loop sends while it plans (the estimated bias and friction still act), in steps of at most
 * 1 ms of RK4 (a few us each). */
static void predict_for_plan(const struct loop *l, const double x[4], double lead, double xp[4])
{
    struct model_params m = l->s->model;
    m.fc = l->snap.dist_friction;
    memcpy(xp, x, 4 * sizeof *xp);
    const int steps = lead > 0.0 ? (int)ceil(lead / 0.001 - 1e-9) : 0;
    const double h = steps ? lead / steps : 0.0;
    for (int i = 0; i < steps; i++) {
        model_rk4_step(&m, xp, l->snap.dist_bias, h);
    }
}

/* Act: take over or drop the plan, post a new one, and send the force the supervisor chose. */
static void act(struct loop *l, const struct sup_input *in, const struct sup_output *out)
{
    if (in->plan == SUP_PLAN_READY && out->adopt_plan) {
        planner_adopt(l->planner, l->ctl);
    } else if (in->plan == SUP_PLAN_READY || in->plan == SUP_PLAN_FAILED) {
        planner_discard(l->planner);
    }
    if (out->set_cart_zero) {
        /* Homing found the cart's zero: the estimate moves with it, the samples from now on. */
        est_shift_cart(&l->est, out->cart_offset - l->cart_offset);
        l->cart_offset = out->cart_offset;
    }
    if (out->start_balance) {
        ctl_start_balance(l->ctl, in->x, estimate_time(l));
    }
    if (out->plan_request) {
        double xp[4];
        predict_for_plan(l, out->plan_x, out->plan_due - l->t, xp);
        /* The supervisor asks only after an IDLE poll: the worker is free. */
        planner_post(l->planner, xp, out->plan_due);
    }
    l->last_control = 0;
    l->snap.have_output = 0;
    switch (out->action) {
    case SUP_ACT_ZERO:
        publish_force(l, 0.0, 0);
        return;
    case SUP_ACT_MOVE:
        publish_force(l, out->force, 1);
        return;
    case SUP_ACT_CONTROL:
        break;
    }
    enum mpc_status st = ctl_step(l->ctl, estimate_time(l), in->x, &l->out);
    l->tm.part_ns[LOOP_PART_REFERENCE] = clamp_ns(l->out.ns_reference);
    l->tm.part_ns[LOOP_PART_JACOBIANS] = clamp_ns(l->out.ns_jacobians);
    l->tm.part_ns[LOOP_PART_SOLVE] = clamp_ns(l->out.ns_solve);
    if (st == MPC_OK && !isfinite(l->out.u)) {
        st = MPC_ERR_NONFINITE;
    }
    l->last_control = 1;
    l->last_status = st;
    if (st != MPC_OK) {
        /* No force from a failed solve; the supervisor goes to SAFE next period. */
        publish_force(l, 0.0, 0);
        return;
    }
    l->snap.out = l->out;
    l->snap.have_output = 1;
    publish_force(l, l->out.u, 1);
}

static void finish_period(struct loop *l)
{
    l->snap.mode = l->sup.mode;
    l->snap.fault_code = l->sup.fault_code;
    memcpy(l->snap.reason, l->sup.reason, sizeof l->snap.reason);
    l->snap.t = l->t;
    l->snap.n.periods++;
    if ((l->snap.n.periods & 15) == 0) {
        struct rusage ru;
        getrusage(RUSAGE_THREAD, &ru);
        l->snap.n.loop_page_faults =
            (ru.ru_minflt - l->ru0.ru_minflt) + (ru.ru_majflt - l->ru0.ru_majflt);
        l->snap.n.loop_allocations = l->alloc0 < 0 ? -1 : alloc_count_get() - l->alloc0;
        l->snap.n.forces_superseded =
            atomic_load_explicit(&l->send.superseded, memory_order_relaxed);
    }
    snapshot_write(&l->sh->snap, &l->snap);
    if (l->s->lockstep && l->snap.n.periods % l->status_every == 0) {
        await_status(l, l->snap.n.periods / l->status_every);
    }
    l->t += l->s->period;
}

/* One control period: the README's "Each period" list. */
static void period(struct loop *l)
{
    struct sup_input in;
    struct sup_output out;
    sense(l, &in);
    estimate(l, &in);
    supervise(l, &in, &out);
    act(l, &in, &out);
    finish_period(l);
}

/* The loop is about to run its periods: the daemon may tell systemd it is ready. */
static void start_counting(struct loop *l)
{
    atomic_store(&l->sh->ready, 1);
    getrusage(RUSAGE_THREAD, &l->ru0);
    l->alloc0 = alloc_count_get();
    alloc_count_watch(1);
}

/* Moves the loop's grid past `n` slots it could not run: they are counted as overruns, and
 * the loop's time keeps pace with the plant's, so that the reference is not followed late. */
static void skip_slots(struct loop *l, int64_t n)
{
    l->snap.n.overruns += n;
    l->t += (double)n * l->s->period;
}

/* In phase, the sample due by this wake-up may come a little late (its sender held up): it is
 * waited for, at most half a card period past the deadline, rather than a sample a whole card
 * period older taken. A bounded sleep like the deadline's. @return the time slept, ns. */
static int64_t wait_due_sample(struct loop *l, int64_t deadline)
{
    if (!l->snap.phase_locked) {
        return 0;
    }
    const double P = l->pll.period;
    const double due = (double)deadline - l->s->phase_offset * 1e9;
    const int64_t until = deadline + (int64_t)(0.5 * P);
    const int64_t t0 = os_mono_ns();
    int64_t now = t0;
    if (l->pll.at >= due - 0.5 * P) {
        return 0;
    }
    l->snap.n.sample_waits++;
    const int32_t work0 = l->tm.part_ns[LOOP_PART_TAKE] + l->tm.part_ns[LOOP_PART_DECODE];
    while (l->pll.at < due - 0.5 * P && now < until) {
        const int64_t left = until - now;
        const struct timespec ts = {.tv_sec = 0, .tv_nsec = (long)left};
        struct pollfd p = {.fd = lcm_rx_fd(&l->rx), .events = POLLIN};
        if (ppoll(&p, 1, &ts, NULL) > 0) {
            drain(l);
        }
        now = os_mono_ns();
    }
    /* Taking the sample when it comes is work, not the wait. */
    return now - t0 - (l->tm.part_ns[LOOP_PART_TAKE] + l->tm.part_ns[LOOP_PART_DECODE] - work0);
}

/* This period's figures start empty: no sample answered, no time spent. */
static void start_period(struct loop *l)
{
    memset(&l->tm, 0, sizeof l->tm);
    l->tm.sample_age_ns = -1;
}

static void run_realtime(struct loop *l)
{
    const int64_t Tc_ns = (int64_t)llround(l->s->period * 1e9);
    int64_t next = os_mono_ns() + Tc_ns;
    start_counting(l);
    while (!atomic_load_explicit(&l->sh->stop, memory_order_relaxed)) {
        os_sleep_until(next);
        const int64_t wake = os_mono_ns();
        const int64_t deadline = next;
        if (wake - next >= Tc_ns) {
            /* Woken a whole slot or more late (the machine stalled): run the slot we are in. */
            const int64_t late = (wake - next) / Tc_ns;
            skip_slots(l, late);
            next += late * Tc_ns;
        }
        atomic_fetch_add_explicit(&l->sh->heartbeat, 1, memory_order_relaxed);
        start_period(l);
        drain(l);
        const int64_t waited = wait_due_sample(l, deadline);
        period(l);
        const int64_t end = os_mono_ns();
        l->tm.latency_ns = clamp_ns(wake - deadline);
        /* The wait for a late sample is the loop's sleep, not its work. */
        l->tm.compute_ns = clamp_ns(end - wake - waited);
        timing_push(&l->sh->timing, &l->tm);
        next = align_deadline(l, next + Tc_ns, end);
        if (end > next) {
            /* Missed deadlines are counted, and the grid moves on rather than bursting. */
            const int64_t missed = (end - next) / Tc_ns + 1;
            skip_slots(l, missed);
            next += missed * Tc_ns;
        }
    }
}

static void run_lockstep(struct loop *l)
{
    const int fd = lcm_rx_fd(&l->rx);
    start_counting(l);
    while (!atomic_load_explicit(&l->sh->stop, memory_order_relaxed)) {
        /* In lockstep the samples are the clock: waiting for one is the loop's sleep. A stop
         * ends it at once (a campaign stops thousands of daemons), not at the next timeout. */
        struct pollfd p[2] = {{.fd = fd, .events = POLLIN}, {.fd = l->stop_fd, .events = POLLIN}};
        int r = poll(p, 2, 50);
        atomic_fetch_add_explicit(&l->sh->heartbeat, 1, memory_order_relaxed);
        if (r <= 0 || !(p[0].revents & POLLIN)) {
            continue;
        }
        const int64_t wake = os_mono_ns();
        start_period(l);
        /* One message a pass, no drain: each sample gets a period of its own, so that the
         * answers are a function of the samples alone and not of how many arrived together
         * (a simulator waits for each answer; a log player does not). */
        lcm_rx_handle_one(&l->rx);
        l->snap.n.rx = *lcm_rx_counters(&l->rx);
        l->tm.part_ns[LOOP_PART_TAKE] =
            clamp_ns(os_mono_ns() - wake) - l->tm.part_ns[LOOP_PART_DECODE];
        if (l->fresh == 3) {
            /* A sample the plausibility check holds: zero force, so that a simulator waiting
             * on it goes on (a restarted one confirms its story with the samples that follow);
             * no period is run on it. */
            publish_force_for(l, l->unconfirmed_seq, 0.0, 0);
            l->fresh = 0;
            continue;
        }
        if (l->fresh == 2) {
            /* The simulator repeated a sample it waits on: send the same answer again. */
            publish_force(l, l->u_prev, l->u_prev != 0.0);
            l->fresh = 0;
            continue;
        }
        if (!l->fresh) {
            continue;
        }
        /* The card's clock is the time: a sample lost on the way does not slow it down. */
        l->t = l->sample.t_card;
        period(l);
        /* The wait for a plan due in this period is lockstep's pacing, not the loop's work. */
        l->tm.latency_ns = 0;
        l->tm.compute_ns = clamp_ns(os_mono_ns() - wake - l->plan_wait_ns);
        l->plan_wait_ns = 0;
        timing_push(&l->sh->timing, &l->tm);
    }
}

void loop_stop(struct loop *l)
{
    atomic_store(&l->sh->stop, 1);
    const uint64_t one = 1;
    /* Non-blocking, and read by no one: one write is all it takes to end the wait. */
    ssize_t w = write(l->stop_fd, &one, sizeof one);
    (void)w;
}

int loop_run(struct loop *l)
{
    l->lcm = lcm_create(l->s->lcm_url[0] ? l->s->lcm_url : NULL);
    const char *why = l->lcm ? lcm_rx_open(&l->rx, l->s->lcm_url) : "lcm_create failed";
    if (why) {
        snprintf(l->sh->rx_error, sizeof l->sh->rx_error, "%s", why);
        atomic_store(&l->sh->exited, 1);
        return -1;
    }
    lcm_rx_subscribe(&l->rx, "PENDULUM_Q8", MSG_Q8_SAMPLE, on_q8, l);
    lcm_rx_subscribe(&l->rx, "PENDULUM_FORCE", MSG_FORCE_CMD, on_force_echo, l);

    if (l->s->lockstep) {
        run_lockstep(l);
    } else {
        /* Without its sender the loop sends inline, as in lockstep. */
        if (l->s->publish_thread && sender_start(l) != 0) {
            l->snap.n.sender_failed = 1;
        }
        run_realtime(l);
        sender_stop(l);
    }

    /* The last command on the bus is zero, twice in case one datagram is lost. */
    struct sup_output out;
    const int from = l->sup.mode;
    sup_stop(&l->sup, "stopped by signal", &out);
    push_event(l, from, 0);
    publish_force(l, 0.0, 0);
    publish_force(l, 0.0, 0);
    finish_period(l);
    atomic_store(&l->sh->exited, 1);
    return 0;
}
