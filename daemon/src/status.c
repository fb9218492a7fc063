#include "status.h"

#include <math.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include "pendulum/commander.h"
#include "pendulum/msg_guard.h"
#include "pendulum/opcmd.h"
#include "pendulum/os.h"
#include "pendulum/sender.h"
#include "pendulum/summary.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_ctrl_event_t.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_operator_cmd_t.h"

/* A drain of the status socket hands the thread back after this long, to publish events. */
#define STATUS_DRAIN_NS 20000000

/* Indexed by ctrl_status_t.MODE_*. */
static const char *const mode_names[] = {"WAITING", "SWINGUP", "BALANCE", "SAFE", "FAULT",
                                         "STOPPED", "HOMING"};
#define N_MODES ((int)(sizeof mode_names / sizeof mode_names[0]))

/* The summary's names of the compute time's parts (enum loop_part, then what is left). */
static const char *const part_names[STATUS_PARTS] = {
    "take", "decode", "estimate", "reference", "jacobians", "solve", "publish", "other"};
/* The control itself: the estimate, the reference, the Jacobians and the solve. The rest is
 * what it costs to get a sample in and a force out. */
static const int part_is_control[STATUS_PARTS] = {0, 0, 1, 1, 1, 1, 0, 0};

/* CLOCK_MONOTONIC of a datagram's arrival as the kernel stamped it (SO_TIMESTAMPNS, the wall
 * clock: lcm_rx.h), not of this thread's taking it. */
static int64_t arrival_ns(const lcm_recv_buf_t *rbuf)
{
    return os_mono_ns() - (os_wall_us() - rbuf->recv_utime) * 1000;
}

/* PENDULUM_DRIVE (lcm_rx checked it against msg_layouts first): with a key, only the signed
 * status of the one bridge followed (the first heard after a quiet bus) counts. @return 1
 * when @p m, decoded, is to be taken; else the refusal is counted and @p m cleaned up. */
static int drive_taken(struct status *st, const lcm_recv_buf_t *rbuf, pendulum_drive_status_t *m)
{
    if (pendulum_drive_status_t_decode(rbuf->data, 0, (int)rbuf->data_size, m) < 0) {
        /* The generated decoder leaves a string it has read behind when a later field fails. */
        pendulum_drive_status_t_decode_cleanup(m);
        atomic_fetch_add(&st->sh->drive_malformed, 1);
        return 0;
    }
    atomic_long *refused = NULL;
    switch (sender_check(&st->bridge, rbuf->data, rbuf->data_size, &SENDER_STAMP(*m),
                         os_mono_ns())) {
    case SENDER_OURS:
    case SENDER_AGAIN:
        return 1;
    case SENDER_FORGED:
        refused = &st->sh->drive_forged;
        break;
    case SENDER_FOREIGN:
        refused = &st->sh->drive_foreign;
        break;
    case SENDER_REPLAYED:
        refused = &st->sh->drive_replayed;
        break;
    }
    atomic_fetch_add(refused, 1);
    pendulum_drive_status_t_decode_cleanup(m);
    return 0;
}

static void on_drive(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct status *st = user;
    pendulum_drive_status_t m;
    (void)channel;
    memset(&m, 0, sizeof m);
    if (!drive_taken(st, rbuf, &m)) {
        return;
    }
    struct drive_view v = {
        .fault = m.state == PENDULUM_DRIVE_STATUS_T_STATE_FAULT ||
                 m.state == PENDULUM_DRIVE_STATUS_T_STATE_FAULT_REACTION,
        .code = (uint16_t)m.error_code,
        .link_fault = m.link_fault,
        .reset_required = m.reset_required,
        .last_reset = m.last_reset,
    };
    snprintf(v.reason, sizeof v.reason, "%s", m.fault_reason ? m.fault_reason : "");
    drive_write(&st->sh->drive, &v);
    atomic_store(&st->sh->drive_seen_ns, arrival_ns(rbuf));
    pendulum_drive_status_t_decode_cleanup(&m);
}

/* An operator command is handed to the loop as it is; the supervisor decides what it means.
 * With a key, only a signed one that is no copy (opcmd.h); those refused are counted, without a
 * line each: a flood of them writes nothing. */
