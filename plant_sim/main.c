/*
 * pendulum-sim: the PS600 cart-pole and its Quanser Q8 card, as the controller sees them over
 * LCM. Publishes PENDULUM_Q8 (encoder counts) and PENDULUM_TRUTH (true state, analysis only),
 * takes PENDULUM_FORCE as the card's analog output to the amplifier. Real time against the
 * wall clock, or lockstep: one control period per force command, deterministic.
 */
#include <errno.h>
#include <inttypes.h>
#include <lcm/lcm.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>

#include "pendulum/auth.h"
#include "pendulum/bus_config.h"
#include "pendulum/commander.h"
#include "pendulum/sender.h"
#include "pendulum/lcm_rx.h"
#include "pendulum/opts.h"
#include "pendulum/os.h"
#include "pendulum/quantile.h"
#include "pendulum/summary.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_force_cmd_t.h"
#include "pendulum_plant_truth_t.h"
#include "pendulum_q8_sample_t.h"
#include "drive_link.h"
#include "plant.h"

#define PROG "pendulum-sim"
#define CH_Q8 "PENDULUM_Q8"
#define CH_FORCE "PENDULUM_FORCE"
#define CH_TRUTH "PENDULUM_TRUTH"
#define QUEUE_LEN 8192 /* delayed samples in flight; 0.5 s at 1 kHz needs 500 */
#define HIST_LEN 4096  /* encoder history for the lockstep delay, steps */
/* A drain reads the socket until it is empty; this guards a step against a faster sender. */
#define DRAIN_LIMIT_NS 500000

struct counters {
    int64_t commands;       /* force commands accepted */
    int64_t malformed;      /* undecodable or with trailing bytes */
    int64_t foreign;        /* another message type on PENDULUM_FORCE */
    int64_t non_finite;     /* NaN or infinite force, dropped */
    int64_t clamped;        /* beyond the DAC or amplifier range, clipped */
    int64_t stale;          /* lockstep: answers to another sample than the awaited one */
    int64_t overruns;       /* steps that ended after the next step's deadline */
    int64_t slips;          /* real time given up after falling far behind (clock resync) */
    int64_t samples;        /* Q8 samples published (republished ones not included) */
    int64_t samples_lost;   /* samples dropped by the loss scenario */
    int64_t republished;    /* lockstep: awaited samples sent again */
    int64_t force_timeouts; /* times the held force ran out */
    int64_t queue_overflow; /* delayed samples dropped because the queue was full */
    int64_t send_errors;    /* Q8 or truth messages the socket refused (counted, not retried) */
};

/* Wake-up lateness of the real-time loop against its step deadlines: the simulator's own
 * measure of its jitter, beside what a subscriber sees. 10 us bins up to 20 ms. */
#define LATE_BIN_US 10
#define LATE_BINS 2000

struct queued {
    int64_t due_ns;
    pendulum_q8_sample_t msg;
};

struct sim {
    struct sim_config cfg;
    struct cfg cfgt;
    struct plant pl;
    lcm_t *lcm;             /* publishing only */
    struct lcm_rx rx;       /* PENDULUM_FORCE, bounded and preallocated (lcm_rx.h) */
    int64_t seq_q8;
    int64_t seq_truth;

    /* The latest accepted command, waiting to be applied at the next step. */
    pendulum_force_cmd_t cmd;
    int cmd_fresh;
    int have_cmd;
    int64_t cmd_mono_ns;
    int timed_out;
    int64_t awaited_seq; /* lockstep: the sample whose answer we wait for */

    struct queued queue[QUEUE_LEN];
    size_t q_head, q_len;
    int64_t last_due_ns;

    struct plant_reading hist[HIST_LEN];

    struct counters n;
    int64_t truth_sent;  /* truth messages the socket took: what a recorder should have */
    struct qnt_hist late; /* us */
    int64_t late_bins[LATE_BINS];
    const char *summary_path;

    struct dcan dc; /* drive.source = can: the emulated CiA 402 drive (drive_can.c) */
    struct can_socket can; /* ... and its socket (drive_link.c) */

    /* One commander: the controller followed, the others and the forged counted (sender.h);
     * the card's own source. */
    struct sender_guard commander;
    int64_t source_id, source_start;
    struct auth_key key;
    int64_t told_switches; /* the commander last named in the log (its switch count), -1 none */
    int can_answered; /* lockstep: a SYNC applied the awaited sample (reset per sample) */

