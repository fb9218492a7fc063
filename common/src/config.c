#include "pendulum/config.h"

#include <errno.h>
#include <ini.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

static const struct cfg_key *find_key(const struct cfg *c, const char *section, const char *key,
                                      size_t *index)
{
    for (size_t i = 0; i < c->n; i++) {
        if (!strcmp(c->keys[i].section, section) && !strcmp(c->keys[i].key, key)) {
            *index = i;
            return &c->keys[i];
        }
    }
    return NULL;
}

static void set_msg(struct cfg_error *e, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void set_msg(struct cfg_error *e, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(e->msg, sizeof e->msg, fmt, ap);
    va_end(ap);
}

static const char *trim(char *s)
{
    while (*s == ' ' || *s == '\t') {
        s++;
    }
    char *end = s + strlen(s);
    while (end > s && (end[-1] == ' ' || end[-1] == '\t' || end[-1] == '\r' || end[-1] == '\n')) {
        *--end = '\0';
    }
    return s;
}

/* Parses @p text into the key's slot. Writes the reason into e->msg on failure. */
static int parse_value(const struct cfg *c, const struct cfg_key *k, const char *text,
                       struct cfg_error *e)
{
    char *slot = (char *)c->target + k->offset;
    char *end = NULL;

    switch (k->type) {
    case CFG_DOUBLE: {
        errno = 0;
        double v = strtod(text, &end);
        if (end == text || *end != '\0' || errno == ERANGE || !isfinite(v)) {
            set_msg(e, "%s.%s: '%s' is not a finite number (%s)", k->section, k->key, text,
                    k->unit[0] ? k->unit : "no unit");
            return -1;
        }
        if (v < k->min || v > k->max) {
            set_msg(e, "%s.%s: %g%s%s is outside [%g, %g]", k->section, k->key, v,
                    k->unit[0] ? " " : "", k->unit, k->min, k->max);
            return -1;
        }
        memcpy(slot, &v, sizeof v);
        return 0;
    }
    case CFG_INT: {
        errno = 0;
        long v = strtol(text, &end, 10);
        if (end == text || *end != '\0' || errno == ERANGE) {
            set_msg(e, "%s.%s: '%s' is not an integer", k->section, k->key, text);
            return -1;
        }
        if ((double)v < k->min || (double)v > k->max) {
            set_msg(e, "%s.%s: %ld is outside [%g, %g]", k->section, k->key, v, k->min, k->max);
            return -1;
        }
        int iv = (int)v;
        memcpy(slot, &iv, sizeof iv);
        return 0;
    }
    case CFG_BOOL: {
        static const char *const yes[] = {"1", "true", "yes", "on"};
        static const char *const no[] = {"0", "false", "no", "off"};
        for (int i = 0; i < 4; i++) {
            int v = -1;
            if (!strcasecmp(text, yes[i])) {
                v = 1;
            } else if (!strcasecmp(text, no[i])) {
                v = 0;
            }
            if (v >= 0) {
                memcpy(slot, &v, sizeof v);
                return 0;
            }
        }
        set_msg(e, "%s.%s: '%s' is not a boolean (true/false, yes/no, on/off, 1/0)", k->section,
                k->key, text);
        return -1;
    }
    case CFG_STRING:
        if (strlen(text) >= k->size) {
            set_msg(e, "%s.%s: longer than %zu characters", k->section, k->key, k->size - 1);
            return -1;
        }
        strcpy(slot, text);
        return 0;
    case CFG_ENUM:
        for (int i = 0; k->names[i]; i++) {
            if (!strcmp(text, k->names[i])) {
                memcpy(slot, &i, sizeof i);
                return 0;
            }
        }
        {
            char list[256] = "";
            for (int i = 0; k->names[i]; i++) {
                strncat(list, i ? ", " : "", sizeof list - strlen(list) - 1);
                strncat(list, k->names[i], sizeof list - strlen(list) - 1);
            }
            set_msg(e, "%s.%s: '%s' is not one of: %s", k->section, k->key, text, list);
        }
        return -1;
    }
    set_msg(e, "%s.%s: unknown type", k->section, k->key);
    return -1;
}

int cfg_init(struct cfg *c, const struct cfg_key *keys, size_t n, void *target,
             struct cfg_error *e)
{
    memset(c, 0, sizeof *c);
    c->keys = keys;
    c->n = n;
    c->target = target;
    if (n > CFG_MAX_KEYS) {
        snprintf(e->where, sizeof e->where, "default");
        set_msg(e, "more than %d keys", CFG_MAX_KEYS);
        return -1;
    }
    for (size_t i = 0; i < n; i++) {
        /* No default text: the value already in the target (a library's default) stands. */
        if (keys[i].def && parse_value(c, &keys[i], keys[i].def, e) != 0) {
            snprintf(e->where, sizeof e->where, "default");
            return -1;
        }
    }
    return 0;
}

/* inih as Debian builds it does not pass line numbers to the handler: the reader counts them. */
struct line_reader {
    FILE *f;
    int line;
    struct cfg *c;
};

static char *read_line(char *str, int num, void *stream)
{
    struct line_reader *r = stream;
    char *s = fgets(str, num, r->f);
    if (s) {
        r->line++;
    }
    return s;
}

static int on_key(void *user, const char *section, const char *name, const char *value)
{
    struct line_reader *r = user;
    struct cfg *c = r->c;
    int lineno = r->line;
    size_t idx;
    struct cfg_error local;
    struct cfg_error *e = c->failed ? &local : c->err;

    snprintf(e->where, sizeof e->where, "%s:%d", c->loading, lineno);
    if (!section[0]) {
        set_msg(e, "%s: keys belong in a [section]", name);
        c->failed = 1;
        return 0;
    }
    const struct cfg_key *k = find_key(c, section, name, &idx);
    if (!k) {
        int known_section = 0;
        for (size_t i = 0; i < c->n; i++) {
            known_section |= !strcmp(c->keys[i].section, section);
        }
        if (known_section) {
            set_msg(e, "%s.%s: unknown key", section, name);
        } else {
            set_msg(e, "[%s]: unknown section", section);
        }
        c->failed = 1;
        return 0;
    }
    char buf[1024];
    snprintf(buf, sizeof buf, "%s", value);
    if (parse_value(c, k, trim(buf), e) != 0) {
        c->failed = 1;
        return 0;
    }
    c->origin[idx].file = c->loading;
    c->origin[idx].line = lineno;
    return 1;
}

int cfg_load_file(struct cfg *c, const char *path, struct cfg_error *e)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(e->where, sizeof e->where, "%s", path);
        set_msg(e, "cannot open: %s", strerror(errno));
        return -1;
    }
    struct line_reader reader = {f, 0, c};
    c->loading = path;
    c->err = e;
    c->failed = 0;
    int rc = ini_parse_stream(read_line, &reader, on_key, &reader);
    fclose(f);
    if (c->failed) {
        return -1;
    }
    if (rc != 0) {
        /* A line inih could not read: no '=' or an unclosed [section]. */
        snprintf(e->where, sizeof e->where, "%s:%d", path, rc);
        set_msg(e, "not a 'key = value' line or a [section]");
        return -1;
    }
    return 0;
}

