/*
 * pendulum-fuzz: runs a fuzz target (fuzz_targets.h) over a seed corpus and random mutations of
 * it, for a bounded number of inputs and seconds, where libFuzzer is not at hand (gcc builds).
 *   pendulum-fuzz config|messages [--inputs N] [--seconds S] [--seed X] CORPUS_DIR_OR_FILE...
 * Built with ASan and UBSan: a crash, an out-of-bounds access or (at exit) a leak fails the
 * run; an input that takes more than 10 s is a hang, and fails it too. Prints the number of
 * inputs tried.
 */
#include <dirent.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "fuzz_targets.h"

#define INPUT_MAX 8192
#define SEEDS_MAX 256

struct input {
    uint8_t *data;
    size_t len;
};

static struct input seeds[SEEDS_MAX];
static int nseeds;
static uint64_t rng_state;

static uint64_t rnd(void)
{
    /* xorshift64*: reproducible from --seed */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}

static void add_seed_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f || nseeds >= SEEDS_MAX) {
        if (f) {
            fclose(f);
        }
        return;
    }
    uint8_t *buf = malloc(INPUT_MAX);
    const size_t n = fread(buf, 1, INPUT_MAX, f);
    fclose(f);
    seeds[nseeds].data = buf;
    seeds[nseeds].len = n;
    nseeds++;
}

static void add_seeds(const char *path)
{
    struct stat st;
    if (stat(path, &st) != 0) {
        fprintf(stderr, "pendulum-fuzz: %s: no such corpus\n", path);
        exit(64);
    }
    if (!S_ISDIR(st.st_mode)) {
        add_seed_file(path);
        return;
    }
    DIR *d = opendir(path);
    struct dirent *de;
    while (d && (de = readdir(d))) {
        if (de->d_name[0] == '.') {
            continue;
        }
        char p[4096];
        snprintf(p, sizeof p, "%s/%s", path, de->d_name);
        add_seed_file(p);
    }
    if (d) {
        closedir(d);
    }
}

/* One mutation of @p b (length *n, capacity INPUT_MAX), libFuzzer's usual kinds. */
static void mutate(uint8_t *b, size_t *n)
{
    static const uint32_t magic[] = {0, 1, 0x7f, 0x80, 0xff, 0x7fffffff, 0x80000000u, 0xffffffffu,
                                     0x100, 0x10000};
    static const char *const tokens[] = {"[", "]", "=", ";", "#", "\"", "\\", "\n", "\\x", "[loop]",
                                         "[lcm]", "url", " = ", "period", "nan", "1e308", "-0",
                                         "true", "\r\n", "\xEF\xBB\xBF"};
    size_t len = *n;
    switch (rnd() % 8) {
    case 0: /* flip a bit */
        if (len) {
            b[rnd() % len] ^= (uint8_t)(1u << (rnd() % 8));
        }
        break;
    case 1: /* a random or interesting byte */
        if (len) {
            b[rnd() % len] = (uint8_t)(rnd() % 2 ? rnd() : magic[rnd() % 5]);
        }
        break;
    case 2: /* an interesting big-endian int32, as LCM's lengths are */
        if (len >= 4) {
            const size_t at = rnd() % (len - 3);
            const uint32_t v = magic[rnd() % (sizeof magic / sizeof magic[0])];
            b[at] = (uint8_t)(v >> 24);
            b[at + 1] = (uint8_t)(v >> 16);
            b[at + 2] = (uint8_t)(v >> 8);
            b[at + 3] = (uint8_t)v;
        }
        break;
    case 3: /* truncate */
        len = len ? rnd() % len : 0;
        break;
    case 4: { /* delete a run */
        if (len) {
            const size_t at = rnd() % len, k = 1 + rnd() % (len - at);
            memmove(b + at, b + at + k, len - at - k);
            len -= k;
        }
        break;
    }
    case 5: { /* insert a token */
        const char *t = tokens[rnd() % (sizeof tokens / sizeof tokens[0])];
        const size_t k = strlen(t), at = len ? rnd() % (len + 1) : 0;
        if (len + k <= INPUT_MAX) {
            memmove(b + at + k, b + at, len - at);
            memcpy(b + at, t, k);
            len += k;
        }
        break;
    }
    case 6: { /* duplicate a chunk (long lines, repeated keys) */
        if (len) {
            const size_t at = rnd() % len, k = 1 + rnd() % (len - at);
            if (len + k <= INPUT_MAX) {
                memmove(b + at + k, b + at, len - at);
                len += k;
            }
        }
        break;
    }
    default: { /* splice in part of another seed */
        const struct input *o = &seeds[rnd() % nseeds];
        if (o->len) {
            const size_t from = rnd() % o->len, k = 1 + rnd() % (o->len - from);
            const size_t at = len ? rnd() % len : 0;
            if (at + k <= INPUT_MAX) {
                memcpy(b + at, o->data + from, k);
                if (at + k > len) {
                    len = at + k;
                }
            }
        }
        break;
    }
    }
    *n = len;
}

