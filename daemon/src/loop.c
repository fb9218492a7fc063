#include "loop.h"

#include <lcm/lcm.h>
#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>

#include "pendulum/alloc_count.h"
#include "pendulum/estimator.h"
#include "pendulum/os.h"
#include "pendulum/q8.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_force_cmd_t.h"
#include "pendulum_q8_sample_t.h"

/* At most this many queued LCM messages are handled in one period: bounded work. */
#define DRAIN_MAX 64
/* A sequence number that goes back is a card powered up again only if it starts near zero;
 * otherwise it is a datagram overtaken on the way. */
#define RESTART_SEQ_MAX 1000
#define RESTART_CARD_TIME 1.0
/* After a gap the estimate is carried across at most this many periods of the plant's time
 * (0.2 s at 200 Hz): bounded work in the period that follows. */
#define GAP_PREDICT_MAX 40
/* How much of a small error against the card's clock the loop's time takes up per period. */
#define CARD_DRIFT_GAIN 0.01

struct loop {
    const struct daemon_settings *s;
    struct loop_shared *sh;
    lcm_t *lcm;
    struct ctl *ctl;
    void *ctl_mem;
    struct est est;

    /* The newest sample, filled by the LCM handler. */
    pendulum_q8_sample_t sample;
    int64_t sample_seq_seen;     /* newest seq handled; -1 none */
    int fresh;                   /* a new sample arrived since the last period */
    int64_t last_sample_us;      /* wall-clock arrival of the newest sample (liblcm's stamp) */
    int plant_restarted;         /* the sample sequence went backwards */
    int have_plant;

    /* Encoder zeroing and unwrapping. */
    struct q8_unwrap uw_cart, uw_pend;
    int zeroed;

    /* Supervisor. */
    int mode;
    int fault_code;
    char reason[128];
    double rest_time;            /* s the plant has been at rest */
    double clear_time;           /* s the cause of SAFE has been gone */
    double safe_time;            /* s in SAFE */
    int resume_mode;             /* mode before a gap in the samples began, 0: none */
    double outage_start;         /* loop time the gap began, s */
    double t;                    /* loop time, s: Tc a period, kept on the card's clock */
    double est_card;             /* the card's time the estimate stands for, s */
    double card_to_loop;         /* loop time minus card time at the zero, s */
    double u_prev;               /* force sent last period */
    int64_t force_seq;

    struct loop_snapshot snap;
    struct ctl_output out;
    int out_valid;               /* `out` is from the last period's solve on this reference */
    struct rusage ru0;
    int64_t alloc0;
};

static void set_mode(struct loop *l, int mode, int fault_code, const char *reason)
{
    if (mode == PENDULUM_CTRL_STATUS_T_MODE_SAFE || mode == PENDULUM_CTRL_STATUS_T_MODE_FAULT) {
        if (l->mode != mode) {
            l->snap.n.faults++;
        }
    }
    l->mode = mode;
    l->fault_code = fault_code;
    snprintf(l->reason, sizeof l->reason, "%s", reason);
    l->rest_time = 0.0;
    l->clear_time = 0.0;
    l->safe_time = 0.0;
    l->out_valid = 0;
}

