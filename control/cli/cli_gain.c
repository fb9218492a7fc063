/*
 * pendulum-mpc gain: the closed-form gain Khat, the input sequence dU and the predicted
 * terminal state of cases 1-4 for given A_k, B_k (JSON on stdin, JSON on stdout).
 */
#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "pendulum/mpc.h"

static void gain_usage(FILE *f)
{
    fprintf(f,
            "usage: pendulum-mpc gain [--solver dense|structured] < problem.json\n"
            "\n"
            "Reads {\"case\":1..4, \"lambda\":L, \"T\":T, \"A\":[N][4][4], \"B\":[N][4],\n"
            "\"dx0\":[n], \"weights\":[n], \"solver\":\"dense\"|\"structured\"} on stdin, with\n"
            "n = 4 (n = 5 for case 4, the cart position integrator last), 1 <= N <= %d.\n"
            "lambda (>= 0) is required by cases 3 and 4, T (> 0) by case 4; weights are\n"
            "optional (identity), solver defaults to structured (--solver wins over the key).\n"
            "Writes {\"Khat\":[n], \"dU\":[N], \"dx_N\":[n]} on stdout: du_0 = -Khat . dx0.\n"
            "Exit: 0 solved, 1 the solver failed (singular or non-finite), 2 invalid input.\n",
            MPC_HORIZON_MAX);
}

/*
 * Copies the JSON array @p a of exactly @p n finite numbers into @p out.
 * @return NULL when fine, else a static string saying what is wrong with it
 */
static const char *gain_numbers(const cJSON *a, int n, double *out)
{
    if (!cJSON_IsArray(a)) {
        return "must be an array";
    }
    if (cJSON_GetArraySize(a) != n) {
        return n == 4 ? "must have 4 elements" : n == 5 ? "must have 5 elements"
                                                        : "has the wrong length";
    }
    int i = 0;
    const cJSON *e;
    cJSON_ArrayForEach(e, a)
    {
        if (!cJSON_IsNumber(e)) {
            return "must hold numbers only";
        }
        if (!isfinite(e->valuedouble)) {
            return "must hold finite numbers";
        }
        out[i++] = e->valuedouble;
    }
    return NULL;
}

static int gain_bad(const char *key, const char *what)
{
    fprintf(stderr, "pendulum-mpc gain: \"%s\" %s\n", key, what);
    return CLI_EXIT_INPUT;
}

/* A required or optional finite number; @return 1 if present and valid, 0 absent, -1 bad. */
static int gain_number(const cJSON *root, const char *key, double *v)
{
    const cJSON *j = cJSON_GetObjectItemCaseSensitive(root, key);
    if (!j) {
        return 0;
    }
    if (!cJSON_IsNumber(j) || !isfinite(j->valuedouble)) {
        return -1;
    }
    *v = j->valuedouble;
    return 1;
}

static void gain_print(const char *key, const double *v, int n, const char *sep)
{
    printf("\"%s\":[", key);
    for (int i = 0; i < n; i++) {
        printf("%s%.17g", i ? "," : "", v[i]);
    }
    printf("]%s", sep);
}

struct gain_problem {
    int mpc_case;
    int N;
    int nx;
    double lambda;
    double T;
    enum mpc_solver_kind solver;
    double *A;
    double *B;
    double dx0[MPC_NX_MAX];
    double weights[MPC_NX_MAX];
    int have_weights;
};

