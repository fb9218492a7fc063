/*
 * The status side of the daemon (normal priority): turns the loop's snapshots and timings into
 * PENDULUM_CTRL at about 10 Hz, keeps whole-run timing figures, and feeds the systemd watchdog
 * while the loop is healthy.
 */
#ifndef PENDULUMD_STATUS_H
#define PENDULUMD_STATUS_H

#include <lcm/lcm.h>
#include <stdio.h>

#include "pendulum/quantile.h"
#include "settings.h"
#include "shared.h"

/* Whole-run distribution of one timing, 1 us bins up to 20 ms. */
#define STATUS_HIST_BINS 20000

struct status {
    const struct daemon_settings *s;
    struct loop_shared *sh;
    lcm_t *lcm;                  /* its own instance: never contends with the loop's */
    int64_t seq;
    struct qnt_hist lat_run, comp_run;   /* us; latency in real time only */
    int64_t lat_bins[STATUS_HIST_BINS], comp_bins[STATUS_HIST_BINS];
};

int status_init(struct status *st, const struct daemon_settings *s, struct loop_shared *sh);

/**
 * Handles PENDULUM_DRIVE messages as they come until CLOCK_MONOTONIC reaches @p deadline_ns
 * (the status thread's sleep): a drive fault reaches the loop within a period.
 */
void status_wait_until(struct status *st, int64_t deadline_ns);

/** Drains the timing ring and publishes one PENDULUM_CTRL. */
void status_publish(struct status *st);

/**
 * The last PENDULUM_CTRL, once the loop has stopped: its timing fields hold the whole run's
 * figures (min, mean, p99, max) instead of the last window's, like the summary.
 */
void status_publish_final(struct status *st);

/** Periods the loop has run so far (from its snapshot), or -1 while it is being written. */
int64_t status_periods(struct status *st);

/** The loop's mode (ctrl_status_t MODE_*), or -1 while its snapshot is being written. */
int status_mode(struct status *st);

/** "MODE: reason" of the loop's latest period, for sd_notify STATUS=. */
const char *status_mode_text(struct status *st);

/** Whole-run figures: latency and compute min / mean / p99 / max, overruns. */
void status_print_summary(struct status *st, FILE *f);

/**
 * The same figures as data (--summary): every counter of PENDULUM_CTRL, latency and compute
 * min / mean / p50 / p99 / max, the loop's allocations and page faults, the final mode and
 * reason, written atomically to @p path (schema in README.md, "Results as data").
 * @return 0, or -1 with errno set.
 */
int status_write_summary(struct status *st, const char *path, int exit_status);

void status_finalise(struct status *st);

#endif
