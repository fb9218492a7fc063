#include "planner.h"

#include <errno.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pendulum/os.h"

enum { PLAN_IDLE, PLAN_WORKING, PLAN_DONE };

struct planner {
    const struct ctl *k;
    struct ctl_plan plan;
    void *mem;
    double period;
    int lockstep;
    pthread_t thread;
    int started;
    sem_t work;                /* posted by the loop: a request (or stop) */
    sem_t done;                /* posted by the worker after each plan: lockstep's wait */
    atomic_int state;          /* PLAN_*: the hand-over between the threads */
    atomic_int stop;
    /* Written by the loop before it posts, read by the worker after sem_wait. */
    double x[MODEL_NX];
    /* The loop's alone. */
    double t_due;
    int live;                  /* the result is still wanted */
    int done_taken;            /* this plan's `done` post has been consumed */
};

static void *worker(void *arg)
{
    struct planner *p = arg;
    for (;;) {
        while (sem_wait(&p->work) != 0 && errno == EINTR) {
        }
        if (atomic_load(&p->stop)) {
            return NULL;
        }
        ctl_plan_swingup(p->k, p->x, &p->plan);
        /* Posted before DONE is stored: a loop that sees DONE finds the post there to take, so
         * no post of this plan is left over to end the next plan's lockstep wait early. */
        sem_post(&p->done);
        atomic_store_explicit(&p->state, PLAN_DONE, memory_order_release);
    }
}

struct planner *planner_init(const struct ctl_config *cc, const struct ctl *k, double period,
                             int lockstep, char *msg, size_t msglen)
{
    struct planner *p = calloc(1, sizeof *p);
    if (!p) {
        snprintf(msg, msglen, "out of memory");
        return NULL;
    }
    p->k = k;
    p->period = period;
    p->lockstep = lockstep;
    const size_t n = ctl_plan_memsize(cc);
    p->mem = n ? calloc(1, n) : NULL;
    const char *why = p->mem ? ctl_plan_init(cc, &p->plan, p->mem) : "cannot allocate the plan";
    if (why) {
        snprintf(msg, msglen, "planner: %s", why);
        goto out_free;
    }
    if (sem_init(&p->work, 0, 0) != 0) {
        snprintf(msg, msglen, "planner: sem_init: %s", strerror(errno));
        goto out_free;
    }
    if (sem_init(&p->done, 0, 0) != 0) {
        snprintf(msg, msglen, "planner: sem_init: %s", strerror(errno));
        goto out_work;
    }
    /* Normal priority whoever creates it: planning must never hold up the loop. */
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setinheritsched(&attr, PTHREAD_EXPLICIT_SCHED);
    pthread_attr_setschedpolicy(&attr, SCHED_OTHER);
    const int rc = pthread_create(&p->thread, &attr, worker, p);
    pthread_attr_destroy(&attr);
    if (rc != 0) {
        snprintf(msg, msglen, "planner: cannot start its thread: %s", strerror(rc));
        goto out_done;
    }
    p->started = 1;
    return p;

out_done:
    sem_destroy(&p->done);
out_work:
    sem_destroy(&p->work);
out_free:
    free(p->mem);
    free(p);
    return NULL;
}

void planner_finalise(struct planner *p)
{
    if (!p) {
        return;
    }
    if (p->started) {
        atomic_store(&p->stop, 1);
        sem_post(&p->work);
        pthread_join(p->thread, NULL);
    }
    sem_destroy(&p->work);
    sem_destroy(&p->done);
    free(p->mem);
    free(p);
}

int planner_post(struct planner *p, const double x[MODEL_NX], double t_due)
{
    if (atomic_load_explicit(&p->state, memory_order_acquire) != PLAN_IDLE) {
        return -1;
    }
    memcpy(p->x, x, sizeof p->x);
    p->t_due = t_due;
    p->live = 1;
    p->done_taken = 0;
    atomic_store_explicit(&p->state, PLAN_WORKING, memory_order_release);
    sem_post(&p->work);
    return 0;
}

/* Each plan posts `done` once: taken here, so that the count never grows. */
static void take_done(struct planner *p, int wait)
{
    if (p->done_taken) {
        return;
    }
    if (wait) {
        while (sem_wait(&p->done) != 0 && errno == EINTR) {
        }
        p->done_taken = 1;
    } else if (sem_trywait(&p->done) == 0) {
        p->done_taken = 1;
    }
}

enum sup_plan planner_poll(struct planner *p, double t, enum ref_status *status,
                           int64_t *waited_ns)
{
    const double half = 0.5 * p->period;
    *waited_ns = 0;
    int s = atomic_load_explicit(&p->state, memory_order_acquire);
    if (s == PLAN_IDLE) {
        return SUP_PLAN_IDLE;
    }
    if (s == PLAN_WORKING && p->live && p->lockstep && t >= p->t_due - half) {
        const int64_t t0 = os_mono_ns();
        take_done(p, 1);
        /* The worker stores DONE right after its post: a few instructions. But the post wakes
         * this SCHED_FIFO thread, which can take the worker's CPU from it, and on a loaded host
         * the other CPU may be busy: a pure spin then starves the worker until it gives up and
         * the plan is LATE (not deterministic). So it sleeps between looks, up to a second. */
        for (int look = 0; look < 20000; look++) {
            s = atomic_load_explicit(&p->state, memory_order_acquire);
            if (s != PLAN_WORKING) {
                break;
            }
            if (look >= 100) {
                os_sleep_until(os_mono_ns() + 50000);
            }
        }
        *waited_ns = os_mono_ns() - t0;
    }
    if (s == PLAN_WORKING) {
        if (p->live && t > p->t_due + half) {
            p->live = 0;
            return SUP_PLAN_LATE;
        }
        return SUP_PLAN_PENDING;
    }
    take_done(p, 0);
    if (!p->live) {
        /* A plan thrown away (late, or not wanted any more) has finished: free again. */
        atomic_store_explicit(&p->state, PLAN_IDLE, memory_order_release);
        return SUP_PLAN_IDLE;
    }
    if (t < p->t_due - half) {
        return SUP_PLAN_PENDING;
    }
    if (t > p->t_due + half) {
        p->live = 0;
        atomic_store_explicit(&p->state, PLAN_IDLE, memory_order_release);
        return SUP_PLAN_LATE;
    }
    *status = p->plan.status;
    return p->plan.status == REF_OK ? SUP_PLAN_READY : SUP_PLAN_FAILED;
}

void planner_adopt(struct planner *p, struct ctl *k)
{
    ctl_plan_adopt(k, &p->plan, p->t_due);
    planner_discard(p);
}

void planner_discard(struct planner *p)
{
    p->live = 0;
    if (atomic_load_explicit(&p->state, memory_order_acquire) == PLAN_DONE) {
        atomic_store_explicit(&p->state, PLAN_IDLE, memory_order_release);
    }
}