/* Checks the whole input and fills @p p; @return CLI_EXIT_OK or CLI_EXIT_INPUT (message out). */
static int gain_parse(const cJSON *root, struct gain_problem *p)
{
    const char *err;
    if (!cJSON_IsObject(root)) {
        fprintf(stderr, "pendulum-mpc gain: the input must be a JSON object\n");
        return CLI_EXIT_INPUT;
    }
    const cJSON *c = cJSON_GetObjectItemCaseSensitive(root, "case");
    if (!c) {
        return gain_bad("case", "is missing (1..4)");
    }
    if (!cJSON_IsNumber(c) || c->valuedouble != floor(c->valuedouble) || c->valuedouble < 1 ||
        c->valuedouble > 4) {
        return gain_bad("case", "must be an integer 1..4");
    }
    p->mpc_case = (int)c->valuedouble;
    p->nx = mpc_nx((enum mpc_case)p->mpc_case);

    p->lambda = 0.0;
    int r = gain_number(root, "lambda", &p->lambda);
    if (r < 0) {
        return gain_bad("lambda", "must be a finite number");
    }
    if (r == 0 && p->mpc_case >= MPC_CASE_TERMINAL_WEIGHTED) {
        return gain_bad("lambda", "is missing (cases 3 and 4 weight the input with it)");
    }
    if (p->lambda < 0.0) {
        return gain_bad("lambda", "must not be negative");
    }
    p->T = 0.0;
    r = gain_number(root, "T", &p->T);
    if (r < 0) {
        return gain_bad("T", "must be a finite number");
    }
    if (r == 0 && p->mpc_case == MPC_CASE_INTEGRATOR) {
        return gain_bad("T", "is missing (case 4 integrates with it)");
    }
    if (r > 0 && !(p->T > 0.0)) {
        return gain_bad("T", "must be positive");
    }

    const cJSON *s = cJSON_GetObjectItemCaseSensitive(root, "solver");
    if (s) {
        if (cJSON_IsString(s) && !strcmp(s->valuestring, "dense")) {
            p->solver = MPC_SOLVER_DENSE;
        } else if (cJSON_IsString(s) && !strcmp(s->valuestring, "structured")) {
            p->solver = MPC_SOLVER_STRUCTURED;
        } else {
            return gain_bad("solver", "must be \"dense\" or \"structured\"");
        }
    }

    const cJSON *A = cJSON_GetObjectItemCaseSensitive(root, "A");
    const cJSON *B = cJSON_GetObjectItemCaseSensitive(root, "B");
    if (!A) {
        return gain_bad("A", "is missing ([N][4][4])");
    }
    if (!B) {
        return gain_bad("B", "is missing ([N][4])");
    }
    if (!cJSON_IsArray(A)) {
        return gain_bad("A", "must be an array [N][4][4]");
    }
    if (!cJSON_IsArray(B)) {
        return gain_bad("B", "must be an array [N][4]");
    }
    p->N = cJSON_GetArraySize(A);
    if (p->N < 1 || p->N > MPC_HORIZON_MAX) {
        fprintf(stderr, "pendulum-mpc gain: \"A\" must hold 1..%d matrices (the horizon N), not %d\n",
                MPC_HORIZON_MAX, p->N);
        return CLI_EXIT_INPUT;
    }
    if (cJSON_GetArraySize(B) != p->N) {
        fprintf(stderr, "pendulum-mpc gain: \"B\" must hold as many vectors as \"A\" matrices (%d), not %d\n",
                p->N, cJSON_GetArraySize(B));
        return CLI_EXIT_INPUT;
    }
    p->A = malloc(sizeof(double) * 16 * (size_t)p->N);
    p->B = malloc(sizeof(double) * 4 * (size_t)p->N);
    if (!p->A || !p->B) {
        fprintf(stderr, "pendulum-mpc gain: out of memory\n");
        return CLI_EXIT_FAILED;
    }
    int k = 0;
    const cJSON *Ak;
    cJSON_ArrayForEach(Ak, A)
    {
        if (!cJSON_IsArray(Ak) || cJSON_GetArraySize(Ak) != 4) {
            fprintf(stderr, "pendulum-mpc gain: \"A\"[%d] must be a 4x4 array of rows\n", k);
            return CLI_EXIT_INPUT;
        }
        int i = 0;
        const cJSON *row;
        cJSON_ArrayForEach(row, Ak)
        {
            err = gain_numbers(row, 4, p->A + 16 * k + 4 * i);
            if (err) {
                fprintf(stderr, "pendulum-mpc gain: \"A\"[%d][%d] %s\n", k, i, err);
                return CLI_EXIT_INPUT;
            }
            i++;
        }
        k++;
    }
    k = 0;
    const cJSON *Bk;
    cJSON_ArrayForEach(Bk, B)
    {
        err = gain_numbers(Bk, 4, p->B + 4 * k);
        if (err) {
            fprintf(stderr, "pendulum-mpc gain: \"B\"[%d] %s\n", k, err);
            return CLI_EXIT_INPUT;
        }
        k++;
    }

    const cJSON *x0 = cJSON_GetObjectItemCaseSensitive(root, "dx0");
    if (!x0) {
        return gain_bad("dx0", p->nx == 5 ? "is missing ([5], case 4)" : "is missing ([4])");
    }
    err = gain_numbers(x0, p->nx, p->dx0);
    if (err) {
        return gain_bad("dx0", err);
    }
    const cJSON *w = cJSON_GetObjectItemCaseSensitive(root, "weights");
    p->have_weights = w != NULL;
    if (w) {
        err = gain_numbers(w, p->nx, p->weights);
        if (err) {
            return gain_bad("weights", err);
        }
        for (int i = 0; i < p->nx; i++) {
            if (p->weights[i] < 0.0) {
                return gain_bad("weights", "must not be negative");
            }
        }
    }
    return CLI_EXIT_OK;
}

