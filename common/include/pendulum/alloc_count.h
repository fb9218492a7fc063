/*
 * Counts heap allocations by standing in for malloc and friends and forwarding to glibc's own
 * entry points. Counting is per thread and off until a thread asks: the daemon watches its
 * real-time loop, the tests watch a solve or a control period. "Allocates nothing" is then a
 * measured figure, not a claim. Link the object library pendulum_alloc_count into an executable
 * to have it; sanitizer builds, whose runtime owns malloc, get a version that counts nothing.
 */
#ifndef PENDULUM_ALLOC_COUNT_H
#define PENDULUM_ALLOC_COUNT_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Starts (@p on = 1) or stops (0) counting the allocations of the calling thread. */
void alloc_count_watch(int on);

/** Allocations counted so far in all watched threads (-1 when counting is not built in). */
int64_t alloc_count_get(void);

#ifdef __cplusplus
}
#endif

#endif
