#include "status.h"

#include <math.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include "pendulum/msg_guard.h"
#include "pendulum/os.h"
#include "pendulum/summary.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_ctrl_event_t.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_operator_cmd_t.h"

/* Where drive_status_t's one string (state_name) starts in the encoded message: fingerprint 8,
 * utime 8, seq 8, statusword 2, controlword 2, state 1; and the fixed fields after it: op_mode 1,
 * torque_target 2, torque_actual 2, force_actual 8, error_code 2, four int64 counters 32,
 * bus_state 1, link_fault 1, emcy_code 2, four int64 (error frames, EMCYs, sample, recoveries) 32.
 * tests/lcm/test_codec.cc checks both against the generated encoder. */
#define DRIVE_STRING_OFFSET 29
#define DRIVE_STRING_TAIL 83
/* A drain of the status socket hands the thread back after this long, to publish events. */
#define STATUS_DRAIN_NS 20000000

static const char *const mode_names[] = {"WAITING", "SWINGUP", "BALANCE", "SAFE", "FAULT",
                                         "STOPPED"};

static void on_drive(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct status *st = user;
    pendulum_drive_status_t m;
    (void)channel;
    memset(&m, 0, sizeof m);
    if (!msg_strings_fit(rbuf->data, (int)rbuf->data_size, DRIVE_STRING_OFFSET, 1,
                         DRIVE_STRING_TAIL)) {
        atomic_fetch_add(&st->sh->drive_malformed, 1);
        return;
    }
    if (pendulum_drive_status_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0) {
        /* The generated decoder leaves a string it has read behind when a later field fails. */
        pendulum_drive_status_t_decode_cleanup(&m);
        atomic_fetch_add(&st->sh->drive_malformed, 1);
        return;
    }
    const int fault = m.state == PENDULUM_DRIVE_STATUS_T_STATE_FAULT ||
                      m.state == PENDULUM_DRIVE_STATUS_T_STATE_FAULT_REACTION;
    atomic_store(&st->sh->drive_seen_ns, os_mono_ns());
    atomic_store(&st->sh->drive_code, (uint16_t)m.error_code);
    atomic_store(&st->sh->drive_fault, fault);
    pendulum_drive_status_t_decode_cleanup(&m);
}

/* An operator command is handed to the loop as it is; the supervisor decides what it means. */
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
    if (command_push(&st->sh->commands, m.command) != 0) {
        fprintf(stderr, "pendulumd: operator command %s dropped: the loop is not taking them\n",
                sup_command_name((enum sup_command)m.command));
        return;
    }
    fprintf(stderr, "pendulumd: operator command %s\n",
            sup_command_name((enum sup_command)m.command));
}

