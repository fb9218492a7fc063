/*
 * pendulum-mpc model: f(x, u) and the analytic Jacobians A = df/dx, B = df/du of the model,
 * for checking the C model against another implementation.
 */
#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "pendulum/model.h"

static void model_usage(FILE *f)
{
    fprintf(f,
            "usage: pendulum-mpc model < input.json\n"
            "\n"
            "input:  {\"x\":[q1,q2,q1dot,q2dot], \"u\":F, \"params\":{\"m0\":..,\"m1\":..,\"ls\":..,\n"
            "         \"theta\":..,\"fr\":..,\"c\":..,\"fc\":..,\"fc_vel\":..,\"g\":..}}  (params optional,\n"
            "         each key optional: the paper's Table 2 values by default)\n"
            "output: {\"f\":[4], \"A\":[[4],[4],[4],[4]], \"B\":[4]}  (SI units, %%.17g)\n"
            "exit: 0 done, 2 invalid input (the message names what is wrong)\n");
}

static int model_number(const cJSON *v, double *out)
{
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble)) {
        return 0;
    }
    *out = v->valuedouble;
    return 1;
}

/* @return NULL when the input is valid, else the message. Fills x, u, p. */
static const char *model_parse(const cJSON *root, double x[MODEL_NX], double *u,
                               struct model_params *p, char *msg, size_t msglen)
{
    if (!cJSON_IsObject(root)) {
        return "the input is not a JSON object";
    }
    const cJSON *it;
    cJSON_ArrayForEach(it, root)
    {
        if (strcmp(it->string, "x") && strcmp(it->string, "u") && strcmp(it->string, "params")) {
            snprintf(msg, msglen, "unknown input key \"%s\" (expected x, u, params)", it->string);
            return msg;
        }
    }
    const cJSON *jx = cJSON_GetObjectItemCaseSensitive(root, "x");
    if (!jx) {
        return "\"x\" is missing";
    }
    if (!cJSON_IsArray(jx) || cJSON_GetArraySize(jx) != MODEL_NX) {
        return "\"x\" must be an array of 4 numbers (q1, q2, q1dot, q2dot)";
    }
    for (int i = 0; i < MODEL_NX; i++) {
        if (!model_number(cJSON_GetArrayItem(jx, i), &x[i])) {
            snprintf(msg, msglen, "\"x\"[%d] is not a finite number", i);
            return msg;
        }
    }
    const cJSON *ju = cJSON_GetObjectItemCaseSensitive(root, "u");
    if (!ju) {
        return "\"u\" is missing";
    }
    if (!model_number(ju, u)) {
        return "\"u\" must be a finite number (the force, N)";
    }
    const cJSON *jp = cJSON_GetObjectItemCaseSensitive(root, "params");
    if (jp) {
        if (!cJSON_IsObject(jp)) {
            return "\"params\" must be an object";
        }
        struct {
            const char *name;
            double *dst;
        } keys[] = {
            {"m0", &p->m0}, {"m1", &p->m1}, {"ls", &p->ls}, {"theta", &p->theta},
            {"fr", &p->fr}, {"c", &p->c},   {"fc", &p->fc}, {"fc_vel", &p->fc_vel},
            {"g", &p->g},
        };
        cJSON_ArrayForEach(it, jp)
        {
            int found = 0;
            for (size_t i = 0; i < sizeof keys / sizeof keys[0]; i++) {
                if (!strcmp(it->string, keys[i].name)) {
                    if (!model_number(it, keys[i].dst)) {
                        snprintf(msg, msglen, "\"params\".\"%s\" is not a finite number",
                                 it->string);
                        return msg;
                    }
                    found = 1;
                }
            }
            if (!found) {
                snprintf(msg, msglen,
                         "unknown parameter \"params\".\"%s\" (expected m0, m1, ls, theta, fr, "
                         "c, fc, fc_vel, g)",
                         it->string);
                return msg;
            }
        }
    }
    const char *bad = model_params_check(p);
    if (bad) {
        snprintf(msg, msglen, "invalid params: %s", bad);
        return msg;
    }
    return NULL;
}

int cli_model(int argc, char **argv)
{
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            model_usage(stdout);
            return CLI_EXIT_OK;
        }
        fprintf(stderr, "pendulum-mpc model: unknown option '%s'\n", argv[i]);
        model_usage(stderr);
        return CLI_EXIT_INPUT;
    }
    int status;
    char *text = cli_read_all(stdin, "pendulum-mpc model", &status);
    if (!text) {
        return status;
    }
    cJSON *root = cJSON_Parse(text);
    free(text);
    if (!root) {
        fprintf(stderr, "pendulum-mpc model: stdin is not valid JSON\n");
        return CLI_EXIT_INPUT;
    }
    struct model_params p;
    model_params_default(&p);
    double x[MODEL_NX], u = 0.0;
    char msg[256];
    const char *bad = model_parse(root, x, &u, &p, msg, sizeof msg);
    cJSON_Delete(root);
    if (bad) {
        fprintf(stderr, "pendulum-mpc model: %s\n", bad);
        return CLI_EXIT_INPUT;
    }
    double f[MODEL_NX], A[MODEL_NX * MODEL_NX], B[MODEL_NX];
    model_jacobians(&p, x, u, A, B, f);
    for (int i = 0; i < MODEL_NX * MODEL_NX; i++) {
        if (!isfinite(A[i]) || (i < MODEL_NX && (!isfinite(f[i]) || !isfinite(B[i])))) {
            fprintf(stderr, "pendulum-mpc model: the result is not finite\n");
            return CLI_EXIT_FAILED;
        }
    }
    printf("{\"f\":[%.17g,%.17g,%.17g,%.17g],\"A\":[", f[0], f[1], f[2], f[3]);
    for (int i = 0; i < MODEL_NX; i++) {
        printf("%s[%.17g,%.17g,%.17g,%.17g]", i ? "," : "", A[i * 4], A[i * 4 + 1], A[i * 4 + 2],
               A[i * 4 + 3]);
    }
    printf("],\"B\":[%.17g,%.17g,%.17g,%.17g]}\n", B[0], B[1], B[2], B[3]);
    if (fflush(stdout) != 0) {
        fprintf(stderr, "pendulum-mpc model: write failed\n");
        return CLI_EXIT_FAILED;
    }
    return CLI_EXIT_OK;
}