    struct judge judge; /* the summary's figures, from the true state at each truth instant */
};

static struct sim sim; /* large (queues): static, allocated once before the loop */
static volatile sig_atomic_t stop_flag;
static volatile sig_atomic_t dump_flag;

static void on_usr1(int sig)
{
    (void)sig;
    dump_flag = 1;
}

static void late_add(struct qnt_hist *l, int64_t late_ns)
{
    qnt_hist_add(l, late_ns > 0 ? (double)late_ns * 1e-3 : 0.0);
}

static int64_t malformed_total(const struct sim *s);

static void print_counters(FILE *f, const struct sim *s)
{
    fprintf(f,
            PROG ": counters: t=%.6f commands=%" PRId64 " malformed=%" PRId64 " foreign=%" PRId64
                 " non_finite=%" PRId64 " clamped=%" PRId64 " stale=%" PRId64
                 " overruns=%" PRId64 " slips=%" PRId64 " samples=%" PRId64
                 " samples_lost=%" PRId64 " republished=%" PRId64 " force_timeouts=%" PRId64
                 " queue_overflow=%" PRId64 " endstop_hits=%" PRId64 " dac_saturated=%" PRId64
                 " amp_saturated=%" PRId64 " late_mean_us=%.0f late_p99_us=%.0f"
                 " late_max_us=%.0f send_errors=%" PRId64 " commander=%016" PRIx64
                 " commands_foreign=%" PRId64 " foreign_source=%016" PRIx64
                 " commands_forged=%" PRId64 " commands_replayed=%" PRId64 "\n",
            s->pl.t, s->n.commands, malformed_total(s), s->n.foreign, s->n.non_finite, s->n.clamped,
            s->n.stale, s->n.overruns, s->n.slips, s->n.samples, s->n.samples_lost,
            s->n.republished, s->n.force_timeouts, s->n.queue_overflow, s->pl.count.endstop_hits,
            s->pl.count.dac_saturated, s->pl.count.amp_saturated,
            qnt_hist_mean(&s->late), qnt_hist_quantile(&s->late, 0.99),
            s->late.n ? s->late.max : 0.0, s->n.send_errors, (uint64_t)s->commander.follow.id,
            s->commander.follow.foreign, (uint64_t)s->commander.follow.foreign_id,
            s->commander.forged, s->commander.follow.replayed);
    fflush(f);
}

/* ---- bus input ---- */

static int64_t be64(const uint8_t *p)
{
    uint64_t v = 0;
    for (int i = 0; i < 8; i++) {
        v = (v << 8) | p[i];
    }
    return (int64_t)v;
}

/* A force command as decoded, or not: the fingerprint of another of our types is a message on
 * the wrong channel (counted as foreign); anything else that does not decode to the byte
 * (garbage, truncation, trailing bytes) is damage. @return 1 when @p m holds it. */
static int force_decoded(struct sim *s, const lcm_recv_buf_t *rbuf, pendulum_force_cmd_t *m)
{
    const int n = pendulum_force_cmd_t_decode(rbuf->data, 0, (int)rbuf->data_size, m);
    if (n >= 0 && (uint32_t)n == rbuf->data_size) {
        return 1;
    }
    const int64_t h = n < 0 && rbuf->data_size >= 8 ? be64(rbuf->data) : 0;
    if (h != 0 && (h == __pendulum_q8_sample_t_get_hash() ||
                   h == __pendulum_plant_truth_t_get_hash() ||
                   h == __pendulum_ctrl_status_t_get_hash() ||
                   h == __pendulum_drive_status_t_get_hash())) {
        s->n.foreign++;
    } else {
        s->n.malformed++;
    }
    return 0;
}

/* Who moves the plant goes into the log: once per commander taken up, and at the first command
 * of another source (the rest are counted: --summary, SIGUSR1). */
static void tell_commander(struct sim *s, enum sender_verdict v, int64_t source_id)
{
    const struct cmdr_follow *f = &s->commander.follow;
    if (v == SENDER_OURS && f->switches != s->told_switches) {
        fprintf(stderr, PROG ": following the commands of source %016" PRIx64 "\n",
                (uint64_t)f->id);
        s->told_switches = f->switches;
    }
    if (v == SENDER_FOREIGN && f->foreign == 1) {
        fprintf(stderr, PROG ": ignoring the commands of source %016" PRIx64
                        ", not the commander %016" PRIx64 "\n",
                (uint64_t)source_id, (uint64_t)f->id);
    }
}

