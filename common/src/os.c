#include "pendulum/os.h"

#include <alloca.h>
#include <errno.h>
#include <fcntl.h>
#include <malloc.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

int64_t os_mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int64_t os_wall_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000LL + ts.tv_nsec / 1000;
}

void os_sleep_until(int64_t t_ns)
{
    struct timespec ts = {.tv_sec = t_ns / 1000000000LL, .tv_nsec = t_ns % 1000000000LL};
    /* An absolute deadline makes a retry after EINTR exact: no drift from the interruption. */
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
}

int os_fifo_priority(int priority)
{
    const int lo = sched_get_priority_min(SCHED_FIFO);
    const int hi = sched_get_priority_max(SCHED_FIFO);
    return priority < lo ? lo : priority > hi ? hi : priority;
}

int os_set_realtime(int priority, char *msg, size_t msglen)
{
    const int prio = os_fifo_priority(priority);
    msg[0] = '\0';
    if (prio != priority) {
        snprintf(msg, msglen, "priority %d clamped to %d (SCHED_FIFO allows %d..%d); ", priority,
                 prio, sched_get_priority_min(SCHED_FIFO), sched_get_priority_max(SCHED_FIFO));
    }
    struct sched_param sp = {.sched_priority = prio};
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
        size_t used = strlen(msg);
        snprintf(msg + used, msglen - used, "SCHED_FIFO %d refused: %s", prio, strerror(errno));
        return -1;
    }
    return 0;
}

/*
 * Gives back the lock on mappings nobody can touch (PROT_NONE): the address space glibc
 * reserves for each malloc arena (64 MB apiece) and guard pages. mlockall() marks them locked
 * and VmLck counts them, though they hold no memory.
 */
static void os_unlock_inaccessible(void)
{
    FILE *f = fopen("/proc/self/maps", "r");
    if (!f) {
        return;
    }
    char line[512];
    while (fgets(line, sizeof line, f)) {
        unsigned long lo, hi;
        char perm[5];
        if (sscanf(line, "%lx-%lx %4s", &lo, &hi, perm) == 3 && !strcmp(perm, "---p")) {
            munlock((void *)lo, hi - lo);
        }
    }
    fclose(f);
}

int os_lock_memory(size_t stack_bytes, char *msg, size_t msglen)
{
    struct rlimit rl;
    msg[0] = '\0';
    /* Raising the limit works as root or with CAP_SYS_RESOURCE; otherwise LimitMEMLOCK of the
     * unit must be large enough, and mlockall says so if it is not. */
    if (getrlimit(RLIMIT_MEMLOCK, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY) {
        struct rlimit want = {RLIM_INFINITY, RLIM_INFINITY};
        if (setrlimit(RLIMIT_MEMLOCK, &want) != 0 && rl.rlim_max != rl.rlim_cur) {
            rl.rlim_cur = rl.rlim_max;
            setrlimit(RLIMIT_MEMLOCK, &rl);
        }
    }
    /* Every thread allocates from the one main arena: one more arena per thread (liblcm's
     * receive threads) would be 64 MB more to lock, and only the status side allocates. */
    mallopt(M_ARENA_MAX, 1);
    /* Threads started from now on without a stack size of their own (liblcm's receive
     * threads) get OS_THREAD_STACK instead of RLIMIT_STACK (8 MB), all of it locked. */
    pthread_attr_t attr;
    if (pthread_attr_init(&attr) == 0) {
        if (pthread_attr_setstacksize(&attr, OS_THREAD_STACK) == 0) {
            pthread_setattr_default_np(&attr);
        }
        pthread_attr_destroy(&attr);
    }
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
        snprintf(msg, msglen, "mlockall refused: %s", strerror(errno));
        return -1;
    }
    os_unlock_inaccessible();
    os_prefault_stack(stack_bytes);
    return 0;
}

void os_prefault_stack(size_t stack_bytes)
{
    /* Touch the calling thread's stack, so that its pages exist before a loop needs them. */
    if (stack_bytes > 0) {
        volatile unsigned char *stack = alloca(stack_bytes);
        for (size_t i = 0; i < stack_bytes; i += 4096) {
            stack[i] = 0;
        }
    }
}

int os_set_affinity(int cpu, char *msg, size_t msglen)
{
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    if (sched_setaffinity(0, sizeof set, &set) != 0) {
        snprintf(msg, msglen, "pinning to CPU %d refused: %s", cpu, strerror(errno));
        return -1;
    }
    return 0;
}

static volatile sig_atomic_t *stop_flag;

static void on_stop(int sig)
{
    *stop_flag = sig;
}

void os_handle_stop_signals(volatile sig_atomic_t *flag)
{
    struct sigaction sa;
    stop_flag = flag;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_stop;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
}

int os_notify(const char *state)
{
    const char *path = getenv("NOTIFY_SOCKET");
    if (!path || !path[0]) {
        return 0;
    }
    struct sockaddr_un sa;
    memset(&sa, 0, sizeof sa);
    sa.sun_family = AF_UNIX;
    size_t len = strlen(path);
    if (len >= sizeof sa.sun_path) {
        return -1;
    }
    memcpy(sa.sun_path, path, len);
    /* '@' names an abstract socket: its first byte is NUL on the wire. */
    if (sa.sun_path[0] == '@') {
        sa.sun_path[0] = '\0';
    }
    int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (fd < 0) {
        return -1;
    }
    socklen_t salen = (socklen_t)(offsetof(struct sockaddr_un, sun_path) + len);
    ssize_t n = sendto(fd, state, strlen(state), MSG_NOSIGNAL, (struct sockaddr *)&sa, salen);
    close(fd);
    return n < 0 ? -1 : 1;
}

int64_t os_watchdog_ns(void)
{
    const char *usec = getenv("WATCHDOG_USEC");
    const char *pid = getenv("WATCHDOG_PID");
    if (!usec) {
        return 0;
    }
    if (pid && strtol(pid, NULL, 10) != (long)getpid()) {
        return 0;
    }
    long long us = strtoll(usec, NULL, 10);
    return us > 0 ? (int64_t)us * 1000 : 0;
}

void os_page_faults(long *minor, long *major)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    *minor = ru.ru_minflt;
    *major = ru.ru_majflt;
}

long os_locked_kb(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    if (!f) {
        return -1;
    }
    char line[256];
    long kb = -1;
    while (fgets(line, sizeof line, f)) {
        if (sscanf(line, "VmLck: %ld kB", &kb) == 1) {
            break;
        }
    }
    fclose(f);
    return kb;
}

int os_hold_cpu_latency(int us, char *msg, size_t msglen)
{
    static const char dev[] = "/dev/cpu_dma_latency";
    msg[0] = '\0';
    const int fd = open(dev, O_WRONLY | O_CLOEXEC);
    if (fd < 0) {
        snprintf(msg, msglen, "%s: %s", dev, strerror(errno));
        return -1;
    }
    /* The request is the 32-bit value written; it lasts until the descriptor is closed. */
    const int32_t v = us;
    if (write(fd, &v, sizeof v) != (ssize_t)sizeof v) {
        snprintf(msg, msglen, "%s: write: %s", dev, strerror(errno));
        close(fd);
        return -1;
    }
    return fd;
}

void os_release_cpu_latency(int fd)
{
    if (fd >= 0) {
        close(fd);
    }
}
