#include "loop.h"

#include <lcm/lcm.h>
#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <unistd.h>

#include "pendulum/alloc_count.h"
#include "pendulum/estimator.h"
#include "pendulum/lcm_rx.h"
#include "pendulum/os.h"
#include "pendulum/q8.h"
#include "plausible.h"
#include "planner.h"
#include "supervisor.h"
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
/* How much of a small error against the card's clock the loop's time takes up per period. */
#define CARD_DRIFT_GAIN 0.01

struct loop {
    const struct daemon_settings *s;
    struct loop_shared *sh;
    lcm_t *lcm;                  /* publishing only: it opens no receive socket, no thread */
    struct lcm_rx rx;            /* PENDULUM_Q8, PENDULUM_FORCE: bounded, preallocated */
    struct ctl *ctl;
    void *ctl_mem;
    struct est est;
    struct planner *planner;

    /* The newest sample, filled by the LCM handler. */
    pendulum_q8_sample_t sample;
    int64_t sample_seq_seen;     /* newest seq handled; -1 none */
    int fresh;                   /* a new sample arrived since the last period */
    int64_t last_sample_us;      /* wall-clock arrival of the newest sample (liblcm's stamp) */
    int plant_restarted;         /* the card's story started again from zero (plausible.h) */
    int have_plant;
    int64_t unconfirmed_seq;     /* lockstep: a sample held by the plausibility check */
    struct plaus_config plc;
    struct plaus_state pls;

    /* Encoder zeroing and unwrapping. */
    struct q8_unwrap uw_cart, uw_pend;
    int zeroed;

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

    struct loop_snapshot snap;
    struct ctl_output out;       /* the last solve */
    int last_control;            /* the last period solved on the active reference */
    enum mpc_status last_status; /* ... with this status */
    struct rusage ru0;
    int64_t alloc0;
};

