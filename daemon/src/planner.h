/*
 * Swing-up planning off the loop: a worker thread of normal priority makes the swing-up
 * reference (ctl_plan_swingup: the energy-control simulation and its LQR catch, 0.4 ms, up to
 * about 3 ms) into a second buffer while the loop goes on; the loop takes it over with
 * ctl_plan_adopt. The hand-over is one atomic state word (release by the worker, acquire by the
 * loop): the worker touches the buffer only between a post and its DONE, the loop only after.
 *
 * Timing: a plan is asked for the state predicted to a due time (the loop's time plus the
 * supervisor's lead, supervisor.plan_lead at first) and is adopted in the period of that time. A plan not ready by then is
 * thrown away (SUP_PLAN_LATE): the supervisor asks again from the state at that time with twice
 * the lead, and goes to SAFE when no plan has come within supervisor.plan_timeout.
 *
 * Lockstep: the loop waits for the worker at the due period (planner_poll blocks there), so
 * that the plan and the period it starts in are the same in every run: deterministic. That wait
 * is lockstep's pacing, like the wait for a sample, and is reported apart from the compute time.
 * Real time: planner_poll never blocks.
 *
 * All memory and the thread are made by planner_init; nothing allocates afterwards.
 */
#ifndef PENDULUMD_PLANNER_H
#define PENDULUMD_PLANNER_H

#include <stddef.h>
#include <stdint.h>

#include "pendulum/controller.h"
#include "supervisor.h"

struct planner;

/** Plan buffer and worker thread for controller @p k. @return NULL with the reason in @p msg. */
struct planner *planner_init(const struct ctl_config *cc, const struct ctl *k, double period,
                             int lockstep, char *msg, size_t msglen);

/** Stops and joins the worker. NULL is fine. */
void planner_finalise(struct planner *p);

/**
 * Asks for a swing-up plan from @p x, to start at loop time @p t_due. Only when the last
 * poll said SUP_PLAN_IDLE. @return 0, or -1 when the worker is busy (nothing posted).
 */
int planner_post(struct planner *p, const double x[MODEL_NX], double t_due);

/**
 * What the plan is doing at loop time @p t (the loop's side, once a period). After
 * SUP_PLAN_READY or SUP_PLAN_FAILED the loop calls planner_adopt or planner_discard in the same
 * period. @p status: the plan's ref_status with READY and FAILED. @p waited_ns: time this call
 * blocked (lockstep only), else 0.
 */
enum sup_plan planner_poll(struct planner *p, double t, enum ref_status *status,
                           int64_t *waited_ns);

/** Makes the ready plan the active reference of @p k from its due time. */
void planner_adopt(struct planner *p, struct ctl *k);

/** Drops a ready or failed plan: the worker is free again. */
void planner_discard(struct planner *p);

#endif
