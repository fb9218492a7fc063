/*
 * Counts the heap allocations made by one thread (the real-time loop) by standing in for
 * malloc and friends and forwarding to glibc's own. A test reads the count from PENDULUM_CTRL:
 * the claim "the loop allocates nothing" is measured, not assumed. Off in sanitizer builds,
 * whose runtime owns malloc.
 */
#ifndef PENDULUMD_ALLOC_COUNT_H
#define PENDULUMD_ALLOC_COUNT_H

#include <stdint.h>

/** Starts counting the allocations of the calling thread. */
void alloc_count_watch_this_thread(void);

/** Allocations counted so far (-1 when counting is not built in). */
int64_t alloc_count_get(void);

#endif