static void on_operator(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct status *st = user;
    pendulum_operator_cmd_t m;
    (void)channel;
    if (pendulum_operator_cmd_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0 ||
        m.command < PENDULUM_OPERATOR_CMD_T_CMD_ARM || m.command > PENDULUM_OPERATOR_CMD_T_CMD_START) {
        atomic_fetch_add(&st->sh->commands_malformed, 1);
        return;
    }
    switch (opcmd_check(&st->operators, rbuf->data, rbuf->data_size, m.source_id,
                        m.source_start, m.seq, m.utime, os_wall_us())) {
    case OPCMD_OK:
        break;
    case OPCMD_FORGED:
        atomic_fetch_add(&st->sh->commands_forged, 1);
        return;
    case OPCMD_REPLAYED:
        atomic_fetch_add(&st->sh->commands_replayed, 1);
        return;
    }
    const int command = m.command;
    if (command_push(&st->sh->commands, &command) != 0) {
        fprintf(stderr, "pendulumd: operator command %s dropped: the loop is not taking them\n",
                sup_command_name((enum sup_command)m.command));
        return;
    }
    fprintf(stderr, "pendulumd: operator command %s\n",
            sup_command_name((enum sup_command)m.command));
}

static const char *mode_name(int m)
{
    return mode_names[m >= 0 && m < N_MODES ? m : 0];
}

/* Every message on a channel the daemon takes that it dropped: the handlers' own counts and
 * what either receive socket refused (oversized, or failing msg_check). */
static int64_t malformed_total(const struct status *st, const struct loop_snapshot *snap)
{
    const struct lcm_rx_counters *r = lcm_rx_counters(&st->rx);
    return snap->n.msgs_malformed + snap->n.rx.malformed + snap->n.rx.oversized + r->malformed +
           r->oversized + atomic_load(&st->sh->drive_malformed) +
           atomic_load(&st->sh->commands_malformed);
}

/* Messages refused by authentication on every channel the daemon takes: samples and forces
 * (the loop's), the drive's status and operator commands (this side's). */
static int64_t forged_total(const struct status *st, const struct loop_snapshot *snap)
{
    return snap->cmdr.msgs_forged + atomic_load(&st->sh->drive_forged) +
           atomic_load(&st->sh->commands_forged);
}

static int64_t replayed_total(const struct status *st, const struct loop_snapshot *snap)
{
    return snap->cmdr.msgs_replayed + atomic_load(&st->sh->drive_replayed) +
           atomic_load(&st->sh->commands_replayed);
}

/* Every event the loop made, on PENDULUM_EVENT and in the journal, as soon as it is seen. */
static void publish_events(struct status *st)
{
    struct loop_event e;
    while (event_pop(&st->sh->events, &e)) {
        const long lost = atomic_load(&st->sh->events.dropped);
        pendulum_ctrl_event_t m = {
            .utime = os_wall_us(),
            .seq = st->event_seq++,
            .t = e.t,
            .period = e.period,
            .from_mode = (int8_t)e.from_mode,
            .to_mode = (int8_t)e.to_mode,
            .fault_code = e.fault_code,
            .reason = e.reason,
            .command = (int8_t)e.command,
            .lost = lost - st->events_lost_told,
        };
        st->events_lost_told = lost;
        pendulum_ctrl_event_t_publish(st->lcm, "PENDULUM_EVENT", &m);
        fprintf(stderr, "pendulumd: event t=%.3f s: %s -> %s%s%s", e.t, mode_name(e.from_mode),
                mode_name(e.to_mode), e.reason[0] ? ": " : "", e.reason);
        if (e.fault_code) {
            fprintf(stderr, " (fault 0x%x)", (unsigned)e.fault_code);
        }
        fputc('\n', stderr);
    }
}