static void on_q8(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct loop *l = user;
    pendulum_q8_sample_t m;
    (void)channel;
    if (pendulum_q8_sample_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0) {
        l->snap.n.msgs_malformed++;
        return;
    }
    if (l->sample_seq_seen >= 0 && m.seq <= l->sample_seq_seen) {
        if (m.seq == l->sample_seq_seen) {
            /* Lockstep re-sends a sample it is still waiting on: answer it again, unless the
             * first copy is still to be handled in this same drain. */
            if (l->s->lockstep && !l->fresh) {
                l->fresh = 2;
            }
            return;
        }
        if (m.seq > RESTART_SEQ_MAX && m.t_card > RESTART_CARD_TIME) {
            /* Overtaken on the way (a late datagram): older than what we have, dropped. */
            l->snap.n.samples_reordered++;
            return;
        }
        /* The sequence started again near zero: the card was powered up again. */
        l->plant_restarted = 1;
    } else if (l->sample_seq_seen >= 0 && m.seq > l->sample_seq_seen + 1) {
        l->snap.n.samples_lost += m.seq - l->sample_seq_seen - 1;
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
    l->mode = PENDULUM_CTRL_STATUS_T_MODE_WAITING;
    snprintf(l->reason, sizeof l->reason, "waiting for the first Q8 sample");

    struct ctl_config cc;
    settings_ctl_config(s, &cc);
    size_t n = ctl_memsize(&cc);
    /* 64-byte alignment: the solver's fixed-size Eigen blocks like it. */
    if (posix_memalign(&l->ctl_mem, 64, n) != 0) {
        snprintf(msg, msglen, "cannot allocate %zu bytes for the controller", n);
        free(l);
        return NULL;
    }
    memset(l->ctl_mem, 0, n);
    const char *why = ctl_create(&cc, &s->model, l->ctl_mem, &l->ctl);
    if (why) {
        snprintf(msg, msglen, "controller: %s", why);
        free(l->ctl_mem);
        free(l);
        return NULL;
    }
    why = est_init(&l->est, &s->est, &s->model);
    if (why) {
        snprintf(msg, msglen, "estimator: %s", why);
        free(l->ctl_mem);
        free(l);
        return NULL;
    }
    l->snap.n.retries_left = s->max_retries;
    return l;
}

void loop_finalise(struct loop *l)
{
    if (!l) {
        return;
    }
    if (l->lcm) {
        lcm_destroy(l->lcm);
    }
    free(l->ctl_mem);
    free(l);
}

static void publish_force(struct loop *l, double force, int enable)
{
    pendulum_force_cmd_t m = {
        .utime = os_wall_us(),
        .seq = l->force_seq++,
        .sample_seq = l->sample_seq_seen,
        .force = enable ? force : 0.0,
        .mode = (int8_t)l->mode,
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

/* Handles what LCM has queued, without waiting. */
static void drain(struct loop *l)
{
    int fd = lcm_get_fileno(l->lcm);
    for (int i = 0; i < DRAIN_MAX; i++) {
        struct pollfd p = {.fd = fd, .events = POLLIN};
        if (poll(&p, 1, 0) <= 0 || !(p.revents & POLLIN)) {
            return;
        }
        lcm_handle(l->lcm);
    }
}

static int state_valid(const struct loop *l, const double x[4])
{
    for (int i = 0; i < 4; i++) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return fabs(x[3]) < l->s->max_rate && fabs(x[2]) < 50.0;
}

/* The newest sample's counters in SI, through the unwrapping of the 24-bit counters. */
static void decode_sample(struct loop *l, double *q1, double *q2)
{
    const struct q8_config *q8 = &l->s->q8;
    *q1 = q8_cart_position(q8, q8_unwrap_step(&l->uw_cart, q8->counter_bits, l->sample.enc_cart));
    *q2 = q8_pend_angle(q8, q8_unwrap_step(&l->uw_pend, q8->counter_bits, l->sample.enc_pend));
}

/* Starts a swing-up from the estimated state; on an infeasible reference, SAFE. */
static void begin_swingup(struct loop *l, const double x[4])
{
    enum ref_status rs = ctl_start_swingup(l->ctl, x, l->t);
    l->snap.n.swingups++;
    l->out_valid = 0;
    if (rs != REF_OK) {
        char why[128];
        snprintf(why, sizeof why, "no feasible swing-up reference: %s", ref_status_name(rs));
        set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_SAFE, PENDULUM_CTRL_STATUS_T_FAULT_REFERENCE, why);
        return;
    }
    set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_SWINGUP, 0, "");
}

/* One control period. Returns the force to send and whether the drive may apply it. */
static double period(struct loop *l, int *enable)
{
    const struct daemon_settings *s = l->s;
    const double Tc = s->period;
    double x[4];
    *enable = 0;
    l->snap.have_output = 0;

    if (!l->fresh && l->have_plant) {
        l->snap.n.samples_stale++;
    }
    const double age =
        l->have_plant ? fmax(0.0, (double)(os_wall_us() - l->last_sample_us) * 1e-6) : INFINITY;
    if (l->plant_restarted) {
        l->plant_restarted = 0;
        l->zeroed = 0;
        l->resume_mode = 0;
        /* A FAULT stays a FAULT: only a restart of the daemon clears it. */
        if (l->mode != PENDULUM_CTRL_STATUS_T_MODE_FAULT) {
            set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_WAITING, 0,
                     "the plant restarted: zeroing again");
        }
    }
    if (!l->have_plant) {
        return 0.0;
    }

    /* Counts to SI. The zero is the card's power-on: cart centred, rod hanging (q2 = pi).
     * Without a fresh sample the estimator only predicts, with the force it was given: a gap
     * in the samples does not freeze the estimate. */
    const int fresh = l->fresh != 0;
    l->fresh = 0;
    if (!l->zeroed) {
        q8_unwrap_reset(&l->uw_cart);
        q8_unwrap_reset(&l->uw_pend);
        x[2] = x[3] = 0.0;
        decode_sample(l, &x[0], &x[1]);
        est_reset(&l->est, x);
        l->zeroed = 1;
        l->rest_time = 0.0;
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

    if (age > s->stale_timeout && !s->lockstep) {
        if (l->mode != PENDULUM_CTRL_STATUS_T_MODE_FAULT &&
            l->mode != PENDULUM_CTRL_STATUS_T_MODE_WAITING) {
            char why[128];
            snprintf(why, sizeof why, "no Q8 sample for %.0f ms", age * 1e3);
            const int was = l->mode;
            set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_WAITING,
                     PENDULUM_CTRL_STATUS_T_FAULT_STALE_SAMPLES, why);
            if (was == PENDULUM_CTRL_STATUS_T_MODE_SWINGUP ||
                was == PENDULUM_CTRL_STATUS_T_MODE_BALANCE ||
                was == PENDULUM_CTRL_STATUS_T_MODE_SAFE) {
                l->resume_mode = was;
                l->outage_start = l->t;
            }
        }
        return 0.0;
    }
    /* Samples are back on the same plant (a restarted one is zeroed again and started from
     * rest). After a short gap control carries on along the same reference. After a longer
     * one, or a gap in SAFE, the rod may be anywhere and swinging (a lightly damped rod takes
     * minutes to come to rest): SAFE's recovery, a new swing-up from where it is. */
    if (l->resume_mode && l->mode == PENDULUM_CTRL_STATUS_T_MODE_WAITING && l->zeroed) {
        const double gap = l->t - l->outage_start;
        if (l->resume_mode != PENDULUM_CTRL_STATUS_T_MODE_SAFE && gap <= s->resume_window) {
            set_mode(l, l->resume_mode, 0, "samples back after a short gap");
        } else {
            char why[128];
            snprintf(why, sizeof why, "samples back after %.0f ms: starting again from here",
                     gap * 1e3);
            set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_SAFE, PENDULUM_CTRL_STATUS_T_FAULT_STALE_SAMPLES,
                     why);
        }
        l->resume_mode = 0;
    }

    const int drive_fault = atomic_load_explicit(&l->sh->drive_fault, memory_order_relaxed);
    const int valid = state_valid(l, x);
    const int at_rest = valid && fabs(x[2]) < s->rest_rate && fabs(x[3]) < s->rest_rate;
    l->rest_time = at_rest ? l->rest_time + Tc : 0.0;

    switch (l->mode) {
    case PENDULUM_CTRL_STATUS_T_MODE_WAITING:
        if (l->rest_time >= s->settle_time) {
            begin_swingup(l, x);
        }
        break;
    case PENDULUM_CTRL_STATUS_T_MODE_SAFE: {
        /* Recover once the cause has been gone for settle_time: a new swing-up from wherever the
         * rod is (a lightly damped rod would take minutes to come to rest). A cart left near an
         * end of the track does not come back by itself: after settle_time of zero force it is
         * homed, slowly and with a small force, and the track limit clears with 5 cm of
         * hysteresis so that the cart is not caught at the edge again. */
        const int cause_gone = valid && !drive_fault;
        const int centred = fabs(x[0]) < s->track_limit - 0.05;
        l->safe_time += Tc;
        l->clear_time = cause_gone && centred ? l->clear_time + Tc : 0.0;
        if (cause_gone && !centred && l->safe_time >= s->settle_time) {
            snprintf(l->reason, sizeof l->reason, "homing the cart from %.3f m", x[0]);
            *enable = s->homing_force > 0.0;
            /* A slow PD towards the centre (about 1 s), at most homing_force. */
            return fmax(-s->homing_force, fmin(s->homing_force, -30.0 * x[0] - 25.0 * x[2]));
        }
        if (l->clear_time >= s->settle_time) {
            if (l->snap.n.retries_left <= 0) {
                set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_FAULT, l->fault_code,
                         "automatic retries used up: restart the daemon");
            } else {
                l->snap.n.retries_left--;
                begin_swingup(l, x);
            }
        }
        break;
    }
    case PENDULUM_CTRL_STATUS_T_MODE_SWINGUP:
    case PENDULUM_CTRL_STATUS_T_MODE_BALANCE:
        break;
    default:
        break;
    }
    if (l->mode != PENDULUM_CTRL_STATUS_T_MODE_SWINGUP &&
        l->mode != PENDULUM_CTRL_STATUS_T_MODE_BALANCE) {
        return 0.0;
    }

    /* Conditions that cut the force at once. */
    char why[128];
    if (!valid) {
        set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_SAFE, PENDULUM_CTRL_STATUS_T_FAULT_BAD_STATE,
                 "impossible state estimate (NaN, infinite or too fast)");
        return 0.0;
    }
    if (fabs(x[0]) > s->track_limit) {
        snprintf(why, sizeof why, "cart at %.3f m, beyond the track limit %.3f m", x[0],
                 s->track_limit);
        set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_SAFE, PENDULUM_CTRL_STATUS_T_FAULT_TRACK_LIMIT, why);
        return 0.0;
    }
    if (drive_fault) {
        snprintf(why, sizeof why, "the drive reports a fault (error code 0x%04x)",
                 atomic_load_explicit(&l->sh->drive_code, memory_order_relaxed) & 0xffff);
        set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_SAFE, PENDULUM_CTRL_STATUS_T_FAULT_DRIVE, why);
        return 0.0;
    }
    /* Fallen while balancing, or far off the swing-up reference: a new reference from here. */
    if (l->mode == PENDULUM_CTRL_STATUS_T_MODE_BALANCE &&
        fabs(model_wrap_angle(x[1])) > s->fall_angle) {
        begin_swingup(l, x);
    } else if (l->mode == PENDULUM_CTRL_STATUS_T_MODE_SWINGUP && l->out_valid &&
               fabs(l->out.dx[1]) > s->track_error_max) {
        begin_swingup(l, x);
    }
    if (l->mode != PENDULUM_CTRL_STATUS_T_MODE_SWINGUP &&
        l->mode != PENDULUM_CTRL_STATUS_T_MODE_BALANCE) {
        return 0.0;
    }

    enum mpc_status st = ctl_step(l->ctl, l->t, x, &l->out);
    if (st != MPC_OK || !isfinite(l->out.u)) {
        snprintf(why, sizeof why, "predictive control solve failed: %s", mpc_status_name(st));
        set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_SAFE, PENDULUM_CTRL_STATUS_T_FAULT_SOLVER, why);
        return 0.0;
    }
    l->snap.out = l->out;
    l->snap.have_output = 1;
    l->out_valid = 1;
    if (l->mode == PENDULUM_CTRL_STATUS_T_MODE_SWINGUP && !l->out.on_swingup) {
        set_mode(l, PENDULUM_CTRL_STATUS_T_MODE_BALANCE, 0, "");
    }
    *enable = 1;
    return l->out.u;
}

