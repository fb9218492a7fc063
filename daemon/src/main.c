/*
 * pendulumd: swings the PS600 pendulum up and balances it with the paper's LTV predictive
 * control, at 200 Hz under SCHED_FIFO, over LCM.
 *
 * Start-up and shutdown read as two lists: settings, loop, status, real-time thread; then
 * stop flag, zero force from the loop, thread joined, summary, STOPPING=1.
 */
#include <getopt.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "loop.h"
#include "pendulum/os.h"
#include "status.h"

#define STACK_PREFAULT (256 * 1024)
#define MAX_SETS 128

static volatile sig_atomic_t stop_signal;

static void usage(FILE *f)
{
    fprintf(f,
            "usage: pendulumd [--config FILE] [--set section.key=value]... [--lockstep]\n"
            "                 [--check-config] [--help]\n"
            "\n"
            "Swings the pendulum up and balances it; talks to the plant over LCM\n"
            "(PENDULUM_Q8 in, PENDULUM_FORCE out, PENDULUM_CTRL status at about 10 Hz).\n"
            "\n"
            "  -c, --config FILE     read settings from an INI file (see daemon/pendulumd.ini)\n"
            "  -s, --set S.K=V       override one setting (repeatable; applied after the file)\n"
            "      --lockstep        tick on each Q8 sample (same as --set loop.lockstep=true)\n"
            "      --check-config    validate, print the effective settings, exit 0 or 78\n"
            "  -h, --help            this text and every setting\n"
            "\n"
            "Exit status: 0 stopped by SIGTERM/SIGINT (zero force sent), 1 start-up failure,\n"
            "78 invalid configuration (file:line and reason on stderr).\n"
            "\nSettings ([section] key: meaning, default, range):\n");
    settings_print_help(f);
}

struct rt_arg {
    const struct daemon_settings *s;
    struct loop *loop;
    struct loop_shared *sh;
    int rc;                      /* 0 ran, -1 LCM failed, -2 real time required but refused */
};

/*
 * The loop thread switches itself to SCHED_FIFO before loop_run creates the LCM instance, so
 * that liblcm's receive thread inherits the priority: it delivers the samples the loop uses.
 */
static void *rt_thread(void *p)
{
    struct rt_arg *a = p;
    const struct daemon_settings *s = a->s;
    char msg[256] = "";
    if (s->realtime != RT_OFF) {
        if (os_set_realtime(s->priority, msg, sizeof msg) != 0) {
            if (s->realtime == RT_REQUIRED) {
                fprintf(stderr, "pendulumd: %s (loop.realtime = required)\n", msg);
                a->rc = -2;
                atomic_store(&a->sh->exited, 1);
                return NULL;
            }
            fprintf(stderr, "pendulumd: warning: %s; running on with normal scheduling\n", msg);
        } else if (msg[0]) {
            fprintf(stderr, "pendulumd: warning: %s\n", msg);
        }
        if (s->cpu >= 0 && os_set_affinity(s->cpu, msg, sizeof msg) != 0) {
            fprintf(stderr, "pendulumd: warning: %s\n", msg);
        }
    }
    /* This thread's own stack: mlockall(MCL_FUTURE) locks it, touching it makes it present. */
    if (s->lock_memory && s->realtime != RT_OFF) {
        os_prefault_stack(STACK_PREFAULT);
    }
    a->rc = loop_run(a->loop);
    return NULL;
}

