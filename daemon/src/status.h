/*
 * The status side of the daemon (normal priority): turns the loop's snapshots and timings into
 * PENDULUM_CTRL at about 10 Hz, keeps whole-run timing figures, and feeds the systemd watchdog
 * while the loop is healthy.
 */
#ifndef PENDULUMD_STATUS_H
#define PENDULUMD_STATUS_H

#include <lcm/lcm.h>
#include <signal.h>
#include <stdio.h>

#include "pendulum/commander.h"
#include "pendulum/lcm_rx.h"
#include "pendulum/opcmd.h"
#include "pendulum/quantile.h"
#include "pendulum/sender.h"
#include "settings.h"
#include "shared.h"

/* Whole-run distribution of one timing, 1 us bins up to 20 ms. */
#define STATUS_HIST_BINS 20000
/* The same of one part of a period's compute time, up to 2 ms (each part is a few us). */
#define STATUS_PART_BINS 2000
/* The parts of shared.h's enum loop_part, and what they leave of the compute time. */
#define STATUS_PARTS (LOOP_PARTS + 1)


struct status {
    const struct daemon_settings *s;
    struct loop_shared *sh;
    lcm_t *lcm;                  /* its own instance, publishing only */
    struct lcm_rx rx;            /* PENDULUM_DRIVE, PENDULUM_OPERATOR (lcm_rx.h) */
    int64_t seq;
    struct qnt_hist lat_run, comp_run;   /* us; latency in real time only */
    int64_t lat_bins[STATUS_HIST_BINS], comp_bins[STATUS_HIST_BINS];
    struct qnt_hist s2f_run, age_run;    /* us; sample to force, sample age at use */
    int64_t s2f_bins[STATUS_HIST_BINS], age_bins[STATUS_HIST_BINS];
    struct qnt_hist part_run[STATUS_PARTS];  /* us; where the compute time went */
    int64_t part_bins[STATUS_PARTS][STATUS_PART_BINS];
    struct loop_snapshot snap;   /* the loop's, read once per pass */
    int64_t event_seq;
    long events_lost_told;       /* events.lost already reported on PENDULUM_EVENT */
    int told_role;               /* the commander role and other source last logged */
    int64_t told_other;
    int cpu_latency_held_us;     /* the PM QoS request main() holds, -1: none */
    struct sender_guard bridge;  /* the CAN bridge followed on PENDULUM_DRIVE */
    struct opcmd_guard operators;/* who may give an operator command */
};

int status_init(struct status *st, const struct daemon_settings *s, struct loop_shared *sh);

/**
 * Handles PENDULUM_DRIVE and PENDULUM_OPERATOR messages, and publishes the loop's events, as
 * they come until CLOCK_MONOTONIC reaches @p deadline_ns (the status thread's sleep): a drive
 * fault or a command reaches the loop within a period, an event the bus within a wake-up.
 */
void status_wait_until(struct status *st, int64_t deadline_ns);

/**
 * The last PENDULUM_CTRL, once the loop has stopped: its timing fields hold the whole run's
 * figures (min, mean, p99, max) instead of the last window's, like the summary.
 */
void status_publish_final(struct status *st);

/**
 * The status side until @p *stop (a signal) or the loop has exited: PENDULUM_CTRL at
 * status.rate (in lockstep per status period of loop periods), sd_notify READY=1 once the loop
 * runs, STATUS= on each change of mode, WATCHDOG=1 at half its interval while the
 * loop wakes up, events as they come.
 */
void status_run(struct status *st, const volatile sig_atomic_t *stop);

/** Whole-run figures: latency and compute min / mean / p99 / max, overruns. */
void status_print_summary(struct status *st, FILE *f);

/**
 * The same figures as data (--summary): every counter of PENDULUM_CTRL, latency and compute
 * min / mean / p50 / p99 / max, sample to force and sample age at use, the compute time's
 * parts, the phase lock, the loop's allocations and page faults, the final mode and reason, written atomically to @p path (schema in README.md, "Results as data").
 * @return 0, or -1 with errno set.
 */
int status_write_summary(struct status *st, const char *path, int exit_status);

void status_finalise(struct status *st);

#endif
