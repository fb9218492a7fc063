/*
 * The 200 Hz loop. One period: sense (newest Q8 sample, drive state, operator command), estimate
 * (counts to SI, the state estimate, the loop's time on the card's clock), supervise (sup_step:
 * the mode and the action), act (adopt or post a swing-up plan, the online LTV gain, force on
 * PENDULUM_FORCE). Runs in a thread of its own (SCHED_FIFO when allowed); everything it needs is
 * laid out by loop_init, with the planner's worker thread (planner.h), so a period allocates
 * nothing, blocks on nothing and writes no file; events go to the status thread through a ring
 * (shared.h). Real time: absolute deadlines on CLOCK_MONOTONIC. Lockstep: one period per sample
 * (and, in the period a plan is due, a wait for it: planner.h).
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
 * Runs until loop_shared.stop: the body of the real-time thread. Opens its LCM first: a
 * receive socket of its own (lcm_rx.h: PENDULUM_Q8, PENDULUM_FORCE, read by this thread each
 * period until empty), liblcm for publishing. Samples pass the plausibility check (plausible.h)
 * before they count. @return 0, or -1 when LCM could not start (loop_shared.rx_error says why).
 */
int loop_run(struct loop *l);

/** Sets loop_shared.stop and wakes the loop from a lockstep wait for a sample, so that it
 *  leaves at once (the main thread, on SIGTERM). */
void loop_stop(struct loop *l);

void loop_finalise(struct loop *l);

#endif