int status_init(struct status *st, const struct daemon_settings *s, struct loop_shared *sh)
{
    memset(st, 0, sizeof *st);
    st->told_role = -1;
    st->cpu_latency_held_us = -1;
    st->s = s;
    st->sh = sh;
    qnt_hist_init(&st->lat_run, st->lat_bins, STATUS_HIST_BINS, 1.0);
    qnt_hist_init(&st->comp_run, st->comp_bins, STATUS_HIST_BINS, 1.0);
    qnt_hist_init(&st->s2f_run, st->s2f_bins, STATUS_HIST_BINS, 1.0);
    qnt_hist_init(&st->age_run, st->age_bins, STATUS_HIST_BINS, 1.0);
    for (int i = 0; i < STATUS_PARTS; i++) {
        /* 0.1 us bins: each part is a few us. */
        qnt_hist_init(&st->part_run[i], st->part_bins[i], STATUS_PART_BINS, 0.1);
    }
    sh->event_fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    st->rx.fd = -1;
    st->lcm = lcm_create(s->lcm_url[0] ? s->lcm_url : NULL);
    const char *why = st->lcm ? lcm_rx_open(&st->rx, s->lcm_url) : "lcm_create failed";
    if (why) {
        fprintf(stderr, "pendulumd: %s\n", why);
        status_finalise(st);
        return -1;
    }
    /* Its own socket, read until empty: a burst of garbage is counted, a command never lost
     * in a queue (liblcm keeps 30 a subscription and drops the rest uncounted). */
    lcm_rx_subscribe(&st->rx, "PENDULUM_DRIVE", MSG_DRIVE_STATUS, on_drive, st);
    lcm_rx_subscribe(&st->rx, "PENDULUM_OPERATOR", MSG_OPERATOR_CMD, on_operator, st);
    /* One bridge: the first heard after a quiet bus; with a key its counter must advance. */
    const struct sender_policy bridge = {.key = &s->key, .quiet_s = s->commander_timeout,
                                         .window_s = s->replay_window,
                                         .self_start_us = os_wall_us(), .follow_unsigned = 1};
    sender_guard_init(&st->bridge, &bridge);
    opcmd_guard_init(&st->operators, &s->key, s->replay_window);
    return 0;
}

void status_wait_until(struct status *st, int64_t deadline_ns)
{
    struct pollfd p[2] = {{.fd = lcm_rx_fd(&st->rx), .events = POLLIN},
                          {.fd = st->sh->event_fd, .events = POLLIN}};
    const nfds_t n = st->sh->event_fd >= 0 ? 2 : 1;
    for (;;) {
        const int64_t left = deadline_ns - os_mono_ns();
        if (left <= 0) {
            return;
        }
        if (poll(p, n, (int)((left + 999999) / 1000000)) <= 0) {
            continue;
        }
        if (p[0].revents & POLLIN) {
            lcm_rx_drain(&st->rx, os_mono_ns() + STATUS_DRAIN_NS);
        }
        if (n > 1 && (p[1].revents & POLLIN)) {
            uint64_t count;
            ssize_t r = read(st->sh->event_fd, &count, sizeof count);
            (void)r;
            publish_events(st);
            if (st->s->lockstep) {
                return; /* the loop's wake-up: a status period of loop periods has passed */
            }
        }
    }
}