static void on_force(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct sim *s = user;
    pendulum_force_cmd_t m;
    (void)channel;
    if (!force_decoded(s, rbuf, &m)) {
        return;
    }
    /* One commander: the others' commands are counted, never applied, and do not answer a
     * lockstep sample. */
    const enum sender_verdict v = sender_check(&s->commander, rbuf->data, rbuf->data_size,
                                               &SENDER_STAMP(m), os_mono_ns());
    tell_commander(s, v, m.source_id);
    if (v != SENDER_OURS) {
        return;
    }
    if (!isfinite(m.force)) {
        /* No voltage corresponds to NaN: the card keeps its last output. */
        s->n.non_finite++;
        return;
    }
    if (s->cfg.mode == SIM_LOCKSTEP && m.sample_seq != s->awaited_seq) {
        s->n.stale++;
        return;
    }
    s->n.commands++;
    s->cmd = m;
    s->cmd_fresh = 1;
    s->have_cmd = 1;
    s->cmd_mono_ns = os_mono_ns();
}

/* Handles what is waiting on the LCM socket now, without blocking. */
static void drain_lcm(struct sim *s)
{
    lcm_rx_drain(&s->rx, os_mono_ns() + DRAIN_LIMIT_NS);
}

/* Undecodable: the handler's count and what the receive path refused by size. */
static int64_t malformed_total(const struct sim *s)
{
    const struct lcm_rx_counters *r = lcm_rx_counters(&s->rx);
    return s->n.malformed + r->oversized + r->malformed;
}

/* The fresh command through the card, or zero once the held one is too old (real time). */
static void apply_command(struct sim *s, int64_t now_ns)
{
    if (s->cmd_fresh) {
        s->cmd_fresh = 0;
        s->timed_out = 0;
        if (plant_command(&s->pl, s->cmd.force, s->cmd.enable)) {
            s->n.clamped++;
        }
        return;
    }
    if (s->cfg.mode == SIM_REALTIME && !s->timed_out &&
        (!s->have_cmd || now_ns - s->cmd_mono_ns > (int64_t)(s->cfg.force_timeout * 1e9))) {
        plant_command(&s->pl, 0.0, 0);
        s->timed_out = 1;
        if (s->have_cmd) {
            s->n.force_timeouts++;
        }
    }
}

/* The force for the next step: the Q8's analog output (LCM), or the drive on the CAN link. */
static void drive_input(struct sim *s, int64_t now_ns)
{
    if (s->cfg.drive == SIM_DRIVE_CAN) {
        dcan_link_service(&s->dc, &s->can, now_ns, 0, NULL);
        plant_drive_force(&s->pl, dcan_step(&s->dc, s->cfg.step));
        return;
    }
    apply_command(s, now_ns);
}

/* Lockstep over CAN: the SYNC that applies the awaited sample's torque has come (in this
 * batch of frames or an earlier one since the sample was sent). */
static int can_answered(struct sim *s)
{
    dcan_link_service(&s->dc, &s->can, os_mono_ns(), (uint32_t)s->awaited_seq, &s->can_answered);
    return s->can_answered;
}

/* ---- bus output ---- */

/* The true state now: judged, and published unless sim.truth = none. */
static void observe_truth(struct sim *s)
{
    const int32_t flags = plant_flags(&s->pl);
    judge_add(&s->judge, s->pl.t, s->pl.x, s->pl.force,
              flags & (PLANT_FLAG_ENDSTOP_LEFT | PLANT_FLAG_ENDSTOP_RIGHT));
    if (s->cfg.truth_every == SIM_TRUTH_NONE) {
        return;
    }
    pendulum_plant_truth_t m;
    memset(&m, 0, sizeof m);
    m.utime = os_wall_us();
    m.seq = s->seq_truth++;
    m.t = s->pl.t;
    memcpy(m.x, s->pl.x, sizeof m.x);
    m.force = s->pl.force;
    m.force_cmd = s->pl.force_cmd;
    m.energy = model_energy(&s->pl.p, s->pl.x);
    m.flags = flags | (s->timed_out ? PLANT_FLAG_FORCE_TIMEOUT : 0);
    if (pendulum_plant_truth_t_publish(s->lcm, CH_TRUTH, &m) != 0) {
        s->n.send_errors++;
    } else {
        s->truth_sent++;
    }
}

