/*
 * pendulumd: swings the PS600 pendulum up and balances it with the paper's LTV predictive
 * control, at 200 Hz under SCHED_FIFO, over LCM.
 *
 * Start-up and shutdown read as two lists (configure() and run_daemon(), then stop_daemon()):
 *   start-up: command line, settings_load, stop signals, loop_init (controller, estimator,
 *             planner thread), lock memory, status_init (its LCM, the event fd), loop thread;
 *             then status_run, the status side, until a stop signal;
 *   shutdown: STOPPING=1, stop flag (the loop sends zero force and leaves), join, last status and
 *             events, summary, status_finalise, loop_finalise: the start-up in reverse, on one
 *             cleanup path that a failed start-up joins at its own step.
 * The real-time policy (SCHED_FIFO, locked memory, required or preferred) is decided once, in
 * rt_policy_of().
 */
#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "loop.h"
#include "pendulum/opts.h"
#include "pendulum/os.h"
#include "status.h"

#define STACK_PREFAULT (256 * 1024)

static volatile sig_atomic_t stop_signal;

static void usage(FILE *f)
{
    fprintf(f,
            "usage: pendulumd [--config FILE] [--set section.key=value]... [--lockstep]\n"
            "                 [--summary FILE] [--check-config] [--help]\n"
            "\n"
            "Swings the pendulum up and balances it; talks to the plant over LCM\n"
            "(PENDULUM_Q8 in, PENDULUM_FORCE out, PENDULUM_CTRL status at about 10 Hz).\n"
            "\n"
            "  -c, --config FILE     read settings from an INI file (see daemon/pendulumd.ini)\n"
            "  -s, --set S.K=V       override one setting (repeatable; applied after the file)\n"
            "      --lockstep        tick on each Q8 sample (same as --set loop.lockstep=true)\n"
            "      --summary FILE    write the run's counters and timing as JSON at exit\n"
            "                        (schema in README.md, \"Results as data\")\n"
            "      --check-config    validate, print the effective settings, exit 0 or 78\n"
            "  -h, --help            this text and every setting\n"
            "\n"
            "Exit status: 0 stopped by SIGTERM/SIGINT (zero force sent), 1 start-up failure,\n"
            "64 bad command line, 78 invalid configuration (file:line and reason on stderr).\n"
            "\nSettings ([section] key: meaning, default, range):\n");
    settings_print_help(f);
}

/*
 * The real-time policy, decided once from loop.realtime and loop.lock_memory: whether the loop
 * thread asks for SCHED_FIFO, whether memory is locked, and whether a refusal stops the start.
 */
struct rt_policy_plan {
    int fifo;                    /* the loop thread asks for SCHED_FIFO (and its CPU) */
    int lock;                    /* mlockall and the stacks prefaulted */
    int required;                /* a refusal of either stops the daemon */
};

static struct rt_policy_plan rt_policy_of(const struct daemon_settings *s)
{
    struct rt_policy_plan p = {
        .fifo = s->realtime != RT_OFF,
        .lock = s->realtime != RT_OFF && s->lock_memory,
        .required = s->realtime == RT_REQUIRED,
    };
    return p;
}

/* A refusal: an error when required, else a warning and run on. @return -1 to stop. */
static int rt_refused(const struct rt_policy_plan *p, const char *what, const char *fallback)
{
    if (p->required) {
        fprintf(stderr, "pendulumd: %s (loop.realtime = required)\n", what);
        return -1;
    }
    fprintf(stderr, "pendulumd: warning: %s; %s\n", what, fallback);
    return 0;
}

struct rt_arg {
    const struct daemon_settings *s;
    struct rt_policy_plan rt;
    struct loop *loop;
    struct loop_shared *sh;
    int rc;                      /* 0 ran, -1 LCM failed, -2 real time required but refused */
};