void status_finalise(struct status *st)
{
    lcm_rx_close(&st->rx);
    if (st->lcm) {
        publish_events(st);
        lcm_destroy(st->lcm);
        st->lcm = NULL;
    }
    if (st->sh && st->sh->event_fd >= 0) {
        close(st->sh->event_fd);
        st->sh->event_fd = -1;
    }
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* min / mean / p99 / max of one window of values. */
static void window_stats(double *v, int n, double out[4])
{
    if (n == 0) {
        out[0] = out[1] = out[2] = out[3] = 0.0;
        return;
    }
    double sum = 0.0;
    for (int i = 0; i < n; i++) {
        sum += v[i];
    }
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    out[0] = v[0];
    out[1] = sum / n;
    out[2] = qnt_sorted(v, n, 0.99);
    out[3] = v[n - 1];
}

/* p50 / p99 / max of one window of values (sorted here). */
static void window_p50_p99_max(double *v, int n, double out[3])
{
    if (n == 0) {
        out[0] = out[1] = out[2] = 0.0;
        return;
    }
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    out[0] = qnt_sorted(v, n, 0.5);
    out[1] = qnt_sorted(v, n, 0.99);
    out[2] = v[n - 1];
}

/* p50 / p99 / max of a whole run. */
static void run_p50_p99_max(const struct qnt_hist *h, double out[3])
{
    out[0] = h->n ? qnt_hist_quantile(h, 0.5) : 0.0;
    out[1] = h->n ? qnt_hist_quantile(h, 0.99) : 0.0;
    out[2] = h->n ? h->max : 0.0;
}

/* One period's parts into the whole-run figures; what they leave of the compute time is
 * "other" (the supervisor, the snapshot, the bookkeeping). */
static void add_parts(struct status *st, const struct timing *tm)
{
    int64_t sum = 0;
    for (int i = 0; i < LOOP_PARTS; i++) {
        qnt_hist_add(&st->part_run[i], tm->part_ns[i] * 1e-3);
        sum += tm->part_ns[i];
    }
    qnt_hist_add(&st->part_run[LOOP_PARTS], (double)(tm->compute_ns - sum) * 1e-3);
}

/* min / mean / p99 / max of a whole run. */
static void run_stats(const struct qnt_hist *h, double out[4])
{
    out[0] = h->n ? h->min : 0.0;
    out[1] = h->n ? qnt_hist_mean(h) : 0.0;
    out[2] = h->n ? qnt_hist_quantile(h, 0.99) : 0.0;
    out[3] = h->n ? h->max : 0.0;
}

/* The loop's latest snapshot into st->snap: once per pass of the status side. */
static int read_snapshot(struct status *st)
{
    for (int tries = 0; tries < 1000; tries++) {
        if (snapshot_read(&st->sh->snap, &st->snap)) {
            return 0;
        }
    }
    return -1;
}

static void publish_ctrl(struct status *st, int whole_run);

void status_publish_final(struct status *st)
{
    publish_events(st);
    if (read_snapshot(st) == 0) {
        publish_ctrl(st, 1);
    }
}

/* The timing fields of PENDULUM_CTRL: latency and compute min / mean / p99 / max, sample to
 * force and sample age at use p50 / p99 / max, us. */
struct ctrl_timing {
    double lat[4], comp[4], s2f[3], age[3];
};

/* The loop's timings since the last pass into the whole-run figures; into @p f the figures of
 * these (the window), or with @p whole_run those of the whole run. */
static void take_timing(struct status *st, int whole_run, struct ctrl_timing *f)
{
    static double lat[TIMING_RING], comp[TIMING_RING], s2f[TIMING_RING], age[TIMING_RING];
    int n = 0, na = 0, nf = 0;
    struct timing tm;
    while (n < TIMING_RING && timing_pop(&st->sh->timing, &tm)) {
        lat[n] = tm.latency_ns * 1e-3;
        comp[n] = tm.compute_ns * 1e-3;
        if (!st->s->lockstep) {
            qnt_hist_add(&st->lat_run, lat[n]);
        }
        qnt_hist_add(&st->comp_run, comp[n]);
        add_parts(st, &tm);
        if (tm.sample_age_ns >= 0) {
            age[na] = tm.sample_age_ns * 1e-3;
            qnt_hist_add(&st->age_run, age[na]);
            na++;
        }
        n++;
    }
    int32_t v;
    while (nf < TIMING_RING && latency_pop(&st->sh->sample_to_force, &v)) {
        s2f[nf] = v * 1e-3;
        qnt_hist_add(&st->s2f_run, s2f[nf]);
        nf++;
    }
    if (whole_run) {
        run_stats(&st->lat_run, f->lat);
        run_stats(&st->comp_run, f->comp);
        run_p50_p99_max(&st->s2f_run, f->s2f);
        run_p50_p99_max(&st->age_run, f->age);
    } else {
        window_stats(lat, n, f->lat);
        window_stats(comp, n, f->comp);
        window_p50_p99_max(s2f, nf, f->s2f);
        window_p50_p99_max(age, na, f->age);
    }
}

/* What the controller does: mode and reason, reference, estimate, gain, force, settings. */
static void ctrl_control(const struct status *st, const struct loop_snapshot *snap,
                         pendulum_ctrl_status_t *m)
{
    m->mode = (int8_t)snap->mode;
    m->mode_name = (char *)mode_name(snap->mode);
    m->reason = (char *)snap->reason;
    m->fault_code = snap->fault_code;
    m->t_ref = snap->out.t_ref;
    memcpy(m->x_ref, snap->out.x_ref, sizeof m->x_ref);
    m->u_ref = snap->out.u_ff;
    memcpy(m->x_est, snap->x_est, sizeof m->x_est);
    m->x_est[1] = model_wrap_angle(snap->x_est[1]);
    m->t_sample = snap->t_sample;
    memcpy(m->dx, snap->out.dx, sizeof m->dx);
    m->n_gain = (int8_t)snap->out.n_gain;
    memcpy(m->khat, snap->out.khat, sizeof m->khat);
    m->u_ff = snap->out.u_ff;
    m->u_fb = snap->out.u_fb;
    m->dist_bias = snap->dist_bias;
    m->dist_friction = snap->dist_friction;
    m->u = snap->have_output ? snap->out.u : 0.0;
    m->mpc_case = (int8_t)st->s->mpc_case;
    m->input_weight = st->s->lambda;
    m->T_pred = st->s->T;
    m->horizon = (int16_t)st->s->horizon;
    m->period = st->s->period;
}

/* The counters, and who commands (one commander). */
static void ctrl_counters(const struct status *st, const struct loop_snapshot *snap,
                          pendulum_ctrl_status_t *m)
{
    m->periods = snap->n.periods;
    m->overruns = snap->n.overruns;
    m->samples_received = snap->n.samples_received;
    m->samples_stale = snap->n.samples_stale;
    m->samples_lost = snap->n.samples_lost;
    m->samples_reordered = snap->n.samples_reordered;
    m->msgs_malformed = malformed_total(st, snap);
    m->swingups = snap->n.swingups;
    m->faults = snap->n.faults;
    m->retries_left = snap->n.retries_left;
    m->loop_allocations = snap->n.loop_allocations;
    m->loop_page_faults = snap->n.loop_page_faults;
    m->source_id = snap->cmdr.source_id;
    m->source_start = snap->cmdr.source_start;
    m->commander = (int8_t)snap->cmdr.role;
    m->other_source_id = snap->cmdr.other_id;
    m->other_source_start = snap->cmdr.other_start;
    m->forces_foreign = snap->cmdr.forces_foreign;
    m->msgs_forged = forged_total(st, snap);
    m->msgs_replayed = replayed_total(st, snap);
    m->phase_locked = (int8_t)snap->phase_locked;
    m->card_period = snap->card_period;
    m->phase_locks = snap->n.phase_locks;
}

static void ctrl_timing(const struct ctrl_timing *f, pendulum_ctrl_status_t *m)
{
    m->latency_min_us = f->lat[0];
    m->latency_mean_us = f->lat[1];
    m->latency_p99_us = f->lat[2];
    m->latency_max_us = f->lat[3];
    m->compute_min_us = f->comp[0];
    m->compute_mean_us = f->comp[1];
    m->compute_p99_us = f->comp[2];
    m->compute_max_us = f->comp[3];
    m->sample_to_force_p50_us = f->s2f[0];
    m->sample_to_force_p99_us = f->s2f[1];
    m->sample_to_force_max_us = f->s2f[2];
    m->sample_age_p50_us = f->age[0];
    m->sample_age_p99_us = f->age[1];
    m->sample_age_max_us = f->age[2];
}

/* PENDULUM_CTRL with the timing of the last window, or with @p whole_run, of the whole run. */
static void publish_ctrl(struct status *st, int whole_run)
{
    struct ctrl_timing f;
    take_timing(st, whole_run, &f);
    const struct loop_snapshot snap = st->snap;
    pendulum_ctrl_status_t m;
    memset(&m, 0, sizeof m);
    m.utime = os_wall_us();
    m.seq = st->seq++;
    ctrl_control(st, &snap, &m);
    ctrl_counters(st, &snap, &m);
    ctrl_timing(&f, &m);
    pendulum_ctrl_status_t_publish(st->lcm, "PENDULUM_CTRL", &m);
}

/* A change of who commands goes into the journal once, with both sources. */
static void log_commander(struct status *st)
{
    const struct loop_commander *c = &st->snap.cmdr;
    if (c->role == st->told_role && (c->role == CMDR_ALONE || c->other_id == st->told_other)) {
        return;
    }
    char self[17], other[17];
    cmdr_format_id(c->source_id, self);
    cmdr_format_id(c->other_id, other);
    if (c->role == CMDR_ALONE) {
        fprintf(stderr, "pendulumd: source %s: alone on PENDULUM_FORCE%s\n", self,
                st->told_role >= 0 ? " again (the other controller is gone)" : "");
    } else {
        fprintf(stderr, "pendulumd: source %s (started %lld us): another controller on "
                "PENDULUM_FORCE, source %s (started %lld us): %s\n", self,
                (long long)c->source_start, other, (long long)c->other_start,
                c->role == CMDR_YIELDS ? "it started earlier, this one does not command"
                                       : "it started later, this one goes on commanding");
    }
    st->told_role = c->role;
    st->told_other = c->other_id;
}

/*
 * The status side's body: one pass per status period (real time) or per status period of loop
 * periods (lockstep: the status follows simulated time), each reading the loop's snapshot once,
 * publishing PENDULUM_CTRL, telling systemd READY/STATUS, and feeding the watchdog while the
 * loop keeps waking up. Events go out as they come, between passes (status_wait_until).
 */
void status_run(struct status *st, const volatile sig_atomic_t *stop)
{
    const struct daemon_settings *s = st->s;
    struct loop_shared *sh = st->sh;
    const int64_t status_ns = (int64_t)(1e9 / s->status_rate);
    const int64_t watchdog_ns = os_watchdog_ns();
    const int64_t lockstep_every = settings_status_every(s);
    int64_t next = os_mono_ns() + status_ns;
    int64_t last_published = -1, last_watchdog = 0;
    uint_fast64_t last_beat = 0;
    int told_ready = 0, told_mode = -1;
    while (!*stop && !atomic_load(&sh->exited)) {
        status_wait_until(st, s->lockstep ? os_mono_ns() + 1000000 : next);
        next += s->lockstep ? 0 : status_ns;
        if (read_snapshot(st) != 0) {
            continue;
        }
        /* Ready once the loop runs its periods (with or without a plant: a service must not
         * fail to start because the rig is off). Before the lockstep slot below: in lockstep
         * no period runs before the first sample, and a simulator started on READY=1 would
         * wait for ever. */
        if (!told_ready && atomic_load(&sh->ready)) {
            os_notify("READY=1");
            told_ready = 1;
        }
        if (s->lockstep) {
            const int64_t periods = st->snap.n.periods;
            /* Once per status period of loop periods (the loop wakes this thread at each). */
            const int64_t slot = periods / lockstep_every;
            if (last_published >= 0 && slot == last_published) {
                continue;
            }
            last_published = slot;
        }
        publish_ctrl(st, 0);
        log_commander(st);
        if (s->lockstep) {
            atomic_store_explicit(&sh->status_slot, last_published, memory_order_release);
        }
        /* STATUS= says what it is doing. */
        if (told_ready && st->snap.mode != told_mode) {
            char line[200];
            snprintf(line, sizeof line, "STATUS=%s%s%s", mode_name(st->snap.mode),
                     st->snap.reason[0] ? ": " : "", st->snap.reason);
            os_notify(line);
            told_mode = st->snap.mode;
        }
        /* The watchdog is fed, at half its interval, only while the loop keeps waking up. */
        const uint_fast64_t beat = atomic_load(&sh->heartbeat);
        if (watchdog_ns > 0 && beat != last_beat && os_mono_ns() - last_watchdog >= watchdog_ns / 2) {
            os_notify("WATCHDOG=1");
            last_watchdog = os_mono_ns();
            last_beat = beat;
        }
    }
}

void status_print_summary(struct status *st, FILE *f)
{
    read_snapshot(st);
    const struct loop_snapshot snap = st->snap;
    const struct qnt_hist *l = &st->lat_run, *c = &st->comp_run;
    fprintf(f, "pendulumd: %lld periods, %lld overruns, %lld samples (%lld lost, %lld stale "
               "periods), %lld malformed messages, %lld swing-ups, %lld faults\n",
            (long long)snap.n.periods, (long long)snap.n.overruns,
            (long long)snap.n.samples_received, (long long)snap.n.samples_lost,
            (long long)snap.n.samples_stale,
            (long long)malformed_total(st, &snap),
            (long long)snap.n.swingups, (long long)snap.n.faults);
    if (l->n) {
        fprintf(f, "pendulumd: wake-up latency us: min %.0f mean %.1f p99 %.0f max %.0f\n",
                l->min, qnt_hist_mean(l), qnt_hist_quantile(l, 0.99), l->max);
    }
    if (c->n) {
        fprintf(f, "pendulumd: compute us: min %.0f mean %.1f p99 %.0f max %.0f\n", c->min,
                qnt_hist_mean(c), qnt_hist_quantile(c, 0.99), c->max);
    }
    const struct qnt_hist *sf = &st->s2f_run, *sa = &st->age_run;
    if (sf->n) {
        fprintf(f, "pendulumd: sample to force us: p50 %.0f p99 %.0f max %.0f; sample age at use "
                   "us: p50 %.0f p99 %.0f max %.0f (%lld samples)\n",
                qnt_hist_quantile(sf, 0.5), qnt_hist_quantile(sf, 0.99), sf->max,
                qnt_hist_quantile(sa, 0.5), qnt_hist_quantile(sa, 0.99), sa->max,
                (long long)sf->n);
    }
    if (c->n) {
        fprintf(f, "pendulumd: compute mean us:");
        for (int i = 0; i < STATUS_PARTS; i++) {
            fprintf(f, " %s %.1f", part_names[i], qnt_hist_mean(&st->part_run[i]));
        }
        fputc('\n', f);
    }
    const long untimed = atomic_load(&st->sh->timing.dropped);
    if (untimed > 0) {
        /* The ring holds 20 s: only a status thread starved that long loses periods. */
        fprintf(f, "pendulumd: %ld periods missing from these figures: the status thread fell "
                   "behind\n", untimed);
    }
    fprintf(f, "pendulumd: loop thread: %lld heap allocations, %lld page faults after start\n",
            (long long)snap.n.loop_allocations, (long long)snap.n.loop_page_faults);
}

static void summary_timing(struct summary *j, const char *key, const struct qnt_hist *h)
{
    summary_object(j, key);
    summary_int(j, "n", h->n);
    summary_num(j, "min", h->n ? h->min : NAN);
    summary_num(j, "mean", h->n ? qnt_hist_mean(h) : NAN);
    summary_num(j, "p50", h->n ? qnt_hist_quantile(h, 0.5) : NAN);
    summary_num(j, "p99", h->n ? qnt_hist_quantile(h, 0.99) : NAN);
    summary_num(j, "max", h->n ? h->max : NAN);
    summary_num(j, "bin", h->width);
    summary_end(j);
}

/* A receive socket's counters (lcm_rx.h), under their own names. */
static void summary_rx(struct summary *j, const char *name, const struct lcm_rx_counters *r)
{
    summary_object(j, name);
    summary_int(j, "datagrams", r->datagrams);
    summary_int(j, "delivered", r->delivered);
    summary_int(j, "not_lcm", r->not_lcm);
    summary_int(j, "foreign", r->foreign);
    summary_int(j, "oversized", r->oversized);
    summary_int(j, "malformed", r->malformed);
    summary_int(j, "fragments_bad", r->fragments_bad);
    summary_int(j, "reassemblies_lost", r->reassemblies_lost);
    summary_int(j, "kernel_drops", r->kernel_drops);
    summary_int(j, "drains_cut", r->drains_cut);
    summary_end(j);
}

/* The counters under the names PENDULUM_CTRL gives them, and more. */
static void summary_counters(struct summary *j, const struct status *st,
                             const struct loop_snapshot *snap)
{
    const struct loop_counters *n = &snap->n;
    summary_int(j, "periods", n->periods);
    summary_int(j, "overruns", n->overruns);
    summary_int(j, "samples_received", n->samples_received);
    summary_int(j, "samples_stale", n->samples_stale);
    summary_int(j, "samples_lost", n->samples_lost);
    summary_int(j, "samples_reordered", n->samples_reordered);
    summary_int(j, "msgs_malformed", malformed_total(st, snap));
    summary_int(j, "samples_implausible", n->samples_implausible);
    summary_int(j, "swingups", n->swingups);
    summary_int(j, "faults", n->faults);
    summary_int(j, "retries_left", n->retries_left);
    summary_int(j, "loop_allocations", n->loop_allocations);
    summary_int(j, "loop_page_faults", n->loop_page_faults);
    summary_int(j, "source_id", snap->cmdr.source_id);
    summary_int(j, "commander", snap->cmdr.role);
    summary_int(j, "other_source_id", snap->cmdr.other_id);
    summary_int(j, "forces_foreign", snap->cmdr.forces_foreign);
    summary_int(j, "msgs_forged", forged_total(st, snap));
    summary_int(j, "msgs_replayed", replayed_total(st, snap));
    /* ... and by channel: PENDULUM_DRIVE (and another bridge's), PENDULUM_OPERATOR */
    summary_int(j, "drive_forged", atomic_load(&st->sh->drive_forged));
    summary_int(j, "drive_replayed", atomic_load(&st->sh->drive_replayed));
    summary_int(j, "drive_foreign", atomic_load(&st->sh->drive_foreign));
    summary_int(j, "commands_forged", atomic_load(&st->sh->commands_forged));
    summary_int(j, "commands_replayed", atomic_load(&st->sh->commands_replayed));
    summary_int(j, "phase_locks", n->phase_locks);
    summary_int(j, "forces_superseded", n->forces_superseded);
    summary_int(j, "sample_waits", n->sample_waits);
    summary_int(j, "sender_failed", n->sender_failed);
}

/* Where a period's compute time went, and how much of it is the control itself. */
static void summary_parts(struct summary *j, const struct status *st)
{
    summary_object(j, "compute_parts_us");
    double control = 0.0, rest = 0.0;
    for (int i = 0; i < STATUS_PARTS; i++) {
        summary_timing(j, part_names[i], &st->part_run[i]);
        const double mean = qnt_hist_mean(&st->part_run[i]);
        *(part_is_control[i] ? &control : &rest) += mean;
    }
    summary_end(j);
    summary_num(j, "control_mean_us", st->comp_run.n ? control : NAN);
    summary_num(j, "non_control_mean_us", st->comp_run.n ? rest : NAN);
}

int status_write_summary(struct status *st, const char *path, int exit_status)
{
    read_snapshot(st);
    const struct loop_snapshot snap = st->snap;
    struct summary j;
    if (summary_open(&j, path, "pendulumd") != 0) {
        return -1;
    }
    summary_object(&j, "pendulumd");
    summary_str(&j, "timing", st->s->lockstep ? "lockstep" : "realtime");
    summary_int(&j, "exit_status", exit_status);
    summary_int(&j, "mode", snap.mode);
    summary_str(&j, "mode_name", mode_name(snap.mode));
    summary_str(&j, "reason", snap.reason);
    summary_int(&j, "fault_code", snap.fault_code);
    summary_counters(&j, st, &snap);
    /* What mlockall holds resident: the loop's needs, not every thread's arena and stack. */
    summary_int(&j, "vm_locked_kb", os_locked_kb());
    summary_int(&j, "cpu_latency_held_us", st->cpu_latency_held_us);
    /* Periods missing from the timing figures (the status thread fell 20 s behind). */
    summary_int(&j, "untimed_periods", atomic_load(&st->sh->timing.dropped));
    summary_rx(&j, "rx_loop", &snap.n.rx);
    summary_rx(&j, "rx_status", lcm_rx_counters(&st->rx));
    summary_timing(&j, "latency_us", &st->lat_run);
    summary_timing(&j, "compute_us", &st->comp_run);
    summary_timing(&j, "sample_to_force_us", &st->s2f_run);
    summary_timing(&j, "sample_age_us", &st->age_run);
    summary_int(&j, "phase_locked", snap.phase_locked);
    summary_num(&j, "card_period", snap.card_period);
    /* What the estimator learned of the cart (PENDULUM_CTRL's dist_bias, dist_friction). */
    summary_num(&j, "dist_bias", snap.dist_bias);
    summary_num(&j, "dist_friction", snap.dist_friction);
    summary_parts(&j, st);
    summary_end(&j);
    return summary_close(&j);
}