static void on_q8(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct loop *l = user;
    pendulum_q8_sample_t m;
    (void)channel;
    if (pendulum_q8_sample_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0) {
        l->snap.n.msgs_malformed++;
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
    /* Arrival as liblcm's receive thread stamped it, not when this period got to it: the age
     * of the plant's silence must not be short by up to a period. (A wall-clock step can make a
     * gap look longer; control then resumes along the same reference.) */
    l->last_sample_us = rbuf->recv_utime;
    l->snap.n.samples_received++;
}

/* Messages on the channels we publish ourselves, or that others send us by mistake, are
 * only decoded to count the malformed ones. */
static void on_force_echo(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct loop *l = user;
    pendulum_force_cmd_t m;
    (void)channel;
    if (pendulum_force_cmd_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0) {
        l->snap.n.msgs_malformed++;
    }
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
    l->force_seq = 0;
    l->rx.fd = -1;
    l->status_every = (int64_t)(1.0 / (s->status_rate * s->period) + 0.5);
    plaus_config_default(&l->plc);
    plaus_init(&l->pls);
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
    if (l->lcm) {
        lcm_destroy(l->lcm);
    }
    free(l->ctl_mem);
    free(l);
}

static void publish_force_for(struct loop *l, int64_t sample_seq, double force, int enable)
{
    pendulum_force_cmd_t m = {
        .utime = os_wall_us(),
        .seq = l->force_seq++,
        .sample_seq = sample_seq,
        .force = enable ? force : 0.0,
        .mode = (int8_t)l->sup.mode,
        .enable = (int8_t)enable,
    };
    /* Encoded on the stack: the generated _publish() would malloc a buffer. */
    uint8_t buf[128];
    int len = pendulum_force_cmd_t_encode(buf, 0, sizeof buf, &m);
    if (len > 0) {
        lcm_publish(l->lcm, "PENDULUM_FORCE", buf, (unsigned)len);
    }
    l->u_prev = m.force;
}

static void publish_force(struct loop *l, double force, int enable)
{
    publish_force_for(l, l->sample_seq_seen, force, enable);
}

/* Handles every datagram the socket holds, without waiting; the newest sample is among them. */
static void drain(struct loop *l)
{
    lcm_rx_drain(&l->rx, os_mono_ns() + DRAIN_LIMIT_NS);
    l->snap.n.rx = *lcm_rx_counters(&l->rx);
}

/* The newest sample's counters in SI, through the unwrapping of the 24-bit counters. */
static void decode_sample(struct loop *l, double *q1, double *q2)
{
    const struct q8_config *q8 = &l->s->q8;
    *q1 = q8_cart_position(q8, q8_unwrap_step(&l->uw_cart, q8->counter_bits, l->sample.enc_cart));
    *q2 = q8_pend_angle(q8, q8_unwrap_step(&l->uw_pend, q8->counter_bits, l->sample.enc_pend));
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
                         ? fmax(0.0, (double)(os_wall_us() - l->last_sample_us) * 1e-6)
                         : 0.0;
    if (l->plant_restarted) {
        l->plant_restarted = 0;
        l->zeroed = 0;
        in->plant_restarted = 1;
    }
    struct loop_shared *sh = l->sh;
    in->drive_fault = atomic_load_explicit(&sh->drive_fault, memory_order_relaxed);
    in->drive_code = atomic_load_explicit(&sh->drive_code, memory_order_relaxed);
    const long long seen = atomic_load_explicit(&sh->drive_seen_ns, memory_order_relaxed);
    in->drive_age = seen ? (double)(os_mono_ns() - seen) * 1e-9 : INFINITY;
    in->second_commander = atomic_load_explicit(&sh->second_commander, memory_order_relaxed);
    in->command = (enum sup_command)command_pop(&sh->commands);
}

/* Counts to SI and the state estimate; the loop's time kept on the card's clock. */
static void estimate(struct loop *l, struct sup_input *in)
{
    const struct daemon_settings *s = l->s;
    const double Tc = s->period;
    double x[4] = {0.0, 0.0, 0.0, 0.0};
    if (!l->have_plant) {
        in->t = l->t;
        return;
    }
    /* The zero is the card's power-on: cart centred, rod hanging (q2 = pi). Without a fresh
     * sample the estimator only predicts, with the force it was given: a gap in the samples
     * does not freeze the estimate. */
    const int fresh = l->fresh != 0;
    l->fresh = 0;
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
        if (fresh) {
            steps = llround((l->sample.t_card - l->est_card) / Tc);
            steps = steps < 1 ? 1 : steps > GAP_PREDICT_MAX + 1 ? GAP_PREDICT_MAX + 1 : steps;
        }
        for (int64_t i = 0; i < steps; i++) {
            const double since_command = (double)(i + 1) * Tc;
            const double u = since_command <= s->force_hold + 1e-9 ? l->u_prev : 0.0;
            if (i < steps - 1 || !fresh) {
                est_update(&l->est, NAN, NAN, u, x);
            } else {
                double q1, q2;
                decode_sample(l, &q1, &q2);
                est_update(&l->est, q1, q2, u, x);
            }
        }
        if (fresh) {
            l->est_card = l->sample.t_card;
            l->snap.t_sample = l->sample.t_card;
            /* So does the reference's time: the loop's time is kept at the card's plus the
             * offset of the two at the zero. A jump between them (a stall of either process;
             * right after one, a sample from its start delivered first) is taken at once; a
             * smaller error (the sampling phase, what is left of a stall, a drift of the
             * card's clock) is pulled in slowly, so that the sampling phase adds no jitter. */
            const double err = l->sample.t_card + l->card_to_loop - l->t;
            if (!s->lockstep) {
                l->t += fabs(err) > s->stale_timeout ? err : CARD_DRIFT_GAIN * err;
            }
        } else {
            l->est_card += Tc;
        }
    }
    memcpy(l->snap.x_est, x, sizeof x);
    memcpy(in->x, x, sizeof x);
    in->t = l->t;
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

/* The state a plan is made for: the estimate predicted over the lead under the zero force the
 * loop sends while it plans, in steps of at most 1 ms of RK4 (a few us each). */
static void predict_for_plan(const struct loop *l, const double x[4], double lead, double xp[4])
{
    memcpy(xp, x, 4 * sizeof *xp);
    const int steps = lead > 0.0 ? (int)ceil(lead / 0.001 - 1e-9) : 0;
    const double h = steps ? lead / steps : 0.0;
    for (int i = 0; i < steps; i++) {
        model_rk4_step(&l->s->model, xp, 0.0, h);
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
    case SUP_ACT_HOME:
        publish_force(l, out->force, 1);
        return;
    case SUP_ACT_CONTROL:
        break;
    }
    enum mpc_status st = ctl_step(l->ctl, l->t, in->x, &l->out);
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
    }
    snapshot_write(&l->sh->snap, &l->snap);
    if (l->s->lockstep && l->status_every > 0 && l->snap.n.periods % l->status_every == 0) {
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

/* A stall of seconds must not wrap the 32-bit figures into small or negative ones. */
static int32_t clamp_ns(int64_t ns)
{
    return ns > INT32_MAX ? INT32_MAX : ns < INT32_MIN ? INT32_MIN : (int32_t)ns;
}

/* Moves the loop's grid past `n` slots it could not run: they are counted as overruns, and
 * the loop's time keeps pace with the plant's, so that the reference is not followed late. */
static void skip_slots(struct loop *l, int64_t n)
{
    l->snap.n.overruns += n;
    l->t += (double)n * l->s->period;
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
        drain(l);
        period(l);
        const int64_t end = os_mono_ns();
        struct timing tm = {.latency_ns = clamp_ns(wake - deadline),
                            .compute_ns = clamp_ns(end - wake)};
        timing_push(&l->sh->timing, tm);
        next += Tc_ns;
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
        struct pollfd p = {.fd = fd, .events = POLLIN};
        /* In lockstep the samples are the clock: waiting for one is the loop's sleep. */
        int r = poll(&p, 1, 50);
        atomic_fetch_add_explicit(&l->sh->heartbeat, 1, memory_order_relaxed);
        if (r <= 0) {
            continue;
        }
        const int64_t wake = os_mono_ns();
        /* One message a pass, no drain: each sample gets a period of its own, so that the
         * answers are a function of the samples alone and not of how many arrived together
         * (a simulator waits for each answer; a log player does not). */
        lcm_rx_handle_one(&l->rx);
        l->snap.n.rx = *lcm_rx_counters(&l->rx);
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
        struct timing tm = {.latency_ns = 0,
                            .compute_ns = clamp_ns(os_mono_ns() - wake - l->plan_wait_ns)};
        l->plan_wait_ns = 0;
        timing_push(&l->sh->timing, tm);
    }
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
        run_realtime(l);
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