static void make_sample(struct sim *s, const struct plant_reading *r, int64_t seq,
                        pendulum_q8_sample_t *m)
{
    memset(m, 0, sizeof *m);
    m->seq = seq;
    m->t_card = r->t;
    m->enc_cart = r->enc[0];
    m->enc_pend = r->enc[1];
    m->lockstep = s->cfg.mode == SIM_LOCKSTEP;
    m->flags = r->flags;
}

static void publish_sample(struct sim *s, pendulum_q8_sample_t *m)
{
    m->utime = os_wall_us();
    m->source_id = s->source_id;
    m->source_start = s->source_start;
    uint8_t buf[160];
    const int len = pendulum_q8_sample_t_encode(buf, 0, sizeof buf, m);
    if (len > 0) {
        auth_sign(&s->key, buf, (size_t)len);
    }
    if (len <= 0 || lcm_publish(s->lcm, CH_Q8, buf, (unsigned)len) != 0) {
        s->n.send_errors++;
    }
}

static void flush_queue(struct sim *s, int64_t now_ns)
{
    while (s->q_len > 0 && s->queue[s->q_head].due_ns <= now_ns) {
        publish_sample(s, &s->queue[s->q_head].msg);
        s->n.samples++;
        s->q_head = (s->q_head + 1) % QUEUE_LEN;
        s->q_len--;
    }
}

static void enqueue(struct sim *s, const pendulum_q8_sample_t *m, int64_t due_ns)
{
    if (s->q_len == QUEUE_LEN) {
        s->n.queue_overflow++;
        return;
    }
    if (!s->cfg.delay_reorder && due_ns < s->last_due_ns) {
        /* A serial link keeps the order: jitter delays a sample, never lets it overtake. */
        due_ns = s->last_due_ns;
    }
    s->last_due_ns = due_ns;
    /* Sorted by due time; with reordering a sample moves back past the later ones (few: only
     * those within the jitter band). */
    size_t pos = s->q_len;
    while (pos > 0 && s->queue[(s->q_head + pos - 1) % QUEUE_LEN].due_ns > due_ns) {
        s->queue[(s->q_head + pos) % QUEUE_LEN] = s->queue[(s->q_head + pos - 1) % QUEUE_LEN];
        pos--;
    }
    struct queued *q = &s->queue[(s->q_head + pos) % QUEUE_LEN];
    q->due_ns = due_ns;
    q->msg = *m;
    s->q_len++;
}

static int duration_reached(const struct sim *s)
{
    return s->cfg.duration > 0.0 && s->pl.t + 0.5 * s->cfg.step >= s->cfg.duration;
}

/* ---- real time ---- */

static int run_realtime(struct sim *s)
{
    const int64_t step_ns = (int64_t)llround(s->cfg.step * 1e9);
    const int64_t sample_every = llround(s->cfg.sample_period / s->cfg.step);
    /* Further behind than this and catching up would be a burst of samples: start afresh. */
    const int64_t slip_ns = 100000000;
    int64_t t0 = os_mono_ns();

    while (!stop_flag && !duration_reached(s)) {
        if (dump_flag) {
            dump_flag = 0;
            print_counters(stderr, s);
        }
        drain_lcm(s);
        drive_input(s, os_mono_ns());
        if (s->pl.steps % sample_every == 0) {
            struct plant_reading r;
            pendulum_q8_sample_t m;
            plant_read(&s->pl, &r);
            const int lost = plant_sample_lost(&s->pl);
            const double delay = plant_sample_delay(&s->pl);
            make_sample(s, &r, s->seq_q8++, &m);
            if (lost) {
                s->n.samples_lost++;
            } else {
                enqueue(s, &m, t0 + s->pl.steps * step_ns + (int64_t)llround(delay * 1e9));
            }
            if (s->cfg.truth_every != SIM_TRUTH_STEP) {
                observe_truth(s);
            }
        }
        if (s->cfg.truth_every == SIM_TRUTH_STEP) {
            observe_truth(s);
        }
        flush_queue(s, os_mono_ns());
        plant_step(&s->pl);

        const int64_t deadline = t0 + s->pl.steps * step_ns;
        int64_t now = os_mono_ns();
        if (now > deadline) {
            s->n.overruns++;
            if (now - deadline > slip_ns) {
                s->n.slips++;
                t0 += now - deadline;
                s->last_due_ns = 0;
            }
        }
        /* Sleep to the next step, waking for delayed samples that fall due before it. */
        while (!stop_flag && (now = os_mono_ns()) < deadline) {
            int64_t next = deadline;
            if (s->q_len > 0 && s->queue[s->q_head].due_ns < next) {
                next = s->queue[s->q_head].due_ns;
            }
            os_sleep_until(next);
            flush_queue(s, os_mono_ns());
        }
        late_add(&s->late, os_mono_ns() - deadline);
    }
    return 0;
}

