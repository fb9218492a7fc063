/*
 * pendulum-mpc: a command-line tool over the control library, JSON on stdin and stdout.
 * Each subcommand returns the exit status: 0 done, 2 invalid input (with a message on stderr
 * naming what is wrong), 1 a failure of the computation itself.
 */
#ifndef PENDULUM_CLI_H
#define PENDULUM_CLI_H

#define CLI_EXIT_OK 0
#define CLI_EXIT_FAILED 1
#define CLI_EXIT_INPUT 2

#include <stdio.h>

/* The most a JSON input may hold: the largest legal one (gain at N = 200) is about 100 kB. */
#define CLI_INPUT_MAX (1 << 20)

/**
 * Reads all of @p f into a NUL-terminated heap string (cli_util.c). NULL when the input is
 * larger than CLI_INPUT_MAX (CLI_EXIT_INPUT) or memory ran out (CLI_EXIT_FAILED): the message,
 * prefixed with @p prog, is on stderr and the exit status in @p status.
 */
char *cli_read_all(FILE *f, const char *prog, int *status);

int cli_model(int argc, char **argv);      /* cli_model.c */
int cli_reference(int argc, char **argv);  /* cli_reference.c */
int cli_gain(int argc, char **argv);       /* cli_gain.c */
int cli_bench(int argc, char **argv);      /* cli_bench.c */

#endif