/*
 * The loop thread switches itself to SCHED_FIFO, then loop_run opens its LCM: its own receive
 * socket, read by this thread (lcm_rx.h), and liblcm for publishing only.
 */
static void *rt_thread(void *p)
{
    struct rt_arg *a = p;
    const struct daemon_settings *s = a->s;
    char msg[256] = "";
    if (a->rt.fifo) {
        if (os_set_realtime(s->priority, msg, sizeof msg) != 0) {
            if (rt_refused(&a->rt, msg, "running on with normal scheduling") != 0) {
                a->rc = -2;
                atomic_store(&a->sh->exited, 1);
                return NULL;
            }
        } else if (msg[0]) {
            fprintf(stderr, "pendulumd: warning: %s\n", msg);
        }
        if (s->cpu >= 0 && os_set_affinity(s->cpu, msg, sizeof msg) != 0) {
            fprintf(stderr, "pendulumd: warning: %s\n", msg);
        }
    }
    /* This thread's own stack: mlockall(MCL_FUTURE) locks it, touching it makes it present. */
    if (a->rt.lock) {
        os_prefault_stack(STACK_PREFAULT);
    }
    a->rc = loop_run(a->loop);
    return NULL;
}

static int start_loop_thread(pthread_t *th, struct rt_arg *arg)
{
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, 2 * STACK_PREFAULT);
    const int rc = pthread_create(th, &attr, rt_thread, arg);
    pthread_attr_destroy(&attr);
    return rc;
}

/* The command line and the settings. @return -1 to run, else the exit status (--help,
 * --check-config, a bad command line or configuration). */
static int configure(struct opts *o, struct daemon_settings *s, struct cfg *cfg, int argc,
                     char **argv)
{
    static const struct opts_alias aliases[] = {{"lockstep", "loop.lockstep=true"}};
    const int rc = opts_parse(o, "pendulumd", argc, argv, aliases, 1);
    if (rc) {
        return rc;
    }
    if (o->help) {
        usage(stdout);
        return 0;
    }
    struct cfg_error err;
    if (settings_load(s, cfg, o->config, o->sets, o->nsets, &err) != 0) {
        cfg_error_print(stderr, "pendulumd", &err);
        return CFG_EXIT_CONFIG;
    }
    if (o->check_only) {
        cfg_write(stdout, cfg);
        fprintf(stderr, "pendulumd: configuration is valid\n");
        return 0;
    }
    return -1;
}

/* Memory is locked before the status side opens LCM. Neither side lets liblcm receive
 * (lcm_rx.h): no receive thread of liblcm's, and nothing it would allocate, gets locked.
 * @return -1 to stop. */
static int lock_memory(const struct rt_policy_plan *rt)
{
    char msg[256];
    if (rt->lock && os_lock_memory(STACK_PREFAULT, msg, sizeof msg) != 0 &&
        rt_refused(rt, msg, "running on without locked memory") != 0) {
        return -1;
    }
    return 0;
}

/* A tuning, not a need: refused, the loop runs as before (slower), whatever loop.realtime.
 * Lockstep runs at the simulator's pace and does not ask. @return the request's fd, or -1. */
static int hold_cpu_latency(const struct daemon_settings *s, const struct rt_policy_plan *rt,
                            struct status *status)
{
    if (!rt->fifo || s->lockstep || s->cpu_latency < 0) {
        return -1;
    }
    char msg[256];
    const int fd = os_hold_cpu_latency(s->cpu_latency, msg, sizeof msg);
    if (fd < 0) {
        fprintf(stderr, "pendulumd: warning: CPU wake-up latency not held (%s); idle CPUs "
                "halt and the loop wakes them cold (loop.cpu_latency = -1 silences this)\n", msg);
    } else {
        status->cpu_latency_held_us = s->cpu_latency;
    }
    return fd;
}

/* The status side reads PENDULUM_DRIVE for the loop's drive check: on a loaded host, at normal
 * priority, it was read up to 110 ms late (the CAN guest test). @return -1 to stop. */