/* ---- lockstep ---- */

/* @return 0 with the answer to the awaited sample, 1 when stopped, 2 when given up. */
static int await_command(struct sim *s, pendulum_q8_sample_t *m)
{
    const int64_t republish_ns = (int64_t)llround(s->cfg.lockstep_republish * 1e9);
    const int64_t give_up_ns = (int64_t)llround(s->cfg.lockstep_give_up * 1e9);
    const int64_t start = os_mono_ns();
    int64_t sent = start;
    struct pollfd pfd[2] = {{.fd = lcm_rx_fd(&s->rx), .events = POLLIN},
                            {.fd = cansock_fd(&s->can), .events = POLLIN}};

    while (!stop_flag) {
        if (dump_flag) {
            dump_flag = 0;
            print_counters(stderr, s);
        }
        drain_lcm(s);
        if (s->cfg.drive == SIM_DRIVE_CAN ? can_answered(s) : s->cmd_fresh) {
            return 0;
        }
        int64_t now = os_mono_ns();
        if (give_up_ns > 0 && now - start >= give_up_ns) {
            return 2;
        }
        if (now - sent >= republish_ns) {
            /* A controller that started after this sample was sent still gets going. */
            publish_sample(s, m);
            s->n.republished++;
            sent = now;
        }
        int64_t wait_ns = sent + republish_ns - now;
        int ms = (int)((wait_ns + 999999) / 1000000);
        if (ms < 1) {
            ms = 1;
        }
        poll(pfd, cansock_fd(&s->can) >= 0 ? 2 : 1, ms);
    }
    return 1;
}

static void lockstep_reading(struct sim *s, struct plant_reading *r)
{
    if (s->cfg.delay_mean <= 0.0) {
        plant_read(&s->pl, r);
        return;
    }
    /* Deterministic measurement delay: the encoders as they were `delay` of sim time ago. */
    const double delay = plant_sample_delay(&s->pl);
    int64_t back = llround(delay / s->cfg.step);
    if (back > s->pl.steps) {
        back = s->pl.steps;
    }
    if (back >= HIST_LEN) {
        back = HIST_LEN - 1;
    }
    *r = s->hist[(s->pl.steps - back) % HIST_LEN];
}

static int run_lockstep(struct sim *s)
{
    const int64_t substeps = llround(s->cfg.control_period / s->cfg.step);
    const int use_hist = s->cfg.delay_mean > 0.0;

    if (use_hist) {
        plant_read(&s->pl, &s->hist[0]);
    }
    for (int64_t k = 0; !stop_flag; k++) {
        struct plant_reading r;
        pendulum_q8_sample_t m;
        lockstep_reading(s, &r);
        const int lost = plant_sample_lost(&s->pl);
        if (s->cfg.truth_every != SIM_TRUTH_STEP || s->pl.steps == 0) {
            observe_truth(s);
        }
        if (duration_reached(s)) {
            break;
        }
        make_sample(s, &r, s->seq_q8++, &m);
        s->awaited_seq = m.seq;
        s->can_answered = 0;
        if (lost) {
            /* The controller never sees this sample: the card keeps its last output. */
            s->n.samples_lost++;
        } else {
            publish_sample(s, &m);
            s->n.samples++;
            const int rc = await_command(s, &m);
            if (rc == 1) {
                break;
            }
            if (rc == 2) {
                fprintf(stderr, PROG ": no force command for sample %" PRId64 " within %g s\n",
                        m.seq, s->cfg.lockstep_give_up);
                return 1;
            }
            if (s->cfg.drive != SIM_DRIVE_CAN) {
                apply_command(s, 0);
            }
        }
        for (int64_t i = 0; i < substeps; i++) {
            if (s->cfg.drive == SIM_DRIVE_CAN) {
                plant_drive_force(&s->pl, dcan_step(&s->dc, s->cfg.step));
            }
            plant_step(&s->pl);
            if (use_hist) {
                plant_read(&s->pl, &s->hist[s->pl.steps % HIST_LEN]);
            }
            if (s->cfg.truth_every == SIM_TRUTH_STEP) {
                observe_truth(s);
            }
        }
    }
    return 0;
}

/* ---- start-up ---- */