static void finish_period(struct loop *l)
{
    l->snap.mode = l->mode;
    l->snap.fault_code = l->fault_code;
    memcpy(l->snap.reason, l->reason, sizeof l->reason);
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
    l->t += l->s->period;
}

static void run_period(struct loop *l)
{
    int enable;
    double u = period(l, &enable);
    publish_force(l, u, enable);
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
        run_period(l);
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
    const int fd = lcm_get_fileno(l->lcm);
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
        lcm_handle(l->lcm);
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
        run_period(l);
        struct timing tm = {.latency_ns = 0, .compute_ns = clamp_ns(os_mono_ns() - wake)};
        timing_push(&l->sh->timing, tm);
    }
}

int loop_run(struct loop *l)
{
    l->lcm = lcm_create(l->s->lcm_url[0] ? l->s->lcm_url : NULL);
    if (!l->lcm) {
        atomic_store(&l->sh->exited, 1);
        return -1;
    }
    lcm_subscribe(l->lcm, "PENDULUM_Q8", on_q8, l);
    lcm_subscribe(l->lcm, "PENDULUM_FORCE", on_force_echo, l);

    if (l->s->lockstep) {
        run_lockstep(l);
    } else {
        run_realtime(l);
    }

    /* The last command on the bus is zero, twice in case one datagram is lost. */
    l->mode = PENDULUM_CTRL_STATUS_T_MODE_STOPPED;
    snprintf(l->reason, sizeof l->reason, "stopped by signal");
    publish_force(l, 0.0, 0);
    publish_force(l, 0.0, 0);
    finish_period(l);
    atomic_store(&l->sh->exited, 1);
    return 0;
}