static int status_realtime(const struct daemon_settings *s, const struct rt_policy_plan *rt)
{
    char msg[256];
    if (rt->fifo && s->status_priority > 0 &&
        os_set_realtime(s->status_priority, msg, sizeof msg) != 0 &&
        rt_refused(rt, msg, "the status side runs on with normal scheduling") != 0) {
        return -1;
    }
    return 0;
}

/* From a stop signal (or the loop's end) to the summary: STOPPING=1, the loop stopped and
 * joined, the last status, the figures. @return the exit status. */
static int stop_daemon(struct status *status, struct rt_arg *arg, pthread_t th,
                       const char *summary)
{
    int rc = 1;
    if (stop_signal) {
        fprintf(stderr, "pendulumd: %s: sending zero force and stopping\n",
                stop_signal == SIGINT ? "SIGINT" : "SIGTERM");
    }
    os_notify("STOPPING=1");
    loop_stop(arg->loop);
    pthread_join(th, NULL);
    status_publish_final(status);
    status_print_summary(status, stderr);
    if (arg->rc == 0) {
        fprintf(stderr, "pendulumd: stopped, last force sent was zero\n");
        rc = 0;
    } else if (arg->rc != -2) {
        fprintf(stderr, "pendulumd: the loop could not open LCM: %s\n", arg->sh->rx_error);
    }
    if (summary && status_write_summary(status, summary, rc) != 0) {
        fprintf(stderr, "pendulumd: cannot write the summary %s: %s\n", summary, strerror(errno));
    }
    return rc;
}

/* Start-up, in order; shutdown is the same list in reverse, from the label reached. */
static int run_daemon(const struct daemon_settings *s, const char *summary)
{
    static struct loop_shared shared = {.event_fd = -1};
    static struct status status;
    struct rt_arg arg = {.s = s, .rt = rt_policy_of(s), .sh = &shared, .rc = 0};
    pthread_t th;
    char msg[256];
    int cpu_latency_fd = -1;
    int rc = 1;
    os_handle_stop_signals(&stop_signal);
    arg.loop = loop_init(s, &shared, msg, sizeof msg);
    if (!arg.loop) {
        fprintf(stderr, "pendulumd: %s\n", msg);
        goto out;
    }
    if (lock_memory(&arg.rt) != 0) {
        goto out_loop;
    }
    if (status_init(&status, s, &shared) != 0) {
        fprintf(stderr, "pendulumd: cannot open LCM (%s)\n",
                s->lcm_url[0] ? s->lcm_url : "default URL");
        goto out_loop;
    }
    cpu_latency_fd = hold_cpu_latency(s, &arg.rt, &status);
    if (start_loop_thread(&th, &arg) != 0) {
        fprintf(stderr, "pendulumd: cannot start the loop thread\n");
        goto out_status;
    }
    if (status_realtime(s, &arg.rt) != 0) {
        loop_stop(arg.loop);
        pthread_join(th, NULL);
        goto out_status;
    }
    fprintf(stderr, "pendulumd: running: period %.1f ms, case %d, lambda %g, T %.0f ms, N %d, %s\n",
            s->period * 1e3, s->mpc_case, s->lambda, s->T * 1e3, s->horizon,
            s->lockstep ? "lockstep" : "real time");
    status_run(&status, &stop_signal);
    rc = stop_daemon(&status, &arg, th, summary);
out_status:
    os_release_cpu_latency(cpu_latency_fd);
    status_finalise(&status);
out_loop:
    loop_finalise(arg.loop);
out:
    return rc;
}

int main(int argc, char **argv)
{
    static struct opts o;
    static struct daemon_settings settings;
    static struct cfg cfg;
    const int rc = configure(&o, &settings, &cfg, argc, argv);
    if (rc >= 0) {
        return rc;
    }
    return run_daemon(&settings, o.summary);
}
