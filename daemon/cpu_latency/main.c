/*
 * pendulum-cpu-latency: holds a PM QoS request for the CPUs' wake-up latency for as long as it
 * runs, for a pendulumd that cannot open /dev/cpu_dma_latency itself: the systemd unit's
 * dynamic user, with its private /dev (pendulum-cpu-latency.service runs this as root, bound to
 * pendulumd.service). It does nothing but hold the descriptor open and wait for SIGTERM.
 */
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "pendulum/os.h"

static volatile sig_atomic_t stop_signal;

static void usage(FILE *f)
{
    fprintf(f,
            "usage: pendulum-cpu-latency [US] [--help]\n"
            "\n"
            "Asks the kernel to keep every CPU's wake-up latency at most US microseconds (0, the\n"
            "default: idle CPUs poll instead of halting) by PM QoS (/dev/cpu_dma_latency, root\n"
            "only) until SIGTERM or SIGINT, then gives the request back and exits 0. pendulumd\n"
            "makes the same request itself when it can (loop.cpu_latency); this program is for\n"
            "when it cannot, as under its systemd unit (pendulum-cpu-latency.service).\n"
            "Exit status: 0 after a stop signal, 1 if the request was refused, 2 usage.\n");
}

int main(int argc, char **argv)
{
    long us = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "-h") || !strcmp(argv[i], "--help")) {
            usage(stdout);
            return 0;
        }
        char *end;
        errno = 0;
        us = strtol(argv[i], &end, 10);
        if (i != argc - 1 || end == argv[i] || *end || errno || us < 0 || us > 100000) {
            fprintf(stderr, "pendulum-cpu-latency: '%s' is not a latency in us in [0, 100000]\n",
                    argv[i]);
            usage(stderr);
            return 2;
        }
    }
    os_handle_stop_signals(&stop_signal);
    /* Blocked until sigsuspend() waits, so that a signal between the check of the flag and the
     * wait cannot be missed. */
    sigset_t stops, waiting;
    sigemptyset(&stops);
    sigaddset(&stops, SIGTERM);
    sigaddset(&stops, SIGINT);
    sigprocmask(SIG_BLOCK, &stops, &waiting);
    char msg[256];
    const int fd = os_hold_cpu_latency((int)us, msg, sizeof msg);
    if (fd < 0) {
        fprintf(stderr, "pendulum-cpu-latency: %s\n", msg);
        return 1;
    }
    fprintf(stderr, "pendulum-cpu-latency: holding the CPUs' wake-up latency at %ld us\n", us);
    os_notify("READY=1");
    while (!stop_signal) {
        sigsuspend(&waiting);
    }
    os_notify("STOPPING=1");
    os_release_cpu_latency(fd);
    fprintf(stderr, "pendulum-cpu-latency: request given back\n");
    return 0;
}
