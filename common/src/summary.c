#include "pendulum/summary.h"

#include <errno.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

static void put_string(FILE *f, const char *v)
{
    fputc('"', f);
    for (const unsigned char *p = (const unsigned char *)v; *p; p++) {
        if (*p == '"' || *p == '\\') {
            fprintf(f, "\\%c", *p);
        } else if (*p < 0x20) {
            fprintf(f, "\\u%04x", *p);
        } else {
            fputc(*p, f);
        }
    }
    fputc('"', f);
}

/* The separator and indentation before a member, and its key. */
static void member(struct summary *s, const char *key)
{
    fprintf(s->f, "%s\n%*s", s->items[s->depth]++ ? "," : "", 2 * (s->depth + 1), "");
    put_string(s->f, key);
    fputs(": ", s->f);
}

int summary_open(struct summary *s, const char *path, const char *program)
{
    memset(s, 0, sizeof *s);
    if (strlen(path) >= sizeof s->path) {
        errno = ENAMETOOLONG;
        return -1;
    }
    snprintf(s->path, sizeof s->path, "%s", path);
    snprintf(s->tmp, sizeof s->tmp, "%s.tmp%ld", path, (long)getpid());
    s->f = fopen(s->tmp, "w");
    if (!s->f) {
        return -1;
    }
    fputc('{', s->f);
    summary_int(s, "schema", SUMMARY_SCHEMA);
    summary_str(s, "program", program);
    return 0;
}

void summary_object(struct summary *s, const char *key)
{
    member(s, key);
    fputc('{', s->f);
    if (s->depth + 1 < SUMMARY_DEPTH) {
        s->depth++;
        s->items[s->depth] = 0;
    } else {
        s->failed = 1;
    }
}

void summary_end(struct summary *s)
{
    if (s->depth == 0) {
        s->failed = 1;
        return;
    }
    fprintf(s->f, "\n%*s}", 2 * s->depth, "");
    s->depth--;
}

void summary_int(struct summary *s, const char *key, int64_t v)
{
    member(s, key);
    fprintf(s->f, "%" PRId64, v);
}

void summary_num(struct summary *s, const char *key, double v)
{
    member(s, key);
    if (isfinite(v)) {
        fprintf(s->f, "%.12g", v);
    } else {
        fputs("null", s->f);
    }
}

void summary_str(struct summary *s, const char *key, const char *v)
{
    member(s, key);
    put_string(s->f, v ? v : "");
}

void summary_bool(struct summary *s, const char *key, int v)
{
    member(s, key);
    fputs(v ? "true" : "false", s->f);
}

int summary_close(struct summary *s)
{
    if (!s->f) {
        errno = EBADF;
        return -1;
    }
    while (s->depth > 0) {
        summary_end(s);
    }
    fputs("\n}\n", s->f);
    int bad = s->failed || fflush(s->f) != 0 || ferror(s->f) || fsync(fileno(s->f)) != 0;
    const int saved = errno;
    if (fclose(s->f) != 0) {
        bad = 1;
    }
    s->f = NULL;
    if (!bad && rename(s->tmp, s->path) == 0) {
        return 0;
    }
    unlink(s->tmp);
    errno = saved ? saved : EIO;
    return -1;
}
