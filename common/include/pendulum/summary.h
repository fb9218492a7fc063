/*
 * The machine-readable summary a program writes at exit (--summary FILE): one JSON object of
 * the schema README.md documents, {"schema": SUMMARY_SCHEMA, "program": NAME, NAME: {...}},
 * written to a temporary file beside FILE and renamed over it, so that a reader finds either
 * the whole summary or none. Keys are written in the order given; objects nest.
 * Not for the real-time loop: it does stdio.
 */
#ifndef PENDULUM_SUMMARY_H
#define PENDULUM_SUMMARY_H

#include <stdint.h>
#include <stdio.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Version of the one schema of every program's summary and the demo's summary.json: raised
 * when a field changes meaning or goes; new fields keep it. */
#define SUMMARY_SCHEMA 1
#define SUMMARY_DEPTH 8

struct summary {
    FILE *f;
    char path[4096];
    char tmp[4096 + 32];
    int depth;
    int items[SUMMARY_DEPTH];   /* members written so far at each depth */
    int failed;
};

/**
 * Opens the temporary file and writes "schema" and "program" (@p program, also the name of
 * the program's own object, which the caller opens with summary_object).
 * @return 0, or -1 with errno set (nothing created).
 */
int summary_open(struct summary *s, const char *path, const char *program);

/** Opens a nested object under @p key; summary_end closes it. */
void summary_object(struct summary *s, const char *key);
void summary_end(struct summary *s);

void summary_int(struct summary *s, const char *key, int64_t v);
/** A number; NaN or infinite (a figure that does not exist, such as the mean of nothing) is null. */
void summary_num(struct summary *s, const char *key, double v);
void summary_str(struct summary *s, const char *key, const char *v);
void summary_bool(struct summary *s, const char *key, int v);

/**
 * Closes every open object, flushes, syncs and renames the file into place.
 * @return 0, or -1 (errno set, the temporary file removed, an older summary left as it was).
 */
int summary_close(struct summary *s);

#ifdef __cplusplus
}
#endif

#endif