static void on_alarm(int sig)
{
    (void)sig;
    static const char msg[] = "pendulum-fuzz: an input took more than 10 s: a hang\n";
    (void)!write(2, msg, sizeof msg - 1);
    _exit(70);
}

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: pendulum-fuzz config|messages [--inputs N] [--seconds S] "
                        "[--seed X] CORPUS...\n");
        return 64;
    }
    int (*target)(const uint8_t *, size_t) = NULL;
    if (!strcmp(argv[1], "config")) {
        target = fuzz_config;
    } else if (!strcmp(argv[1], "messages")) {
        target = fuzz_messages;
    } else {
        fprintf(stderr, "pendulum-fuzz: unknown target '%s'\n", argv[1]);
        return 64;
    }
    long inputs = 100000;
    double seconds = 5.0;
    unsigned long long seed = (unsigned long long)time(NULL);
    for (int i = 2; i < argc; i++) {
        if (!strcmp(argv[i], "--inputs") && i + 1 < argc) {
            inputs = atol(argv[++i]);
        } else if (!strcmp(argv[i], "--seconds") && i + 1 < argc) {
            seconds = atof(argv[++i]);
        } else if (!strcmp(argv[i], "--seed") && i + 1 < argc) {
            seed = strtoull(argv[++i], NULL, 10);
        } else {
            add_seeds(argv[i]);
        }
    }
    if (nseeds == 0) {
        fprintf(stderr, "pendulum-fuzz: no seed inputs\n");
        return 64;
    }
    rng_state = seed ? seed : 1;
    signal(SIGALRM, on_alarm);
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    uint8_t *buf = malloc(INPUT_MAX);
    long tried = 0;
    double elapsed = 0.0;
    /* Every seed as it is first, then mutants of 1 to 8 stacked mutations. */
    for (; tried < inputs; tried++) {
        const struct input *s = &seeds[tried < nseeds ? tried : (long)(rnd() % nseeds)];
        size_t len = s->len;
        memcpy(buf, s->data, len);
        if (tried >= nseeds) {
            for (int k = 1 + (int)(rnd() % 8); k > 0; k--) {
                mutate(buf, &len);
            }
        }
        alarm(10);
        target(buf, len);
        if (tried % 64 == 0) {
            clock_gettime(CLOCK_MONOTONIC, &t);
            elapsed = (double)(t.tv_sec - t0.tv_sec) + 1e-9 * (double)(t.tv_nsec - t0.tv_nsec);
            if (elapsed > seconds) {
                tried++;
                break;
            }
        }
    }
    alarm(0);
    clock_gettime(CLOCK_MONOTONIC, &t);
    elapsed = (double)(t.tv_sec - t0.tv_sec) + 1e-9 * (double)(t.tv_nsec - t0.tv_nsec);
    printf("pendulum-fuzz %s: %ld inputs tried in %.1f s from %d seeds (--seed %llu), no failure\n",
           argv[1], tried, elapsed, nseeds, seed);
    free(buf);
    for (int i = 0; i < nseeds; i++) {
        free(seeds[i].data);
    }
    return 0;
}
