#include <stdio.h>
#include <string.h>

#include "cli.h"

static const struct {
    const char *name;
    int (*run)(int, char **);
    const char *help;
} commands[] = {
    {"model", cli_model, "f(x,u) and the Jacobians A, B: {\"x\":[4],\"u\":F[,\"params\":{}]}"},
    {"gain", cli_gain, "closed-form gain Khat and dU of cases 1-4 for given A_k, B_k"},
    {"reference", cli_reference, "the swing-up reference as CSV or JSON, with its figures"},
    {"bench", cli_bench, "time per control period of the online work, as JSON"},
};

static void usage(FILE *f)
{
    fprintf(f, "usage: pendulum-mpc COMMAND [OPTIONS] < input.json\n\ncommands:\n");
    for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++) {
        fprintf(f, "  %-10s %s\n", commands[i].name, commands[i].help);
    }
    fprintf(f, "\n'pendulum-mpc COMMAND --help' tells more.\n");
}

int main(int argc, char **argv)
{
    if (argc < 2 || !strcmp(argv[1], "--help") || !strcmp(argv[1], "-h")) {
        usage(argc < 2 ? stderr : stdout);
        return argc < 2 ? CLI_EXIT_INPUT : CLI_EXIT_OK;
    }
    for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++) {
        if (!strcmp(argv[1], commands[i].name)) {
            return commands[i].run(argc - 1, argv + 1);
        }
    }
    fprintf(stderr, "pendulum-mpc: unknown command '%s'\n", argv[1]);
    usage(stderr);
    return CLI_EXIT_INPUT;
}