static void usage(FILE *f)
{
    fprintf(f,
            "usage: " PROG " [options]\n"
            "The PS600 cart-pole and its Quanser Q8 card over LCM: PENDULUM_Q8 (encoder counts),\n"
            "PENDULUM_TRUTH (true state), PENDULUM_FORCE in (the card's analog output).\n\n"
            "options:\n"
            "  --config FILE         INI file read over the defaults (before any --set)\n"
            "  --set SECTION.KEY=V   one key, after the file; repeatable, in order\n"
            "  --drive lcm|can       = --set drive.source=...; can: a CiA 402 drive on can.interface\n"
            "  --lockstep            = --set sim.mode=lockstep\n"
            "  --realtime            = --set sim.mode=realtime\n"
            "  --duration S          = --set sim.duration=S (simulated seconds, then exit 0)\n"
            "  --seed N              = --set sim.seed=N\n"
            "  --summary FILE        write the run's counters and timing as JSON at exit\n"
            "                        (schema in README.md, \"Results as data\")\n"
            "  --check-config        validate, print the effective configuration, exit 0 or 78\n"
            "  --help                this text and every configuration key\n\n"
            "exit status: 0 done or stopped by SIGTERM/SIGINT, 1 run-time failure,\n"
            "64 bad command line, 78 bad configuration. SIGUSR1 prints the counters.\n\n"
            "configuration keys (section, key: help (default; range unit)):\n");
}

static const struct opts_alias aliases[] = {
    {"drive", "drive.source=%s"},   {"lockstep", "sim.mode=lockstep"},
    {"realtime", "sim.mode=realtime"}, {"duration", "sim.duration=%s"},
    {"seed", "sim.seed=%s"},
};

/* The commander to follow and the shared key, at configuration time: --check-config refuses
 * what the start would. @return 0, or -1 with @p e. */
static int bus_setup(struct sim *s, struct cfg_error *e)
{
    int64_t fixed;
    if (bus_cfg_commander_fail(&s->cfgt, s->cfg.commander, &fixed, e) != 0 ||
        bus_cfg_key_fail(&s->cfgt, s->cfg.key_file, &s->key, e) != 0) {
        return -1;
    }
    const struct sender_policy commander = {.key = &s->key, .fixed_id = fixed,
                                            .quiet_s = s->cfg.bus_quiet,
                                            .window_s = s->cfg.replay_window,
                                            .self_start_us = os_wall_us(),
                                            .follow_unsigned = 1};
    sender_guard_init(&s->commander, &commander);
    s->told_switches = -1;
    return 0;
}

/* @return -1 to go on, else the exit status. */
static int configure(struct sim *s, int argc, char **argv, int *check_only)
{
    static struct opts o;
    struct cfg_error e;
    int rc = opts_parse(&o, PROG, argc, argv, aliases, sizeof aliases / sizeof aliases[0]);
    if (rc) {
        return rc;
    }
    if (sim_config_init(&s->cfgt, &s->cfg, &e) != 0) {
        cfg_error_print(stderr, PROG, &e);
        return CFG_EXIT_CONFIG;
    }
    if (o.help) {
        usage(stdout);
        cfg_print_help(stdout, &s->cfgt);
        return 0;
    }
    if (o.config && cfg_load_file(&s->cfgt, o.config, &e) != 0) {
        cfg_error_print(stderr, PROG, &e);
        return CFG_EXIT_CONFIG;
    }
    for (int i = 0; i < o.nsets; i++) {
        if (cfg_set(&s->cfgt, o.sets[i], &e) != 0) {
            cfg_error_print(stderr, PROG, &e);
            return CFG_EXIT_CONFIG;
        }
    }
    if (sim_config_check(&s->cfgt, &s->cfg, &e) != 0 || bus_setup(s, &e) != 0) {
        cfg_error_print(stderr, PROG, &e);
        return CFG_EXIT_CONFIG;
    }
    *check_only = o.check_only;
    s->summary_path = o.summary;
    return -1;
}

