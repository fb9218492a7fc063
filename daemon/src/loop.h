/*
 * The 200 Hz loop: newest Q8 sample -> SI -> state estimate -> supervisor -> online LTV gain ->
 * force on PENDULUM_FORCE. Runs in a thread of its own (SCHED_FIFO when allowed); everything it
 * needs is laid out by loop_init, so a period allocates nothing, blocks on nothing and writes
 * no file. Real time: absolute deadlines on CLOCK_MONOTONIC. Lockstep: one period per sample.
 */
#ifndef PENDULUMD_LOOP_H
#define PENDULUMD_LOOP_H

#include "settings.h"
#include "shared.h"

struct loop;

/** @return the loop, or NULL with the reason in @p msg. Allocates everything it will use. */
struct loop *loop_init(const struct daemon_settings *s, struct loop_shared *sh, char *msg,
                       size_t msglen);

/**
 * Runs until loop_shared.stop: the body of the real-time thread. Creates its LCM instance first,
 * so that liblcm's receive thread inherits this thread's real-time priority (the samples it
 * delivers are what the loop waits for). @return 0, or -1 when LCM could not start.
 */
int loop_run(struct loop *l);

void loop_finalise(struct loop *l);

#endif