static const char *mode_name(int m)
{
    return mode_names[m >= 0 && m <= 5 ? m : 0];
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

/* Every event the loop made, on PENDULUM_EVENT and in the journal, as soon as it is seen. */
static void publish_events(struct status *st)
{
    struct loop_event e;
    while (event_pop(&st->sh->events, &e)) {
        const long lost = atomic_load(&st->sh->events.lost);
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
    st->s = s;
    st->sh = sh;
    qnt_hist_init(&st->lat_run, st->lat_bins, STATUS_HIST_BINS, 1.0);
    qnt_hist_init(&st->comp_run, st->comp_bins, STATUS_HIST_BINS, 1.0);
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

void status_publish(struct status *st)
{
    publish_events(st);
    if (read_snapshot(st) == 0) {
        publish_ctrl(st, 0);
    }
}

void status_publish_final(struct status *st)
{
    publish_events(st);
    if (read_snapshot(st) == 0) {
        publish_ctrl(st, 1);
    }
}

/* PENDULUM_CTRL with the timing of the last window, or with @p whole_run, of the whole run. */
static void publish_ctrl(struct status *st, int whole_run)
{
    static double lat[TIMING_RING], comp[TIMING_RING];
    int n = 0;
    struct timing tm;
    while (n < TIMING_RING && timing_pop(&st->sh->timing, &tm)) {
        lat[n] = tm.latency_ns * 1e-3;
        comp[n] = tm.compute_ns * 1e-3;
        if (!st->s->lockstep) {
            qnt_hist_add(&st->lat_run, lat[n]);
        }
        qnt_hist_add(&st->comp_run, comp[n]);
        n++;
    }
    double ls[4], cs[4];
    if (whole_run) {
        run_stats(&st->lat_run, ls);
        run_stats(&st->comp_run, cs);
    } else {
        window_stats(lat, n, ls);
        window_stats(comp, n, cs);
    }

    struct loop_snapshot snap = st->snap;
    pendulum_ctrl_status_t m;
    memset(&m, 0, sizeof m);
    m.utime = os_wall_us();
    m.seq = st->seq++;
    m.mode = (int8_t)snap.mode;
    m.mode_name = (char *)mode_names[snap.mode >= 0 && snap.mode <= 5 ? snap.mode : 0];
    m.reason = snap.reason;
    m.fault_code = snap.fault_code;
    m.t_ref = snap.out.t_ref;
    memcpy(m.x_ref, snap.out.x_ref, sizeof m.x_ref);
    m.u_ref = snap.out.u_ff;
    memcpy(m.x_est, snap.x_est, sizeof m.x_est);
    m.x_est[1] = model_wrap_angle(snap.x_est[1]);
    m.t_sample = snap.t_sample;
    memcpy(m.dx, snap.out.dx, sizeof m.dx);
    m.n_gain = (int8_t)snap.out.n_gain;
    memcpy(m.khat, snap.out.khat, sizeof m.khat);
    m.u_ff = snap.out.u_ff;
    m.u_fb = snap.out.u_fb;
    m.u = snap.have_output ? snap.out.u : 0.0;
    m.mpc_case = (int8_t)st->s->mpc_case;
    m.input_weight = st->s->lambda;
    m.T_pred = st->s->T;
    m.horizon = (int16_t)st->s->horizon;
    m.period = st->s->period;
    m.latency_min_us = ls[0];
    m.latency_mean_us = ls[1];
    m.latency_p99_us = ls[2];
    m.latency_max_us = ls[3];
    m.compute_min_us = cs[0];
    m.compute_mean_us = cs[1];
    m.compute_p99_us = cs[2];
    m.compute_max_us = cs[3];
    m.periods = snap.n.periods;
    m.overruns = snap.n.overruns;
    m.samples_received = snap.n.samples_received;
    m.samples_stale = snap.n.samples_stale;
    m.samples_lost = snap.n.samples_lost;
    m.samples_reordered = snap.n.samples_reordered;
    m.msgs_malformed = malformed_total(st, &snap);
    m.swingups = snap.n.swingups;
    m.faults = snap.n.faults;
    m.retries_left = snap.n.retries_left;
    m.loop_allocations = snap.n.loop_allocations;
    m.loop_page_faults = snap.n.loop_page_faults;
    pendulum_ctrl_status_t_publish(st->lcm, "PENDULUM_CTRL", &m);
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
    const int64_t lockstep_every = (int64_t)(1.0 / (s->status_rate * s->period) + 0.5);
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
        if (s->lockstep) {
            const int64_t periods = st->snap.n.periods;
            /* Once per status period of loop periods (the loop wakes this thread at each). */
            const int64_t slot = lockstep_every > 0 ? periods / lockstep_every : periods;
            if (last_published >= 0 && slot == last_published) {
                continue;
            }
            last_published = slot;
        }
        publish_ctrl(st, 0);
        if (s->lockstep) {
            atomic_store_explicit(&sh->status_slot, last_published, memory_order_release);
        }
        /* Ready once the loop runs its periods (with or without a plant: a service must not
         * fail to start because the rig is off); STATUS= says what it is doing. */
        if (!told_ready && atomic_load(&sh->ready)) {
            os_notify("READY=1");
            told_ready = 1;
        }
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

int status_write_summary(struct status *st, const char *path, int exit_status)
{
    read_snapshot(st);
    const struct loop_snapshot snap = st->snap;
    struct summary j;
    if (summary_open(&j, path, "pendulumd") != 0) {
        return -1;
    }
    const int m = snap.mode >= 0 && snap.mode <= 5 ? snap.mode : 0;
    summary_object(&j, "pendulumd");
    summary_str(&j, "timing", st->s->lockstep ? "lockstep" : "realtime");
    summary_int(&j, "exit_status", exit_status);
    summary_int(&j, "mode", snap.mode);
    summary_str(&j, "mode_name", mode_names[m]);
    summary_str(&j, "reason", snap.reason);
    summary_int(&j, "fault_code", snap.fault_code);
    /* The counters under the names PENDULUM_CTRL gives them. */
    const struct loop_counters *n = &snap.n;
    summary_int(&j, "periods", n->periods);
    summary_int(&j, "overruns", n->overruns);
    summary_int(&j, "samples_received", n->samples_received);
    summary_int(&j, "samples_stale", n->samples_stale);
    summary_int(&j, "samples_lost", n->samples_lost);
    summary_int(&j, "samples_reordered", n->samples_reordered);
    summary_int(&j, "msgs_malformed", malformed_total(st, &snap));
    summary_int(&j, "samples_implausible", n->samples_implausible);
    summary_int(&j, "swingups", n->swingups);
    summary_int(&j, "faults", n->faults);
    summary_int(&j, "retries_left", n->retries_left);
    summary_int(&j, "loop_allocations", n->loop_allocations);
    summary_int(&j, "loop_page_faults", n->loop_page_faults);
    /* What mlockall holds resident: the loop's needs, not every thread's arena and stack. */
    summary_int(&j, "vm_locked_kb", os_locked_kb());
    /* Periods missing from the timing figures (the status thread fell 20 s behind). */
    summary_int(&j, "untimed_periods", atomic_load(&st->sh->timing.dropped));
    summary_rx(&j, "rx_loop", &n->rx);
    summary_rx(&j, "rx_status", lcm_rx_counters(&st->rx));
    summary_timing(&j, "latency_us", &st->lat_run);
    summary_timing(&j, "compute_us", &st->comp_run);
    summary_end(&j);
    return summary_close(&j);
}
