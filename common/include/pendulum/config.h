/*
 * One INI configuration format for the daemon and the simulator: a table of keys, each with
 * its type, unit, default, range and help, so that --help, --check-config, the file parser and
 * --set overrides all read the same table. Errors name the file, the line and the reason
 * ("pendulumd.ini:12: mpc.horizon: 500 is above the maximum 200"); the programs then stop
 * with exit status 78 (EX_CONFIG).
 *
 * The file: lines of any length (the file itself at most CFG_FILE_MAX bytes, a regular file:
 * a directory, a FIFO or a device is refused before anything is read). `[section]`, then
 * `key = value`; blank lines and lines starting with ';' or '#' are comments, and so is the rest
 * of a line from a ';' or '#' that follows a blank. A value in double quotes is taken as it
 * stands, comment characters and blanks included, with the escapes \\ \" \n \t \r \xHH;
 * cfg_write quotes every string that needs it, so that what it writes reads back to the same
 * settings.
 */
#ifndef PENDULUM_CONFIG_H
#define PENDULUM_CONFIG_H

#include <stddef.h>
#include <stdio.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CFG_EXIT_CONFIG 78  /* sysexits.h EX_CONFIG */
#define CFG_MAX_KEYS 256
#define CFG_FILE_MAX (1 << 20)  /* bytes: a larger file is refused, not read */
#define CFG_NAME_MAX 128        /* a [section] name, bytes with the NUL */

enum cfg_type {
    CFG_DOUBLE,   /* double */
    CFG_INT,      /* int */
    CFG_BOOL,     /* int, 0 or 1; accepts true/false, yes/no, on/off, 1/0 */
    CFG_STRING,   /* char[size] */
    CFG_ENUM,     /* int, the index of the value in `names` */
};

struct cfg_key {
    const char *section;
    const char *key;
    enum cfg_type type;
    size_t offset;             /* of the value inside the target struct */
    size_t size;               /* CFG_STRING: the buffer size */
    const char *def;           /* default, as it would be written in the file; NULL: the value
                                * the target holds before cfg_init (a library's default) */
    double min, max;           /* CFG_DOUBLE and CFG_INT: the valid range, inclusive */
    const char *unit;          /* "s", "N", "m", "" ... */
    const char *help;
    const char *const *names;  /* CFG_ENUM: NULL-terminated value names */
};

/* Table rows: CFG_D(struct, member, "section", "key", "default", min, max, "unit", "help"). */
#define CFG_D(T, m, s, k, d, lo, hi, u, h) \
    {s, k, CFG_DOUBLE, offsetof(T, m), 0, d, lo, hi, u, h, NULL}
#define CFG_I(T, m, s, k, d, lo, hi, u, h) \
    {s, k, CFG_INT, offsetof(T, m), 0, d, lo, hi, u, h, NULL}
#define CFG_B(T, m, s, k, d, h) {s, k, CFG_BOOL, offsetof(T, m), 0, d, 0, 1, "", h, NULL}
#define CFG_S(T, m, s, k, d, h) \
    {s, k, CFG_STRING, offsetof(T, m), sizeof(((T *)0)->m), d, 0, 0, "", h, NULL}
#define CFG_E(T, m, s, k, d, names, h) \
    {s, k, CFG_ENUM, offsetof(T, m), 0, d, 0, 0, "", h, names}

struct cfg_error {
    char where[512];           /* "file:line", "--set", or "default" */
    char msg[512];             /* "section.key: reason" */
};

struct cfg_origin {
    const char *file;          /* a path from the command line, "--set", or NULL: default */
    int line;
};

struct cfg {
    const struct cfg_key *keys;
    size_t n;
    void *target;
    struct cfg_origin origin[CFG_MAX_KEYS];
    const char *loading;       /* file being parsed */
    struct cfg_error *err;     /* first error of the file being parsed */
    int failed;
};

/**
 * Binds the table to @p target and writes every default into it.
 * @return 0, or -1 with @p e filled (a default that does not parse is a bug of the table).
 */
int cfg_init(struct cfg *c, const struct cfg_key *keys, size_t n, void *target,
             struct cfg_error *e);

/** Reads an INI file over the current values. @return 0, or -1 with the first error in @p e. */
int cfg_load_file(struct cfg *c, const char *path, struct cfg_error *e);

/**
 * Parses @p len bytes of @p text (modified in place, text[len] must be writable) as a file named
 * @p name, which the values' origins keep pointing at. @return 0, or -1 with @p e filled.
 */
int cfg_load_text(struct cfg *c, const char *name, char *text, size_t len, struct cfg_error *e);

/** Applies one "section.key=value". @return 0, or -1 with @p e filled. */
int cfg_set(struct cfg *c, const char *assignment, struct cfg_error *e);

/**
 * Reports a check across keys (made by the program after loading) against the place that set
 * @p section.@p key, e.g. "mpc.T: 0.042 s is not a multiple of the period 0.005 s".
 * @return -1 always, so that `return cfg_fail(...)` reads well.
 */
int cfg_fail(const struct cfg *c, const char *section, const char *key, struct cfg_error *e,
             const char *fmt, ...) __attribute__((format(printf, 5, 6)));

/** 1 when a file or --set gave @p section.@p key a value, 0 when it holds its default. */
int cfg_is_set(const struct cfg *c, const char *section, const char *key);

/**
 * A library's check of a struct that @p n rows describe, made without a file (its own rows,
 * built with the macros above on a struct that holds it first): the first row whose value in
 * @p target is outside its [min, max] (CFG_DOUBLE: or not finite). Other types pass.
 * @return that row's key, with "KEY must be in [MIN, MAX] UNIT" in @p why; NULL when none is.
 */
const char *cfg_check_ranges(const struct cfg_key *keys, size_t n, const void *target, char *why,
                             size_t whylen);

/**
 * An LCM URL as liblcm 1.5.3 would take it, checked without opening anything (a file:// URL
 * would create its file): "" (liblcm's default), udpm://[a.b.c.d[:port]][?ttl=N&recv_buf_size=B]
 * with a multicast address, mpudpm://, file://PATH[?mode=r|w|a...], memq://, tcpq://.
 * @return NULL, or the reason it is not one.
 */
const char *cfg_lcm_url_check(const char *url);

/**
 * cfg_lcm_url_check() of the [lcm] url key @p url, or of $LCM_DEFAULT_URL when @p url is empty,
 * reported against the line that set lcm.url. @return 0, or -1 with @p e filled.
 */
int cfg_lcm_url_fail(const struct cfg *c, const char *url, struct cfg_error *e);

/** "file:line: section.key: reason" on one line. */
void cfg_error_print(FILE *f, const char *prog, const struct cfg_error *e);

/** Every key: section, name, unit, default (the value before any file or --set), range, help. */
void cfg_print_help(FILE *f, const struct cfg *c);

/** The effective configuration as an INI file, each key's unit and origin in a comment. */
void cfg_write(FILE *f, const struct cfg *c);

#ifdef __cplusplus
}
#endif

#endif
