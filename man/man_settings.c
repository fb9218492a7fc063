/*
 * pendulum-man-settings: a configuration file's man page (section 5) with its SETTINGS made
 * from the program's own key table, at build time, so that the page lists every key the
 * program reads with the type, default, range and unit the program checks, and cannot drift.
 *
 *   pendulum-man-settings PROGRAM TEMPLATE OUT
 *
 * PROGRAM is pendulumd, pendulum-sim or pendulum-canbridge. TEMPLATE is the page's hand-written
 * roff; its line `.\" SETTINGS` becomes one .SS per [section] and one .TP per key. A default is
 * the program's own before any file or --set (the libraries' defaults included, which the table
 * leaves to them), written as cfg_write() writes it, i.e. as it would stand in the file.
 * Exit status: 0 written, 1 an I/O error or no marker in TEMPLATE, 64 bad command line.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pendulum/config.h"
#include "pendulum/opts.h"
#include "plant.h"
#include "settings.h"

/* The canbridge's settings.h has a header guard and a struct of its own name; both settings.h
 * are found through the include path of one directory each, so the bridge's comes in by path. */
#include "../daemon/canbridge/settings.h"

#define MARKER ".\\\" SETTINGS"

/* One program's table bound to its defaults. */
static int bind_table(const char *program, struct cfg *c, struct cfg_error *e)
{
    static struct daemon_settings d;
    static struct sim_config sim;
    static struct canbridge_settings bridge;
    size_t n;
    if (strcmp(program, "pendulumd") == 0) {
        settings_defaults(&d);
        const struct cfg_key *k = settings_table(&n);
        return cfg_init(c, k, n, &d, e);
    }
    if (strcmp(program, "pendulum-sim") == 0) {
        return sim_config_init(c, &sim, e);
    }
    if (strcmp(program, "pendulum-canbridge") == 0) {
        canbridge_settings_defaults(&bridge);
        const struct cfg_key *k = canbridge_settings_table(&n);
        return cfg_init(c, k, n, &bridge, e);
    }
    snprintf(e->msg, sizeof e->msg, "unknown program '%s'", program);
    return 1;
}

/* Text as roff reads it literally: a backslash is \e, a minus is \- (a hyphen in roff is not
 * the ASCII minus a user types), and a line may not start with a control character. */
static void roff_text(FILE *f, const char *s, int line_start)
{
    if (line_start && (s[0] == '.' || s[0] == '\'')) {
        fputs("\\&", f);
    }
    for (; *s; s++) {
        if (*s == '\\') {
            fputs("\\e", f);
        } else if (*s == '-') {
            fputs("\\-", f);
        } else {
            fputc(*s, f);
        }
    }
}

/* A number of the table's range, as cfg_print_help shows it. */
static void roff_number(FILE *f, double v)
{
    char buf[64];
    snprintf(buf, sizeof buf, "%g", v);
    roff_text(f, buf, 0);
}

/*
 * The key's default as the file would hold it: cfg_write() of a one-row view of the table,
 * "key = VALUE    ; unit, help", cut at the comment. One formatter for --check-config, the
 * written configuration and this page.
 */
static int default_text(const struct cfg *c, size_t i, char *out, size_t size)
{
    static struct cfg one;
    memset(&one, 0, sizeof one);
    one.keys = &c->keys[i];
    one.n = 1;
    one.target = c->target;
    char *buf = NULL;
    size_t len = 0;
    FILE *m = open_memstream(&buf, &len);
    if (!m) {
        return -1;
    }
    cfg_write(m, &one);
    fclose(m);
    const char *eq = strstr(buf, " = ");
    const char *end = eq ? strstr(eq, "    ; ") : NULL;
    if (!end) {
        free(buf);
        return -1;
    }
    eq += 3;
    snprintf(out, size, "%.*s", (int)(end - eq), eq);
    free(buf);
    return 0;
}

static void roff_type(FILE *f, const struct cfg_key *k)
{
    switch (k->type) {
    case CFG_DOUBLE:
    case CFG_INT:
        fputs(k->type == CFG_INT ? "An integer from " : "A number from ", f);
        roff_number(f, k->min);
        fputs(" to ", f);
        roff_number(f, k->max);
        if (k->unit[0]) {
            fputc(' ', f);
            roff_text(f, k->unit, 0);
        }
        break;
    case CFG_BOOL:
        fputs("True or false (also yes or no, on or off, 1 or 0)", f);
        break;
    case CFG_ENUM:
        fputs("One of ", f);
        for (int j = 0; k->names[j]; j++) {
            fprintf(f, "%s\\fB", j ? (k->names[j + 1] ? ", " : " or ") : "");
            roff_text(f, k->names[j], 0);
            fputs("\\fR", f);
        }
        break;
    case CFG_STRING:
        fprintf(f, "Text of at most %zu bytes", k->size - 1);
        break;
    }
}

static int emit_settings(FILE *f, const struct cfg *c)
{
    const char *section = "";
    for (size_t i = 0; i < c->n; i++) {
        const struct cfg_key *k = &c->keys[i];
        char def[512];
        if (default_text(c, i, def, sizeof def) != 0) {
            return -1;
        }
        if (strcmp(section, k->section) != 0) {
            section = k->section;
            fputs(".SS \"[", f);
            roff_text(f, section, 0);
            fputs("]\"\n", f);
        }
        fputs(".TP\n\\fB", f);
        roff_text(f, k->key, 0);
        fputs("\\fR = ", f);
        if (def[0]) {
            fputs("\\fB", f);
            roff_text(f, def, 0);
            fputs("\\fR", f);
        } else {
            fputs("(empty)", f);
        }
        if ((k->type == CFG_DOUBLE || k->type == CFG_INT) && k->unit[0]) {
            fputc(' ', f);
            roff_text(f, k->unit, 0);
        }
        fputc('\n', f);
        /* As in --help (it may start with an identifier: no capital letter put in). */
        const size_t hl = strlen(k->help);
        roff_text(f, k->help, 1);
        fputs(hl && k->help[hl - 1] == '.' ? "\n" : ".\n", f);
        fputs(".br\n", f);
        roff_type(f, k);
        fputs(".\n", f);
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: pendulum-man-settings PROGRAM TEMPLATE OUT\n");
        return OPTS_EXIT_USAGE;
    }
    static struct cfg c;
    struct cfg_error e = {{0}, {0}};
    int rc = bind_table(argv[1], &c, &e);
    if (rc != 0) {
        fprintf(stderr, "pendulum-man-settings: %s: %s\n", argv[1], e.msg);
        return rc == 1 ? OPTS_EXIT_USAGE : 1;
    }
    FILE *in = fopen(argv[2], "r");
    if (!in) {
        perror(argv[2]);
        return 1;
    }
    FILE *out = fopen(argv[3], "w");
    if (!out) {
        perror(argv[3]);
        fclose(in);
        return 1;
    }
    char line[4096];
    int found = 0, failed = 0;
    while (fgets(line, sizeof line, in)) {
        if (strncmp(line, MARKER, strlen(MARKER)) == 0 && strcspn(line + strlen(MARKER), "\n") == 0) {
            found = 1;
            failed |= emit_settings(out, &c) != 0;
        } else {
            fputs(line, out);
        }
    }
    fclose(in);
    failed |= fclose(out) != 0;
    if (!found) {
        fprintf(stderr, "pendulum-man-settings: %s: no line '%s' to put the settings at\n",
                argv[2], MARKER);
    }
    if (!found || failed) {
        remove(argv[3]);
        return 1;
    }
    return 0;
}
