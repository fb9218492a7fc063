/*
 * The operating-system layer of the daemon and the simulator: clocks, absolute sleeps,
 * real-time scheduling, memory locking, CPU affinity, stop signals and the sd_notify protocol.
 * Nothing here allocates after start-up; the functions marked "loop-safe" may be called from
 * the 200 Hz loop.
 */
#ifndef PENDULUM_OS_H
#define PENDULUM_OS_H

#include <signal.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** CLOCK_MONOTONIC in nanoseconds. Loop-safe. */
int64_t os_mono_ns(void);

/** CLOCK_REALTIME in microseconds since the Unix epoch (the utime of LCM messages). Loop-safe. */
int64_t os_wall_us(void);

/** Sleeps until the CLOCK_MONOTONIC time @p t_ns (absolute), through signals. Loop-safe. */
void os_sleep_until(int64_t t_ns);

/** The SCHED_FIFO priority os_set_realtime() sets for @p priority: clamped to the valid range. */
int os_fifo_priority(int priority);

/**
 * SCHED_FIFO at @p priority, clamped to the valid range (the clamp is reported in @p msg).
 * @return 0 when set, -1 when refused (reason in @p msg): the caller decides whether to go on.
 */
int os_set_realtime(int priority, char *msg, size_t msglen);

/* Stack of threads started after os_lock_memory() that do not ask for a size (liblcm's). */
#define OS_THREAD_STACK (256 * 1024)

/**
 * Locks what the process has and will map, and no more than it needs: raises RLIMIT_MEMLOCK
 * if it can, limits malloc to the one main arena (M_ARENA_MAX 1: no 64 MB arena per thread),
 * makes OS_THREAD_STACK the default stack of threads started later (instead of RLIMIT_STACK,
 * 8 MB, which mlockall would make resident), mlockall(MCL_CURRENT | MCL_FUTURE), unlocks the
 * inaccessible (PROT_NONE) reservations, and prefaults @p stack_bytes of the calling thread's
 * stack (os_prefault_stack). Call it before starting the threads whose stacks should be small.
 * Not for the loop: it reads /proc/self/maps.
 * @return 0, or -1 with the reason in @p msg.
 */
int os_lock_memory(size_t stack_bytes, char *msg, size_t msglen);

/** Touches @p stack_bytes of the calling thread's stack (call it in the thread that loops). */
void os_prefault_stack(size_t stack_bytes);

/** Pins the calling thread to @p cpu (>= 0). @return 0, or -1 with the reason in @p msg. */
int os_set_affinity(int cpu, char *msg, size_t msglen);

/**
 * SIGTERM and SIGINT set @p *flag to the signal number (the handler does nothing else);
 * SIGPIPE is ignored.
 */
void os_handle_stop_signals(volatile sig_atomic_t *flag);

/**
 * Sends @p state ("READY=1", "WATCHDOG=1", "STOPPING=1", "STATUS=...") to $NOTIFY_SOCKET.
 * Without systemd (no NOTIFY_SOCKET) it does nothing. Opens a socket per call: not for the
 * 200 Hz loop (the daemon notifies from its status thread).
 * @return 1 sent, 0 no systemd, -1 error.
 */
int os_notify(const char *state);

/** The watchdog interval systemd asks for ($WATCHDOG_USEC), in ns, or 0 when none. */
int64_t os_watchdog_ns(void);

/** Minor and major page faults of this process so far (getrusage). Loop-safe. */
void os_page_faults(long *minor, long *major);

/** VmLck of this process in kB (/proc/self/status), -1 if unknown. Not loop-safe. */
long os_locked_kb(void);

/**
 * Asks the kernel to keep every CPU's wake-up latency at most @p us microseconds, by PM QoS
 * (/dev/cpu_dma_latency), for as long as the returned descriptor stays open: with 0 the idle
 * CPUs poll instead of halting. A halted CPU (and, in a virtual machine, its vCPU) wakes up
 * cold, and the loop's first system calls and products after each 5 ms sleep pay for it.
 * Needs root (the device is 0600). @return the descriptor to close with
 * os_release_cpu_latency(), or -1 with the reason in @p msg.
 */
int os_hold_cpu_latency(int us, char *msg, size_t msglen);

/** Gives the request of os_hold_cpu_latency() back (-1: nothing held). */
void os_release_cpu_latency(int fd);

#ifdef __cplusplus
}
#endif

#endif