int cli_gain(int argc, char **argv)
{
    int forced = -1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            gain_usage(stdout);
            return CLI_EXIT_OK;
        }
        if (!strcmp(argv[i], "--solver") && i + 1 < argc) {
            i++;
            if (!strcmp(argv[i], "dense")) {
                forced = MPC_SOLVER_DENSE;
            } else if (!strcmp(argv[i], "structured")) {
                forced = MPC_SOLVER_STRUCTURED;
            } else {
                fprintf(stderr, "pendulum-mpc gain: --solver must be dense or structured\n");
                return CLI_EXIT_INPUT;
            }
            continue;
        }
        fprintf(stderr, "pendulum-mpc gain: unknown argument '%s'\n", argv[i]);
        gain_usage(stderr);
        return CLI_EXIT_INPUT;
    }

    int status;
    char *text = cli_read_all(stdin, "pendulum-mpc gain", &status);
    if (!text) {
        return status;
    }
    cJSON *root = cJSON_Parse(text);
    free(text);
    if (!root) {
        fprintf(stderr, "pendulum-mpc gain: stdin is not valid JSON\n");
        return CLI_EXIT_INPUT;
    }

    struct gain_problem p;
    memset(&p, 0, sizeof p);
    p.solver = MPC_SOLVER_STRUCTURED;
    int rc = gain_parse(root, &p);
    cJSON_Delete(root);
    if (forced >= 0) {
        p.solver = (enum mpc_solver_kind)forced;
    }
    void *mem = NULL;
    double *dU = NULL;
    if (rc == CLI_EXIT_OK) {
        const struct mpc_dims dims = {p.N, (enum mpc_case)p.mpc_case, p.solver};
        const size_t sz = mpc_memsize(&dims);
        struct mpc *m = NULL;
        dU = malloc(sizeof(double) * (size_t)p.N);
        if (!sz || posix_memalign(&mem, 64, sz) != 0 || !dU) {
            fprintf(stderr, "pendulum-mpc gain: out of memory\n");
            rc = CLI_EXIT_FAILED;
        } else {
            const struct mpc_settings set = {p.lambda, p.T, p.have_weights ? p.weights : NULL};
            double khat[MPC_NX_MAX], dxN[MPC_NX_MAX];
            enum mpc_status st = mpc_create(&dims, mem, &m);
            if (st == MPC_OK) {
                st = mpc_solve(m, &set, p.A, p.B, p.dx0, khat, dU, dxN);
            }
            if (st != MPC_OK) {
                fprintf(stderr, "pendulum-mpc gain: the %s solver failed: %s\n",
                        p.solver == MPC_SOLVER_DENSE ? "dense" : "structured", mpc_status_name(st));
                rc = st == MPC_ERR_ARGUMENT ? CLI_EXIT_INPUT : CLI_EXIT_FAILED;
            } else {
                printf("{");
                gain_print("Khat", khat, p.nx, ",");
                gain_print("dU", dU, p.N, ",");
                gain_print("dx_N", dxN, p.nx, "}\n");
                if (fflush(stdout) != 0) {
                    rc = CLI_EXIT_FAILED;
                }
            }
        }
    }
    free(mem);
    free(dU);
    free(p.A);
    free(p.B);
    return rc;
}