/* The run's figures from the true state, and the settings they were taken with. */
static void write_judge(struct summary *j, const struct judge *jd)
{
    struct judge_figures r;
    judge_report(jd, &r);
    summary_object(j, "judge");
    summary_num(j, "last", jd->cfg.last);
    summary_num(j, "up_band", jd->cfg.up_band);
    summary_num(j, "end_band", jd->cfg.end_band);
    summary_int(j, "samples_truth", r.samples);
    summary_num(j, "t_end", r.t_end);
    summary_num(j, "swingup_time", r.swingup_time);
    summary_num(j, "up_time", r.up_time);
    summary_num(j, "rms_angle_last", r.rms_angle_last);
    summary_num(j, "max_angle_last", r.max_angle_last);
    summary_num(j, "rms_cart_last", r.rms_cart_last);
    summary_num(j, "rms_force_last", r.rms_force_last);
    summary_num(j, "max_abs_cart", r.max_abs_cart);
    summary_num(j, "max_abs_force", r.max_abs_force);
    summary_int(j, "endstop_samples", r.endstop_samples);
    summary_bool(j, "upright_at_end", r.upright_at_end);
    summary_end(j);
}

/* The whole run as data (--summary): the schema of README.md, "Results as data". */
static int write_summary(const struct sim *s, int status)
{
    struct summary j;
    if (summary_open(&j, s->summary_path, PROG) != 0) {
        return -1;
    }
    summary_object(&j, PROG);
    summary_str(&j, "mode", s->cfg.mode == SIM_LOCKSTEP ? "lockstep" : "realtime");
    summary_int(&j, "exit_status", status);
    summary_num(&j, "t", s->pl.t);
    summary_int(&j, "steps", s->pl.steps);
    const struct counters *n = &s->n;
    const struct {
        const char *key;
        int64_t v;
    } c[] = {
        {"commands", n->commands},         {"malformed", malformed_total(s)},
        {"foreign", n->foreign},           {"non_finite", n->non_finite},
        {"clamped", n->clamped},           {"stale", n->stale},
        {"overruns", n->overruns},         {"slips", n->slips},
        {"samples", n->samples},           {"samples_lost", n->samples_lost},
        {"republished", n->republished},   {"force_timeouts", n->force_timeouts},
        {"queue_overflow", n->queue_overflow}, {"send_errors", n->send_errors},
        {"truth_sent", s->truth_sent},     {"endstop_hits", s->pl.count.endstop_hits},
        {"dac_saturated", s->pl.count.dac_saturated},
        {"amp_saturated", s->pl.count.amp_saturated},
        /* One commander: the source followed (0: none yet), commands of other sources, times
         * another was taken up after a quiet bus; with authentication, the refused ones. */
        {"commander_id", s->commander.follow.id},
        {"commands_foreign", s->commander.follow.foreign},
        {"commander_switches", s->commander.follow.switches},
        {"commands_forged", s->commander.forged},
        {"commands_replayed", s->commander.follow.replayed},
        {"rx_datagrams", lcm_rx_counters(&s->rx)->datagrams},
        {"rx_oversized", lcm_rx_counters(&s->rx)->oversized},
        {"rx_not_lcm", lcm_rx_counters(&s->rx)->not_lcm},
        {"rx_foreign_channel", lcm_rx_counters(&s->rx)->foreign},
        {"rx_kernel_drops", lcm_rx_counters(&s->rx)->kernel_drops},
        {"rx_drains_cut", lcm_rx_counters(&s->rx)->drains_cut},
    };
    for (size_t i = 0; i < sizeof c / sizeof c[0]; i++) {
        summary_int(&j, c[i].key, c[i].v);
    }
    /* Real time only: lockstep has no deadlines to be late for. */
    const struct qnt_hist *l = &s->late;
    summary_object(&j, "lateness_us");
    summary_int(&j, "n", l->n);
    summary_num(&j, "min", l->n ? l->min : NAN);
    summary_num(&j, "mean", l->n ? qnt_hist_mean(l) : NAN);
    summary_num(&j, "p50", l->n ? qnt_hist_quantile(l, 0.5) : NAN);
    summary_num(&j, "p99", l->n ? qnt_hist_quantile(l, 0.99) : NAN);
    summary_num(&j, "max", l->n ? l->max : NAN);
    summary_num(&j, "bin", LATE_BIN_US);
    summary_end(&j);
    write_judge(&j, &s->judge);
    summary_end(&j);
    return summary_close(&j);
}

/* LCM: liblcm to publish, the bounded receive path (lcm_rx.h) for PENDULUM_FORCE.
 * @return 0, or 1 with the reason on stderr (nothing left open). */
