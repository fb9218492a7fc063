#include <stdlib.h>

#include "cli.h"

char *cli_read_all(FILE *f, const char *prog, int *status)
{
    size_t cap = 1 << 16, len = 0;
    char *buf = malloc(cap);
    if (!buf) {
        fprintf(stderr, "%s: out of memory reading the input\n", prog);
        *status = CLI_EXIT_FAILED;
        return NULL;
    }
    size_t got;
    while ((got = fread(buf + len, 1, cap - len - 1, f)) > 0) {
        len += got;
        if (len > CLI_INPUT_MAX) {
            fprintf(stderr, "%s: the input is larger than %d bytes\n", prog, CLI_INPUT_MAX);
            free(buf);
            *status = CLI_EXIT_INPUT;
            return NULL;
        }
        if (len + 1 == cap) {
            char *nb = realloc(buf, cap * 2);
            if (!nb) {
                fprintf(stderr, "%s: out of memory reading the input\n", prog);
                free(buf);
                *status = CLI_EXIT_FAILED;
                return NULL;
            }
            buf = nb;
            cap *= 2;
        }
    }
    buf[len] = '\0';
    return buf;
}
