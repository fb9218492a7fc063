#include "pendulum/opts.h"

#include <getopt.h>
#include <stdio.h>
#include <string.h>

enum { OPT_CONFIG = 'c', OPT_SET = 's', OPT_HELP = 'h', OPT_CHECK = 256, OPT_SUMMARY, OPT_ALIAS };

#define MAX_ALIASES 32

/* @p pattern with its one "%s" replaced by @p value (NULL: the pattern as it is). */
static int add_set(struct opts *o, const char *prog, const char *pattern, const char *value)
{
    if (o->nsets >= OPTS_MAX_SETS) {
        fprintf(stderr, "%s: more than %d settings on the command line\n", prog, OPTS_MAX_SETS);
        return OPTS_EXIT_USAGE;
    }
    char *b = o->buf[o->nsets];
    const char *hole = value ? strstr(pattern, "%s") : NULL;
    const int n = hole ? snprintf(b, OPTS_SET_LEN, "%.*s%s%s", (int)(hole - pattern), pattern,
                                  value, hole + 2)
                       : snprintf(b, OPTS_SET_LEN, "%s", pattern);
    if (n < 0 || n >= OPTS_SET_LEN) {
        fprintf(stderr, "%s: setting longer than %d characters\n", prog, OPTS_SET_LEN - 1);
        return OPTS_EXIT_USAGE;
    }
    o->sets[o->nsets++] = b;
    return 0;
}

/* getopt_long's table: the shared options, then one entry per shorthand. */
static void option_table(struct option *table, const struct opts_alias *aliases, int naliases)
{
    static const struct option shared[5] = {
        {"config", required_argument, NULL, OPT_CONFIG},
        {"set", required_argument, NULL, OPT_SET},
        {"check-config", no_argument, NULL, OPT_CHECK},
        {"summary", required_argument, NULL, OPT_SUMMARY},
        {"help", no_argument, NULL, OPT_HELP},
    };
    memcpy(table, shared, sizeof shared);
    for (int i = 0; i < naliases; i++) {
        table[5 + i] = (struct option){aliases[i].name,
                                       strstr(aliases[i].assignment, "%s") ? required_argument
                                                                           : no_argument,
                                       NULL, OPT_ALIAS + i};
    }
    table[5 + naliases] = (struct option){NULL, 0, NULL, 0};
}

/* One option getopt_long returned; @p arg as the user wrote it. @return 0 or OPTS_EXIT_USAGE. */
static int take_option(struct opts *o, const char *prog, int opt, const char *arg,
                       const struct opts_alias *aliases, const struct option *table)
{
    switch (opt) {
    case OPT_CONFIG:
        if (o->config) {
            fprintf(stderr, "%s: --config given twice\n", prog);
            return OPTS_EXIT_USAGE;
        }
        o->config = optarg;
        return 0;
    case OPT_SET:
        return add_set(o, prog, optarg, NULL);
    case OPT_CHECK:
        o->check_only = 1;
        return 0;
    case OPT_SUMMARY:
        o->summary = optarg;
        return 0;
    case OPT_HELP:
        o->help = 1;
        return 0;
    case ':':
        fprintf(stderr, "%s: option '%s' needs a value (see --help)\n", prog, arg);
        return OPTS_EXIT_USAGE;
    case '?':
        fprintf(stderr, "%s: unknown option '%s' (see --help)\n", prog, arg);
        return OPTS_EXIT_USAGE;
    default:
        return add_set(o, prog, aliases[opt - OPT_ALIAS].assignment,
                       table[5 + opt - OPT_ALIAS].has_arg ? optarg : NULL);
    }
}

int opts_parse(struct opts *o, const char *prog, int argc, char **argv,
               const struct opts_alias *aliases, int naliases)
{
    struct option table[5 + MAX_ALIASES + 1];
    memset(o, 0, sizeof *o);
    if (naliases > MAX_ALIASES) {
        fprintf(stderr, "%s: too many option shorthands\n", prog);
        return OPTS_EXIT_USAGE;
    }
    option_table(table, aliases, naliases);
    opterr = 0;  /* the reasons below name the option as the user wrote it */
    optind = 1;
    int opt;
    while ((opt = getopt_long(argc, argv, ":c:s:h", table, NULL)) != -1) {
        const int rc = take_option(o, prog, opt, argv[optind - 1], aliases, table);
        if (rc) {
            return rc;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "%s: unexpected argument '%s' (see --help)\n", prog, argv[optind]);
        return OPTS_EXIT_USAGE;
    }
    return 0;
}
