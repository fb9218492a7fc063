#include "pendulum/config.h"
#include "pendulum/lcm_url.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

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

static int parse_double(const struct cfg_key *k, const char *text, char *slot,
                        struct cfg_error *e)
{
    char *end = NULL;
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

static int parse_int(const struct cfg_key *k, const char *text, char *slot, struct cfg_error *e)
{
    char *end = NULL;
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

static int parse_bool(const struct cfg_key *k, const char *text, char *slot, struct cfg_error *e)
{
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

static int parse_enum(const struct cfg_key *k, const char *text, char *slot, struct cfg_error *e)
{
    for (int i = 0; k->names[i]; i++) {
        if (!strcmp(text, k->names[i])) {
            memcpy(slot, &i, sizeof i);
            return 0;
        }
    }
    char list[256] = "";
    for (int i = 0; k->names[i]; i++) {
        strncat(list, i ? ", " : "", sizeof list - strlen(list) - 1);
        strncat(list, k->names[i], sizeof list - strlen(list) - 1);
    }
    set_msg(e, "%s.%s: '%s' is not one of: %s", k->section, k->key, text, list);
    return -1;
}

/* Parses @p text into the key's slot. Writes the reason into e->msg on failure. */
static int parse_value(const struct cfg *c, const struct cfg_key *k, const char *text,
                       struct cfg_error *e)
{
    char *slot = (char *)c->target + k->offset;
    switch (k->type) {
    case CFG_DOUBLE:
        return parse_double(k, text, slot, e);
    case CFG_INT:
        return parse_int(k, text, slot, e);
    case CFG_BOOL:
        return parse_bool(k, text, slot, e);
    case CFG_STRING:
        if (strlen(text) >= k->size) {
            set_msg(e, "%s.%s: longer than %zu characters", k->section, k->key, k->size - 1);
            return -1;
        }
        strcpy(slot, text);
        return 0;
    case CFG_ENUM:
        return parse_enum(k, text, slot, e);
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

/* ---- the file: read whole, then parsed line by line (no line limit) ---- */

/* Reports the first error of a file: the later ones are usually consequences. */
static int file_error(struct cfg *c, int line, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static int file_error(struct cfg *c, int line, const char *fmt, ...)
{
    if (!c->failed) {
        struct cfg_error *e = c->err;
        snprintf(e->where, sizeof e->where, "%s:%d", c->loading, line);
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(e->msg, sizeof e->msg, fmt, ap);
        va_end(ap);
        c->failed = 1;
    }
    return -1;
}

static int is_blank(char ch)
{
    return ch == ' ' || ch == '\t';
}

static int hex_digit(char ch)
{
    if (ch >= '0' && ch <= '9') {
        return ch - '0';
    }
    if (ch >= 'a' && ch <= 'f') {
        return ch - 'a' + 10;
    }
    if (ch >= 'A' && ch <= 'F') {
        return ch - 'A' + 10;
    }
    return -1;
}

/* What may follow a value or a [section]: blanks, then nothing or a comment. */
static int only_comment(const char *s)
{
    while (is_blank(*s)) {
        s++;
    }
    return *s == '\0' || *s == ';' || *s == '#';
}

/*
 * A "quoted value" in place: @p s points at the opening quote; the unescaped text is written
 * over it. @return NULL, or the reason it is not a quoted value.
 */
static const char *unquote(char *s)
{
    char *out = s;
    const char *in = s + 1;
    for (;;) {
        char ch = *in++;
        if (ch == '\0') {
            return "the closing quote is missing";
        }
        if (ch == '"') {
            break;
        }
        if (ch == '\\') {
            ch = *in++;
            switch (ch) {
            case '\\':
            case '"':
                break;
            case 'n':
                ch = '\n';
                break;
            case 't':
                ch = '\t';
                break;
            case 'r':
                ch = '\r';
                break;
            case 'x': {
                const int hi = hex_digit(in[0]);
                const int lo = hi < 0 ? -1 : hex_digit(in[1]);
                if (lo < 0) {
                    return "\\x needs two hex digits";
                }
                ch = (char)(hi << 4 | lo);
                in += 2;
                if (ch == '\0') {
                    return "\\x00: a value cannot hold a NUL byte";
                }
                break;
            }
            default:
                return "unknown escape (use \\\\, \\\", \\n, \\t, \\r or \\xHH)";
            }
        }
        *out++ = ch;
    }
    if (!only_comment(in)) {
        return "text after the closing quote";
    }
    *out = '\0';
    return NULL;
}

static int on_key(struct cfg *c, int lineno, const char *section, const char *name,
                  const char *value)
{
    size_t idx;
    struct cfg_error local;

    if (!section[0]) {
        return file_error(c, lineno, "%s: keys belong in a [section]", name);
    }
    const struct cfg_key *k = find_key(c, section, name, &idx);
    if (!k) {
        int known_section = 0;
        for (size_t i = 0; i < c->n; i++) {
            known_section |= !strcmp(c->keys[i].section, section);
        }
        if (known_section) {
            return file_error(c, lineno, "%s.%s: unknown key", section, name);
        }
        return file_error(c, lineno, "[%s]: unknown section", section);
    }
    if (parse_value(c, k, value, &local) != 0) {
        return file_error(c, lineno, "%s", local.msg);
    }
    c->origin[idx].file = c->loading;
    c->origin[idx].line = lineno;
    return 0;
}

/* One line, NUL-terminated, without its newline. */
static int parse_line(struct cfg *c, int lineno, char *line, char *section, size_t section_size)
{
    char *s = line;
    while (is_blank(*s)) {
        s++;
    }
    char *end = s + strlen(s);
    while (end > s && (is_blank(end[-1]) || end[-1] == '\r')) {
        *--end = '\0';
    }
    if (*s == '\0' || *s == ';' || *s == '#') {
        return 0;
    }
    if (*s == '[') {
        char *close = strchr(s, ']');
        if (!close || !only_comment(close + 1)) {
            return file_error(c, lineno, "not a 'key = value' line or a [section]");
        }
        *close = '\0';
        const char *name = trim(s + 1);
        if (strlen(name) >= section_size) {
            return file_error(c, lineno, "[%.40s...]: unknown section", name);
        }
        strcpy(section, name);
        return 0;
    }
    char *eq = strchr(s, '=');
    if (!eq) {
        return file_error(c, lineno, "not a 'key = value' line or a [section]");
    }
    *eq = '\0';
    const char *name = trim(s);
    char *value = eq + 1;
    while (is_blank(*value)) {
        value++;
    }
    if (!name[0]) {
        return file_error(c, lineno, "not a 'key = value' line or a [section]");
    }
    if (*value == '"') {
        const char *why = unquote(value);
        if (why) {
            return file_error(c, lineno, "%s.%s: %s", section[0] ? section : "?", name, why);
        }
    } else {
        /* An inline comment starts at ';' or '#' after a blank, as in the example files. */
        for (char *p = value; *p; p++) {
            if ((*p == ';' || *p == '#') && (p == value || is_blank(p[-1]))) {
                *p = '\0';
                break;
            }
        }
        value = (char *)trim(value);
    }
    return on_key(c, lineno, section, name, value);
}

int cfg_load_text(struct cfg *c, const char *name, char *text, size_t len, struct cfg_error *e)
{
    c->loading = name;
    c->err = e;
    c->failed = 0;
    char section[CFG_NAME_MAX] = "";
    char *line = text;
    /* A UTF-8 byte order mark, as some editors write. */
    if (len >= 3 && !memcmp(line, "\xEF\xBB\xBF", 3)) {
        line += 3;
    }
    int lineno = 0;
    while (line < text + len && !c->failed) {
        lineno++;
        char *nl = memchr(line, '\n', (size_t)(text + len - line));
        char *stop = nl ? nl : text + len;
        *stop = '\0';
        if (strlen(line) != (size_t)(stop - line)) {
            file_error(c, lineno, "a NUL byte: not a text file");
            break;
        }
        parse_line(c, lineno, line, section, sizeof section);
        line = stop + 1;
    }
    return c->failed ? -1 : 0;
}

/* The file opened for reading, if it is a regular file no larger than CFG_FILE_MAX.
 * @return the descriptor, or -1 with the reason in @p e. */
static int open_config_file(const char *path, struct cfg_error *e)
{
    /* O_NONBLOCK: opening a FIFO must not wait for a writer before it can be refused. */
    const int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
    if (fd < 0) {
        set_msg(e, "cannot open: %s", strerror(errno));
        return -1;
    }
    struct stat st;
    if (fstat(fd, &st) != 0) {
        set_msg(e, "cannot stat: %s", strerror(errno));
    } else if (S_ISDIR(st.st_mode)) {
        set_msg(e, "is a directory, not a configuration file");
    } else if (!S_ISREG(st.st_mode)) {
        set_msg(e, "not a regular file (a device, FIFO or socket cannot be a configuration)");
    } else if (st.st_size > CFG_FILE_MAX) {
        set_msg(e, "larger than %d bytes: not a configuration file", CFG_FILE_MAX);
    } else {
        return fd;
    }
    close(fd);
    return -1;
}

/* The whole of @p fd, NUL-terminated, in a buffer the caller frees; its length in @p len.
 * @return NULL with the reason in @p e. */
static char *read_config_text(int fd, size_t *len, struct cfg_error *e)
{
    /* One byte more than the limit: a file that grew since fstat is caught too. */
    char *text = malloc(CFG_FILE_MAX + 2);
    if (!text) {
        set_msg(e, "out of memory");
        return NULL;
    }
    size_t n = 0;
    for (;;) {
        const ssize_t got = read(fd, text + n, CFG_FILE_MAX + 1 - n);
        if (got < 0 && errno == EINTR) {
            continue;
        }
        if (got < 0) {
            set_msg(e, "cannot read: %s", strerror(errno));
            free(text);
            return NULL;
        }
        n += (size_t)got;
        if (got == 0 || n > CFG_FILE_MAX) {
            break;
        }
    }
    if (n > CFG_FILE_MAX) {
        set_msg(e, "larger than %d bytes: not a configuration file", CFG_FILE_MAX);
        free(text);
        return NULL;
    }
    text[n] = '\0';
    *len = n;
    return text;
}

int cfg_load_file(struct cfg *c, const char *path, struct cfg_error *e)
{
    snprintf(e->where, sizeof e->where, "%s", path);
    const int fd = open_config_file(path, e);
    if (fd < 0) {
        return -1;
    }
    size_t len = 0;
    char *text = read_config_text(fd, &len, e);
    close(fd);
    if (!text) {
        return -1;
    }
    const int rc = cfg_load_text(c, path, text, len, e);
    free(text);
    return rc;
}

int cfg_set(struct cfg *c, const char *assignment, struct cfg_error *e)
{
    snprintf(e->where, sizeof e->where, "--set %s", assignment);
    /* A copy as long as the argument: a long value is not cut short. */
    char *buf = strdup(assignment);
    if (!buf) {
        set_msg(e, "out of memory");
        return -1;
    }
    int rc = -1;
    char *eq = strchr(buf, '=');
    char *dot = strchr(buf, '.');
    if (!eq || !dot || dot > eq) {
        set_msg(e, "expected section.key=value");
        goto out;
    }
    *eq = '\0';
    *dot = '\0';
    const char *section = trim(buf);
    const char *name = trim(dot + 1);
    size_t idx;
    const struct cfg_key *k = find_key(c, section, name, &idx);
    if (!k) {
        set_msg(e, "%s.%s: unknown key", section, name);
        goto out;
    }
    if (parse_value(c, k, trim(eq + 1), e) != 0) {
        goto out;
    }
    c->origin[idx].file = "--set";
    c->origin[idx].line = 0;
    rc = 0;
out:
    free(buf);
    return rc;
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

int cfg_is_set(const struct cfg *c, const char *section, const char *key)
{
    size_t idx;
    return find_key(c, section, key, &idx) && c->origin[idx].file != NULL;
}

const char *cfg_check_ranges(const struct cfg_key *keys, size_t n, const void *target, char *why,
                             size_t whylen)
{
    for (size_t i = 0; i < n; i++) {
        const struct cfg_key *k = &keys[i];
        const char *slot = (const char *)target + k->offset;
        double v;
        int iv;
        if (k->type == CFG_DOUBLE) {
            memcpy(&v, slot, sizeof v);
        } else if (k->type == CFG_INT) {
            memcpy(&iv, slot, sizeof iv);
            v = iv;
        } else {
            continue;
        }
        if (!(v >= k->min && v <= k->max)) {
            snprintf(why, whylen, "%s must be in [%g, %g]%s%s", k->key, k->min, k->max,
                     k->unit[0] ? " " : "", k->unit);
            return k->key;
        }
    }
    return NULL;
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

/* A string that the parser would not read back as it is: quoted, with escapes. */
static int needs_quotes(const char *v)
{
    if (v[0] == '"' || is_blank(v[0]) || (v[0] && is_blank(v[strlen(v) - 1]))) {
        return 1;
    }
    for (const unsigned char *p = (const unsigned char *)v; *p; p++) {
        if (*p < 0x20 || *p == 0x7f || *p == ';' || *p == '#' || *p == '\\') {
            return 1;
        }
    }
    return 0;
}

static void write_escaped(FILE *f, const char *v)
{
    for (const unsigned char *p = (const unsigned char *)v; *p; p++) {
        if (*p == '"' || *p == '\\') {
            fprintf(f, "\\%c", *p);
        } else if (*p == '\n') {
            fputs("\\n", f);
        } else if (*p == '\t') {
            fputs("\\t", f);
        } else if (*p == '\r') {
            fputs("\\r", f);
        } else if (*p < 0x20 || *p == 0x7f) {
            fprintf(f, "\\x%02x", *p);
        } else {
            fputc(*p, f);
        }
    }
}

void cfg_write(FILE *f, const struct cfg *c)
{
    const char *section = "";
    for (size_t i = 0; i < c->n; i++) {
        const struct cfg_key *k = &c->keys[i];
        if (strcmp(section, k->section)) {
            section = k->section;
            fprintf(f, "%s[%s]\n", i ? "\n" : "", section);
        }
        fprintf(f, "%s = ", k->key);
        if (k->type == CFG_STRING) {
            const char *v = (const char *)c->target + k->offset;
            if (needs_quotes(v)) {
                fputc('"', f);
                write_escaped(f, v);
                fputc('"', f);
            } else {
                fputs(v, f);
            }
        } else {
            char value[64];
            format_value(c, k, value, sizeof value);
            fputs(value, f);
        }
        fprintf(f, "    ; %s%s%s", k->unit, k->unit[0] ? ", " : "", k->help);
        /* The origin is a comment: escaped, so that no path can start a line of its own. */
        if (c->origin[i].file) {
            fputs(" [", f);
            write_escaped(f, c->origin[i].file);
            if (c->origin[i].line > 0) {
                fprintf(f, ":%d", c->origin[i].line);
            }
            fputc(']', f);
        }
        fprintf(f, "\n");
    }
}

/* ---- the LCM URL (lcm_url.h) ---- */

const char *cfg_lcm_url_check(const char *url)
{
    if (!url[0]) {
        return NULL; /* liblcm's default ($LCM_DEFAULT_URL or udpm://239.255.76.67:7667) */
    }
    struct lcm_url u;
    return lcm_url_parse(url, &u);
}

int cfg_lcm_url_fail(const struct cfg *c, const char *url, struct cfg_error *e)
{
    const char *why = cfg_lcm_url_check(url);
    if (why) {
        return cfg_fail(c, "lcm", "url", e, "'%s': %s", url, why);
    }
    const char *env = getenv("LCM_DEFAULT_URL");
    if (!url[0] && env && (why = cfg_lcm_url_check(env))) {
        return cfg_fail(c, "lcm", "url", e, "empty, and $LCM_DEFAULT_URL '%s': %s", env, why);
    }
    return 0;
}