int cfg_set(struct cfg *c, const char *assignment, struct cfg_error *e)
{
    char buf[1024];
    snprintf(e->where, sizeof e->where, "--set %s", assignment);
    snprintf(buf, sizeof buf, "%s", assignment);
    char *eq = strchr(buf, '=');
    char *dot = strchr(buf, '.');
    if (!eq || !dot || dot > eq) {
        set_msg(e, "expected section.key=value");
        return -1;
    }
    *eq = '\0';
    *dot = '\0';
    const char *section = trim(buf);
    const char *name = trim(dot + 1);
    size_t idx;
    const struct cfg_key *k = find_key(c, section, name, &idx);
    if (!k) {
        set_msg(e, "%s.%s: unknown key", section, name);
        return -1;
    }
    if (parse_value(c, k, trim(eq + 1), e) != 0) {
        return -1;
    }
    c->origin[idx].file = "--set";
    c->origin[idx].line = 0;
    return 0;
}

int cfg_fail(const struct cfg *c, const char *section, const char *key, struct cfg_error *e,
             const char *fmt, ...)
{
    size_t idx;
    const struct cfg_key *k = find_key(c, section, key, &idx);
    if (k && c->origin[idx].file && c->origin[idx].line > 0) {
        snprintf(e->where, sizeof e->where, "%s:%d", c->origin[idx].file, c->origin[idx].line);
    } else if (k && c->origin[idx].file) {
        snprintf(e->where, sizeof e->where, "%s", c->origin[idx].file);
    } else {
        snprintf(e->where, sizeof e->where, "default");
    }
    char reason[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(reason, sizeof reason, fmt, ap);
    va_end(ap);
    set_msg(e, "%s.%s: %s", section, key, reason);
    return -1;
}

void cfg_error_print(FILE *f, const char *prog, const struct cfg_error *e)
{
    fprintf(f, "%s: %s: %s\n", prog, e->where, e->msg);
}

static void format_value(const struct cfg *c, const struct cfg_key *k, char *out, size_t n)
{
    const char *slot = (const char *)c->target + k->offset;
    int iv;
    double dv;
    switch (k->type) {
    case CFG_DOUBLE:
        memcpy(&dv, slot, sizeof dv);
        /* The shortest form that reads back exactly: 22.75e-6 stays readable, pi stays pi. */
        snprintf(out, n, "%.15g", dv);
        if (strtod(out, NULL) != dv) {
            snprintf(out, n, "%.17g", dv);
        }
        break;
    case CFG_INT:
        memcpy(&iv, slot, sizeof iv);
        snprintf(out, n, "%d", iv);
        break;
    case CFG_BOOL:
        memcpy(&iv, slot, sizeof iv);
        snprintf(out, n, "%s", iv ? "true" : "false");
        break;
    case CFG_STRING:
        snprintf(out, n, "%s", slot);
        break;
    case CFG_ENUM:
        memcpy(&iv, slot, sizeof iv);
        snprintf(out, n, "%s", k->names[iv]);
        break;
    }
}

static void format_value(const struct cfg *c, const struct cfg_key *k, char *out, size_t n);

static void describe_range(const struct cfg_key *k, char *out, size_t n)
{
    out[0] = '\0';
    if (k->type == CFG_DOUBLE || k->type == CFG_INT) {
        snprintf(out, n, "[%g, %g]%s%s", k->min, k->max, k->unit[0] ? " " : "", k->unit);
    } else if (k->type == CFG_BOOL) {
        snprintf(out, n, "true|false");
    } else if (k->type == CFG_ENUM) {
        for (int i = 0; k->names[i]; i++) {
            strncat(out, i ? "|" : "", n - strlen(out) - 1);
            strncat(out, k->names[i], n - strlen(out) - 1);
        }
    } else {
        snprintf(out, n, "text");
    }
}

void cfg_print_help(FILE *f, const struct cfg *c)
{
    const char *section = "";
    for (size_t i = 0; i < c->n; i++) {
        const struct cfg_key *k = &c->keys[i];
        char range[256];
        if (strcmp(section, k->section)) {
            section = k->section;
            fprintf(f, "\n[%s]\n", section);
        }
        char value[256];
        describe_range(k, range, sizeof range);
        format_value(c, k, value, sizeof value);
        fprintf(f, "  %-22s %s (default %s; %s)\n", k->key, k->help, value, range);
    }
}

void cfg_write(FILE *f, const struct cfg *c)
{
    const char *section = "";
    for (size_t i = 0; i < c->n; i++) {
        const struct cfg_key *k = &c->keys[i];
        char value[512];
        if (strcmp(section, k->section)) {
            section = k->section;
            fprintf(f, "%s[%s]\n", i ? "\n" : "", section);
        }
        format_value(c, k, value, sizeof value);
        fprintf(f, "%s = %s", k->key, value);
        fprintf(f, "    ; %s%s%s", k->unit, k->unit[0] ? ", " : "", k->help);
        if (c->origin[i].file && c->origin[i].line > 0) {
            fprintf(f, " [%s:%d]", c->origin[i].file, c->origin[i].line);
        } else if (c->origin[i].file) {
            fprintf(f, " [%s]", c->origin[i].file);
        }
        fprintf(f, "\n");
    }
}
