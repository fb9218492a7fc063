#include "pendulum/alloc_count.h"

#include <stdatomic.h>
#include <stddef.h>

#ifndef PENDULUM_NO_ALLOC_COUNT

extern void *__libc_malloc(size_t n);
extern void *__libc_calloc(size_t n, size_t m);
extern void *__libc_realloc(void *p, size_t n);
extern void *__libc_memalign(size_t a, size_t n);
extern void __libc_free(void *p);

static __thread int watched;
static atomic_long count;

static inline void note(void)
{
    if (watched) {
        atomic_fetch_add_explicit(&count, 1, memory_order_relaxed);
    }
}

void *malloc(size_t n)
{
    note();
    return __libc_malloc(n);
}

void *calloc(size_t n, size_t m)
{
    note();
    return __libc_calloc(n, m);
}

void *realloc(void *p, size_t n)
{
    note();
    return __libc_realloc(p, n);
}

void *memalign(size_t a, size_t n)
{
    note();
    return __libc_memalign(a, n);
}

void *aligned_alloc(size_t a, size_t n)
{
    note();
    return __libc_memalign(a, n);
}

int posix_memalign(void **out, size_t a, size_t n)
{
    note();
    void *p = __libc_memalign(a, n);
    if (!p) {
        return 12; /* ENOMEM */
    }
    *out = p;
    return 0;
}

void free(void *p)
{
    __libc_free(p);
}

void alloc_count_watch(int on)
{
    watched = on;
}

int64_t alloc_count_get(void)
{
    return atomic_load_explicit(&count, memory_order_relaxed);
}

#else

void alloc_count_watch(int on)
{
    (void)on;
}

int64_t alloc_count_get(void)
{
    return -1;
}

#endif