int main(int argc, char **argv)
{
    static const struct option opts[] = {
        {"config", required_argument, NULL, 'c'},
        {"set", required_argument, NULL, 's'},
        {"lockstep", no_argument, NULL, 'L'},
        {"check-config", no_argument, NULL, 'C'},
        {"help", no_argument, NULL, 'h'},
        {NULL, 0, NULL, 0},
    };
    const char *config_path = NULL;
    char *sets[MAX_SETS + 1];
    int nsets = 0, check_only = 0, opt;
    static char lockstep_set[] = "loop.lockstep=true";

    while ((opt = getopt_long(argc, argv, "c:s:h", opts, NULL)) != -1) {
        switch (opt) {
        case 'c':
            config_path = optarg;
            break;
        case 's':
        case 'L':
            if (nsets >= MAX_SETS) {
                fprintf(stderr, "pendulumd: more than %d --set options\n", MAX_SETS);
                return CFG_EXIT_CONFIG;
            }
            sets[nsets++] = opt == 'L' ? lockstep_set : optarg;
            break;
        case 'C':
            check_only = 1;
            break;
        case 'h':
            usage(stdout);
            return 0;
        default:
            usage(stderr);
            return CFG_EXIT_CONFIG;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "pendulumd: unexpected argument '%s'\n", argv[optind]);
        return CFG_EXIT_CONFIG;
    }

    static struct daemon_settings settings;
    static struct cfg cfg;
    struct cfg_error err;
    if (settings_load(&settings, &cfg, config_path, sets, nsets, &err) != 0) {
        cfg_error_print(stderr, "pendulumd", &err);
        return CFG_EXIT_CONFIG;
    }
    if (check_only) {
        cfg_write(stdout, &cfg);
        fprintf(stderr, "pendulumd: configuration is valid\n");
        return 0;
    }

    os_handle_stop_signals(&stop_signal);
    static struct loop_shared shared;
    char msg[256];
    struct loop *loop = loop_init(&settings, &shared, msg, sizeof msg);
    if (!loop) {
        fprintf(stderr, "pendulumd: %s\n", msg);
        return 1;
    }
    if (settings.lock_memory && settings.realtime != RT_OFF &&
        os_lock_memory(STACK_PREFAULT, msg, sizeof msg) != 0) {
        if (settings.realtime == RT_REQUIRED) {
            fprintf(stderr, "pendulumd: %s (loop.realtime = required)\n", msg);
            loop_finalise(loop);
            return 1;
        }
        fprintf(stderr, "pendulumd: warning: %s; running on without locked memory\n", msg);
    }
    static struct status status;
    if (status_init(&status, &settings, &shared) != 0) {
        fprintf(stderr, "pendulumd: cannot open LCM (%s)\n",
                settings.lcm_url[0] ? settings.lcm_url : "default URL");
        loop_finalise(loop);
        return 1;
    }

    struct rt_arg arg = {.s = &settings, .loop = loop, .sh = &shared, .rc = 0};
    pthread_t th;
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, 2 * STACK_PREFAULT);
    if (pthread_create(&th, &attr, rt_thread, &arg) != 0) {
        fprintf(stderr, "pendulumd: cannot start the loop thread\n");
        return 1;
    }
    pthread_attr_destroy(&attr);
    fprintf(stderr, "pendulumd: running: period %.1f ms, case %d, lambda %g, T %.0f ms, N %d, %s\n",
            settings.period * 1e3, settings.mpc_case, settings.lambda, settings.T * 1e3,
            settings.horizon, settings.lockstep ? "lockstep" : "real time");

    /* The status side: publish, notify, watch the loop, wait for a stop signal. */
    const int64_t status_ns = (int64_t)(1e9 / settings.status_rate);
    const int64_t watchdog_ns = os_watchdog_ns();
    int64_t next = os_mono_ns() + status_ns;
    uint_fast64_t last_beat = 0;
    int64_t last_watchdog = 0;
    int told_ready = 0, told_mode = -1;
    /* In lockstep the status follows simulated time: one per status period of loop periods. */
    const int64_t lockstep_every = (int64_t)(1.0 / (settings.status_rate * settings.period) + 0.5);
    int64_t last_published = -1;
    while (!stop_signal && !atomic_load(&shared.exited)) {
        if (settings.lockstep) {
            status_wait_until(&status, os_mono_ns() + 1000000);
            const int64_t periods = status_periods(&status);
            if (periods >= 0 && periods - last_published < lockstep_every && last_published >= 0) {
                continue;
            }
            last_published = periods;
        } else {
            status_wait_until(&status, next);
            next += status_ns;
        }
        status_publish(&status);
        /* Ready once the loop runs its periods (with or without a plant: a service must not
         * fail to start because the rig is off); STATUS= says what it is doing. */
        const int mode = status_mode(&status);
        if (!told_ready && atomic_load(&shared.ready)) {
            os_notify("READY=1");
            told_ready = 1;
        }
        if (told_ready && mode >= 0 && mode != told_mode) {
            char line[160];
            snprintf(line, sizeof line, "STATUS=%s", status_mode_text(&status));
            os_notify(line);
            told_mode = mode;
        }
        /* The watchdog is fed, at half its interval, only while the loop keeps waking up. */
        uint_fast64_t beat = atomic_load(&shared.heartbeat);
        if (watchdog_ns > 0 && beat != last_beat && os_mono_ns() - last_watchdog >= watchdog_ns / 2) {
            os_notify("WATCHDOG=1");
            last_watchdog = os_mono_ns();
            last_beat = beat;
        }
    }

    if (stop_signal) {
        fprintf(stderr, "pendulumd: %s: sending zero force and stopping\n",
                stop_signal == SIGINT ? "SIGINT" : "SIGTERM");
    }
    os_notify("STOPPING=1");
    atomic_store(&shared.stop, 1);
    pthread_join(th, NULL);
    status_publish(&status);
    status_print_summary(&status, stderr);
    status_finalise(&status);
    loop_finalise(loop);
    if (arg.rc == -2) {
        return 1;
    }
    if (arg.rc != 0) {
        fprintf(stderr, "pendulumd: the loop could not open LCM\n");
        return 1;
    }
    fprintf(stderr, "pendulumd: stopped, last force sent was zero\n");
    return 0;
}