static int open_bus(struct sim *s)
{
    s->lcm = lcm_create(s->cfg.lcm_url[0] ? s->cfg.lcm_url : NULL);
    if (!s->lcm) {
        fprintf(stderr, PROG ": lcm_create(%s) failed\n",
                s->cfg.lcm_url[0] ? s->cfg.lcm_url : "default");
        return 1;
    }
    const char *why = lcm_rx_open(&s->rx, s->cfg.lcm_url);
    if (why) {
        fprintf(stderr, PROG ": cannot receive " CH_FORCE ": %s\n", why);
        lcm_destroy(s->lcm);
        return 1;
    }
    /* Bounded by the type's size only: on_force tells another type from damage itself, and
     * force_cmd_t has no string for the decoder to allocate. */
    lcm_rx_subscribe_unchecked(&s->rx, CH_FORCE, MSG_FORCE_CMD, on_force, s);
    return 0;
}

static void close_bus(struct sim *s)
{
    lcm_rx_close(&s->rx);
    lcm_destroy(s->lcm);
}

/* SCHED_FIFO for the real-time loop when asked; refused, it runs on without. LCM receives in
 * this thread (lcm_rx.h): liblcm starts no reader thread here. */
static void take_realtime(const struct sim *s)
{
    if (s->cfg.mode != SIM_REALTIME || s->cfg.rt_priority <= 0) {
        return;
    }
    char msg[256];
    if (os_set_realtime(s->cfg.rt_priority, msg, sizeof msg) != 0) {
        fprintf(stderr, PROG ": warning: %s; running without real-time priority\n", msg);
    } else if (msg[0]) {
        fprintf(stderr, PROG ": %s\n", msg);
    }
}

/* The start after the configuration: the card's source, the bus, the signals, the plant, the
 * judge, the drive. @return 0, or 1 with the reason on stderr (nothing left open). */
static int sim_init(struct sim *s)
{
    /* The card's source for this power-on: a random id and the start. */
    if (cmdr_new_id(&s->source_id) != 0) {
        fprintf(stderr, PROG ": getrandom: %s\n", strerror(errno));
        return 1;
    }
    s->source_start = os_wall_us();
    qnt_hist_init(&s->late, s->late_bins, LATE_BINS, LATE_BIN_US);
    if (open_bus(s) != 0) {
        return 1;
    }
    os_handle_stop_signals(&stop_flag);
    signal(SIGUSR1, on_usr1);
    take_realtime(s);
    plant_init(&s->pl, &s->cfg);
    if (judge_init(&s->judge, &s->cfg.judge, sim_config_truth_interval(&s->cfg)) != 0) {
        fprintf(stderr, PROG ": cannot allocate the judge's window: %s\n", strerror(errno));
        goto out_bus;
    }
    dcan_init(&s->dc, &s->cfg.can, os_mono_ns());
    cansock_init(&s->can);
    if (s->cfg.drive == SIM_DRIVE_CAN) {
        char msg[256];
        if (dcan_link_open(&s->can, &s->dc, s->cfg.can_interface, msg, sizeof msg) != 0) {
            fprintf(stderr, PROG ": drive.source = can: %s\n", msg);
            judge_finalise(&s->judge);
            goto out_bus;
        }
    }
    s->timed_out = 1; /* no command yet: zero force */
    return 0;
out_bus:
    close_bus(s);
    return 1;
}

int main(int argc, char **argv)
{
    struct sim *s = &sim;
    int check_only = 0;
    const int rc = configure(s, argc, argv, &check_only);
    if (rc >= 0) {
        return rc;
    }
    if (check_only) {
        cfg_write(stdout, &s->cfgt);
        return 0;
    }
    if (sim_init(s) != 0) {
        return 1;
    }
    fprintf(stderr, PROG ": %s, step %g s, %s %g s, stops at +-%g m\n",
            s->cfg.mode == SIM_LOCKSTEP ? "lockstep" : "real time", s->cfg.step,
            s->cfg.mode == SIM_LOCKSTEP ? "control period" : "sample period",
            s->cfg.mode == SIM_LOCKSTEP ? s->cfg.control_period : s->cfg.sample_period,
            s->pl.stop);
    os_notify("READY=1");

    const int status = s->cfg.mode == SIM_LOCKSTEP ? run_lockstep(s) : run_realtime(s);

    os_notify("STOPPING=1");
    print_counters(stderr, s);
    cansock_close(&s->can);
    close_bus(s);
    const int summary_failed = s->summary_path && write_summary(s, status) != 0;
    if (summary_failed) {
        fprintf(stderr, PROG ": cannot write the summary %s: %s\n", s->summary_path,
                strerror(errno));
    }
    judge_finalise(&s->judge);
    return summary_failed && !status ? 1 : status;
}
