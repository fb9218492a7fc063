/*
 * The command line every program of the project shares (getopt_long): --config FILE,
 * --set SECTION.KEY=VALUE (repeatable, applied in order after the file), --check-config,
 * --summary FILE, --help, and a program's own shorthands, each of which stands for one --set
 * ("--lockstep" for "sim.mode=lockstep", "--duration S" for "sim.duration=S").
 * A bad command line is reported on stderr and exits OPTS_EXIT_USAGE; a bad value of a known
 * key is the configuration's business (CFG_EXIT_CONFIG, 78).
 */
#ifndef PENDULUM_OPTS_H
#define PENDULUM_OPTS_H

#ifdef __cplusplus
extern "C" {
#endif

#define OPTS_EXIT_USAGE 64  /* sysexits.h EX_USAGE */
#define OPTS_MAX_SETS 128
#define OPTS_SET_LEN 600

/** A shorthand: "--name" for the fixed @p assignment, or "--name V" when it holds one "%s". */
struct opts_alias {
    const char *name;
    const char *assignment;
};

struct opts {
    const char *config;         /* --config FILE, or NULL */
    const char *summary;        /* --summary FILE, or NULL */
    int check_only;             /* --check-config */
    int help;                   /* --help or -h: the caller prints its usage and exits 0 */
    int nsets;
    char *sets[OPTS_MAX_SETS];  /* the assignments, in the order given; point into buf */
    char buf[OPTS_MAX_SETS][OPTS_SET_LEN];
};

/**
 * Parses @p argv. @return 0, or OPTS_EXIT_USAGE after printing "@p prog: reason" on stderr
 * (an unknown option, a missing value, a stray argument, a repeated --config).
 */
int opts_parse(struct opts *o, const char *prog, int argc, char **argv,
               const struct opts_alias *aliases, int naliases);

#ifdef __cplusplus
}
#endif

#endif
