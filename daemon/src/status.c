#include "status.h"

#include <math.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>

#include "pendulum/msg_guard.h"
#include "pendulum/os.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_drive_status_t.h"

/* Where drive_status_t's one string (state_name) starts in the encoded message: fingerprint 8,
 * utime 8, seq 8, statusword 2, controlword 2, state 1; and the fixed fields after it: op_mode 1,
 * torque_target 2, torque_actual 2, force_actual 8, error_code 2, four int64 counters 32.
 * tests/lcm/test_codec.cc checks both against the generated encoder. */
#define DRIVE_STRING_OFFSET 29
#define DRIVE_STRING_TAIL 83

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
    atomic_store(&st->sh->drive_code, (uint16_t)m.error_code);
    atomic_store(&st->sh->drive_fault, fault);
    pendulum_drive_status_t_decode_cleanup(&m);
}

int status_init(struct status *st, const struct daemon_settings *s, struct loop_shared *sh)
{
    memset(st, 0, sizeof *st);
    st->s = s;
    st->sh = sh;
    st->lat_run.min_us = st->comp_run.min_us = INFINITY;
    st->lcm = lcm_create(s->lcm_url[0] ? s->lcm_url : NULL);
    if (!st->lcm) {
        return -1;
    }
    lcm_subscribe(st->lcm, "PENDULUM_DRIVE", on_drive, st);
    return 0;
}

void status_wait_until(struct status *st, int64_t deadline_ns)
{
    const int fd = lcm_get_fileno(st->lcm);
    for (;;) {
        const int64_t left = deadline_ns - os_mono_ns();
        if (left <= 0) {
            return;
        }
        struct pollfd p = {.fd = fd, .events = POLLIN};
        if (poll(&p, 1, (int)((left + 999999) / 1000000)) > 0 && (p.revents & POLLIN)) {
            lcm_handle(st->lcm);
        }
    }
}

void status_finalise(struct status *st)
{
    if (st->lcm) {
        lcm_destroy(st->lcm);
        st->lcm = NULL;
    }
}

static void stats_add(struct timing_stats *t, double us)
{
    t->min_us = fmin(t->min_us, us);
    t->max_us = fmax(t->max_us, us);
    t->sum_us += us;
    t->n++;
    long bin = us < 0 ? 0 : (long)us;
    t->hist[bin < STATUS_HIST_BINS ? bin : STATUS_HIST_BINS - 1]++;
}

static double stats_quantile(const struct timing_stats *t, double q)
{
    if (t->n == 0) {
        return 0.0;
    }
    long want = (long)ceil(q * t->n), seen = 0;
    for (long i = 0; i < STATUS_HIST_BINS; i++) {
        seen += t->hist[i];
        if (seen >= want) {
            return (double)i + 1.0;  /* upper edge of the bin: never flatters */
        }
    }
    return t->max_us;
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
    int k = (int)ceil(0.99 * n) - 1;
    out[0] = v[0];
    out[1] = sum / n;
    out[2] = v[k < 0 ? 0 : k];
    out[3] = v[n - 1];
}

void status_publish(struct status *st)
{
    static double lat[TIMING_RING], comp[TIMING_RING];
    int n = 0;
    struct timing tm;
    while (n < TIMING_RING && timing_pop(&st->sh->timing, &tm)) {
        lat[n] = tm.latency_ns * 1e-3;
        comp[n] = tm.compute_ns * 1e-3;
        if (!st->s->lockstep) {
            stats_add(&st->lat_run, lat[n]);
        }
        stats_add(&st->comp_run, comp[n]);
        n++;
    }
    double ls[4], cs[4];
    window_stats(lat, n, ls);
    window_stats(comp, n, cs);

    struct loop_snapshot snap;
    int tries = 0;
    while (!snapshot_read(&st->sh->snap, &snap)) {
        if (++tries > 1000) {
            return;
        }
    }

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
    m.msgs_malformed = snap.n.msgs_malformed + atomic_load(&st->sh->drive_malformed);
    m.swingups = snap.n.swingups;
    m.faults = snap.n.faults;
    m.retries_left = snap.n.retries_left;
    m.loop_allocations = snap.n.loop_allocations;
    m.loop_page_faults = snap.n.loop_page_faults;
    pendulum_ctrl_status_t_publish(st->lcm, "PENDULUM_CTRL", &m);
}

int status_mode(struct status *st)
{
    struct loop_snapshot snap;
    return snapshot_read(&st->sh->snap, &snap) ? snap.mode : -1;
}

const char *status_mode_text(struct status *st)
{
    static char text[160];
    struct loop_snapshot snap;
    memset(&snap, 0, sizeof snap);
    for (int i = 0; i < 1000 && !snapshot_read(&st->sh->snap, &snap); i++) {
    }
    const int m = snap.mode >= 0 && snap.mode <= 5 ? snap.mode : 0;
    snprintf(text, sizeof text, "%s%s%s", mode_names[m], snap.reason[0] ? ": " : "", snap.reason);
    return text;
}

int64_t status_periods(struct status *st)
{
    struct loop_snapshot snap;
    return snapshot_read(&st->sh->snap, &snap) ? snap.n.periods : -1;
}

void status_print_summary(struct status *st, FILE *f)
{
    struct loop_snapshot snap;
    for (int i = 0; i < 1000 && !snapshot_read(&st->sh->snap, &snap); i++) {
    }
    const struct timing_stats *l = &st->lat_run, *c = &st->comp_run;
    fprintf(f, "pendulumd: %lld periods, %lld overruns, %lld samples (%lld lost, %lld stale "
               "periods), %lld malformed messages, %lld swing-ups, %lld faults\n",
            (long long)snap.n.periods, (long long)snap.n.overruns,
            (long long)snap.n.samples_received, (long long)snap.n.samples_lost,
            (long long)snap.n.samples_stale,
            (long long)(snap.n.msgs_malformed + atomic_load(&st->sh->drive_malformed)),
            (long long)snap.n.swingups, (long long)snap.n.faults);
    if (l->n) {
        fprintf(f, "pendulumd: wake-up latency us: min %.0f mean %.1f p99 %.0f max %.0f\n",
                l->min_us, l->sum_us / l->n, stats_quantile(l, 0.99), l->max_us);
    }
    if (c->n) {
        fprintf(f, "pendulumd: compute us: min %.0f mean %.1f p99 %.0f max %.0f\n", c->min_us,
                c->sum_us / c->n, stats_quantile(c, 0.99), c->max_us);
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
