/*
 * pendulum-mpc bench: time per control period of the online work of the daemon, i.e. the N
 * Jacobians along the swing-up reference (ltv_build) plus one MPC solve, for cases 3 and 4 and
 * both solvers, as JSON. --dump-problem writes one of the problems it timed, so that other QP
 * solvers can be timed on exactly the same numbers (tools/bench-mpc).
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cli.h"
#include "pendulum/ltv.h"
#include "pendulum/model.h"
#include "pendulum/mpc.h"

#define BENCH_RUNS_MAX 100000
#include "pendulum/reference.h"

static void bench_usage(FILE *f)
{
    fprintf(f,
            "usage: pendulum-mpc bench [--runs R] [--warmup W] [--horizon N] [--T T]\n"
            "                          [--lambda L] [--t0 S] [--dump-problem FILE]\n"
            "\n"
            "Times the online work of one control period: ltv_build() of N Jacobians along the\n"
            "swing-up reference from hanging at rest, then mpc_solve(), for cases 3 and 4 with\n"
            "the dense and the structured solver; the horizon start moves by Tc each run so\n"
            "that the whole swing is sampled. R runs (20000) after W warm-up runs (2000), each at\n"
            "most 100000; T in [0.001, 1] s, t0 in [0, 1000] s;\n"
            "N 30, T 0.04 s, lambda 0.01. Writes JSON: median and p99 in microseconds of the\n"
            "whole period, of the Jacobians alone and of the solve alone (Khat, as the\n"
            "daemon asks), and of the solve that also gives dU and dx_N.\n"
            "--dump-problem FILE writes the A_k, B_k at t0 (S seconds into the reference, 1.0)\n"
            "and dx0 with the solvers' dU and Khat, as JSON, for tools/bench-mpc.\n");
}

static int bench_parse_double(const char *s, double *v)
{
    char *end;
    errno = 0;
    *v = strtod(s, &end);
    return end != s && *end == '\0' && errno == 0 && isfinite(*v);
}

static double bench_now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
}

static int bench_cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Median and 99th percentile of @p v (sorted in place). */
static void bench_stats(double *v, int n, double *median, double *p99)
{
    qsort(v, (size_t)n, sizeof *v, bench_cmp);
    *median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    int i = (int)ceil(0.99 * n) - 1;
    *p99 = v[i < 0 ? 0 : i];
}

struct bench_setup {
    int runs, warmup, N;
    double T, lambda, t0;
    struct model_params mp;
    struct ref_trajectory ref;
    double dx0[MPC_NX_MAX];
};

struct bench_result {
    double online_med, online_p99, ltv_med, ltv_p99, solve_med, solve_p99, solve_du_med,
        solve_du_p99;
    enum mpc_kernel kernel;
};

static void *bench_solver(const struct bench_setup *b, int c, enum mpc_solver_kind kd,
                          struct mpc **m)
{
    const struct mpc_dims dims = {b->N, (enum mpc_case)c, kd};
    void *mem = NULL;
    if (posix_memalign(&mem, 64, mpc_memsize(&dims)) != 0) {
        return NULL;
    }
    if (mpc_create(&dims, mem, m) != MPC_OK) {
        free(mem);
        return NULL;
    }
    return mem;
}

/*
 * The period's work as the daemon does it: Jacobians along the reference from t0, then the
 * solve for Khat alone (the controller passes no dU). The same solve with dU and dx_N asked
 * for is timed beside it. @return the solver's status (the first one that is not ok)
 */
static enum mpc_status bench_case(const struct bench_setup *b, int c, enum mpc_solver_kind kd,
                                  double *A, double *B, double *times, struct bench_result *res)
{
    struct mpc *m;
    void *mem = bench_solver(b, c, kd, &m);
    if (!mem) {
        return MPC_ERR_ARGUMENT;
    }
    const struct mpc_settings set = {b->lambda, b->T, NULL};
    const int total = b->warmup + b->runs;
    double *t_ltv = times, *t_solve = times + b->runs, *t_all = times + 2 * b->runs;
    double *t_du = times + 3 * b->runs;
    double khat[MPC_NX_MAX], dxN[MPC_NX_MAX], dU[MPC_HORIZON_MAX];
    const double span = b->ref.t_end > 0.0 ? b->ref.t_end : 1.0;
    enum mpc_status worst = MPC_OK;
    volatile double sink = 0.0;

    for (int i = 0; i < total; i++) {
        const double t0 = fmod(i * b->ref.Tc, span);
        const double ta = bench_now_us();
        ltv_build(&b->mp, &b->ref, t0, b->T, b->N, A, B);
        const double tb = bench_now_us();
        enum mpc_status st = mpc_solve(m, &set, A, B, b->dx0, khat, NULL, NULL);
        const double tc = bench_now_us();
        sink += khat[0];
        if (st != MPC_OK && worst == MPC_OK) {
            worst = st;
        }
        const double td = bench_now_us();
        st = mpc_solve(m, &set, A, B, b->dx0, khat, dU, dxN);
        const double te = bench_now_us();
        sink += dU[0];
        if (st != MPC_OK && worst == MPC_OK) {
            worst = st;
        }
        if (i >= b->warmup) {
            t_ltv[i - b->warmup] = tb - ta;
            t_solve[i - b->warmup] = tc - tb;
            t_all[i - b->warmup] = tc - ta;
            t_du[i - b->warmup] = te - td;
        }
    }
    (void)sink;
    bench_stats(t_all, b->runs, &res->online_med, &res->online_p99);
    bench_stats(t_ltv, b->runs, &res->ltv_med, &res->ltv_p99);
    bench_stats(t_solve, b->runs, &res->solve_med, &res->solve_p99);
    bench_stats(t_du, b->runs, &res->solve_du_med, &res->solve_du_p99);
    res->kernel = mpc_kernel_of(m);
    free(mem);
    return worst;
}

static void bench_fprint_vec(FILE *f, const double *v, int n)
{
    fputc('[', f);
    for (int i = 0; i < n; i++) {
        fprintf(f, "%s%.17g", i ? "," : "", v[i]);
    }
    fputc(']', f);
}

/* The problem at t0 with what both solvers make of it, for the peers of tools/bench-mpc. */
static int bench_dump(const struct bench_setup *b, const char *path, double *A, double *B)
{
    FILE *f = fopen(path, "w");
    if (!f) {
        fprintf(stderr, "pendulum-mpc bench: cannot write %s: %s\n", path, strerror(errno));
        return CLI_EXIT_INPUT;
    }
    ltv_build(&b->mp, &b->ref, b->t0, b->T, b->N, A, B);
    fprintf(f, "{\"N\":%d,\"T\":%.17g,\"lambda\":%.17g,\"t0\":%.17g,\n\"A\":[", b->N, b->T,
            b->lambda, b->t0);
    for (int k = 0; k < b->N; k++) {
        fprintf(f, "%s[", k ? ",\n" : "");
        for (int i = 0; i < 4; i++) {
            fprintf(f, "%s", i ? "," : "");
            bench_fprint_vec(f, A + 16 * k + 4 * i, 4);
        }
        fputc(']', f);
    }
    fprintf(f, "],\n\"B\":[");
    for (int k = 0; k < b->N; k++) {
        fprintf(f, "%s", k ? ",\n" : "");
        bench_fprint_vec(f, B + 4 * k, 4);
    }
    fprintf(f, "],\n\"dx0\":");
    bench_fprint_vec(f, b->dx0, MPC_NX_MAX);
    fprintf(f, ",\n\"solutions\":[");
    int first = 1;
    for (int c = MPC_CASE_TERMINAL_WEIGHTED; c <= MPC_CASE_INTEGRATOR; c++) {
        for (int kd = MPC_SOLVER_DENSE; kd <= MPC_SOLVER_STRUCTURED; kd++) {
            struct mpc *m;
            void *mem = bench_solver(b, c, (enum mpc_solver_kind)kd, &m);
            const struct mpc_settings set = {b->lambda, b->T, NULL};
            double khat[MPC_NX_MAX], dxN[MPC_NX_MAX], dU[MPC_HORIZON_MAX];
            const enum mpc_status st = mem ? mpc_solve(m, &set, A, B, b->dx0, khat, dU, dxN)
                                           : MPC_ERR_ARGUMENT;
            free(mem);
            const int nx = mpc_nx((enum mpc_case)c);
            fprintf(f, "%s{\"case\":%d,\"solver\":\"%s\",\"status\":\"%s\"", first ? "" : ",\n", c,
                    kd == MPC_SOLVER_DENSE ? "dense" : "structured", mpc_status_name(st));
            first = 0;
            if (st == MPC_OK) {
                fprintf(f, ",\"Khat\":");
                bench_fprint_vec(f, khat, nx);
                fprintf(f, ",\"dU\":");
                bench_fprint_vec(f, dU, b->N);
                fprintf(f, ",\"dx_N\":");
                bench_fprint_vec(f, dxN, nx);
            }
            fputc('}', f);
        }
    }
    fprintf(f, "]}\n");
    if (fclose(f) != 0) {
        fprintf(stderr, "pendulum-mpc bench: writing %s failed\n", path);
        return CLI_EXIT_FAILED;
    }
    return CLI_EXIT_OK;
}

int cli_bench(int argc, char **argv)
{
    struct bench_setup b;
    memset(&b, 0, sizeof b);
    b.runs = 20000;
    b.warmup = 2000;
    b.N = 30;
    b.T = 0.04;
    b.lambda = 0.01;
    b.t0 = 1.0;
    const char *dump = NULL;

    for (int i = 1; i < argc; i++) {
        double v;
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            bench_usage(stdout);
            return CLI_EXIT_OK;
        }
        if (i + 1 >= argc) {
            fprintf(stderr, "pendulum-mpc bench: '%s' needs a value (or is unknown)\n", argv[i]);
            return CLI_EXIT_INPUT;
        }
        const char *opt = argv[i], *val = argv[++i];
        if (!strcmp(opt, "--dump-problem")) {
            dump = val;
            continue;
        }
        if (!bench_parse_double(val, &v)) {
            fprintf(stderr, "pendulum-mpc bench: %s must be a finite number, not '%s'\n", opt, val);
            return CLI_EXIT_INPUT;
        }
        /* Bounds on the work: 4 problems x (1e5 + 1e5) runs of about 60 us is about a minute. */
        if (!strcmp(opt, "--runs") && v >= 1 && v <= BENCH_RUNS_MAX && v == floor(v)) {
            b.runs = (int)v;
        } else if (!strcmp(opt, "--warmup") && v >= 0 && v <= BENCH_RUNS_MAX && v == floor(v)) {
            b.warmup = (int)v;
        } else if (!strcmp(opt, "--horizon") && v >= 5 && v <= MPC_HORIZON_MAX && v == floor(v)) {
            b.N = (int)v;
        } else if (!strcmp(opt, "--T") && v >= 1e-3 && v <= 1.0) {
            b.T = v;
        } else if (!strcmp(opt, "--lambda") && v >= 0.0) {
            b.lambda = v;
        } else if (!strcmp(opt, "--t0") && v >= 0.0 && v <= 1e3) {
            b.t0 = v;
        } else {
            fprintf(stderr, "pendulum-mpc bench: bad option or value out of range: %s %s\n", opt,
                    val);
            bench_usage(stderr);
            return CLI_EXIT_INPUT;
        }
    }

    model_params_default(&b.mp);
    struct ref_config rc;
    ref_config_default(&rc);
    const int cap = (int)ceil(rc.t_max / rc.Tc) + 2;
    void *ref_mem = malloc(ref_memsize(cap));
    double *A = malloc(sizeof(double) * 16 * (size_t)b.N);
    double *B = malloc(sizeof(double) * 4 * (size_t)b.N);
    double *times = malloc(sizeof(double) * 4 * (size_t)b.runs);
    if (!ref_mem || !A || !B || !times) {
        fprintf(stderr, "pendulum-mpc bench: out of memory\n");
        return CLI_EXIT_FAILED;
    }
    ref_init(&b.ref, cap, ref_mem);
    const double hanging[MODEL_NX] = {0.0, M_PI, 0.0, 0.0};
    const enum ref_status rs = ref_generate(&rc, &b.mp, hanging, &b.ref);
    if (b.ref.len < 2) {
        fprintf(stderr, "pendulum-mpc bench: no swing-up reference (%s)\n", ref_status_name(rs));
        return CLI_EXIT_FAILED;
    }
    /* A deviation of the size the estimator leaves during the swing. */
    const double dx0[MPC_NX_MAX] = {0.02, 0.05, -0.1, 0.2, 0.005};
    memcpy(b.dx0, dx0, sizeof dx0);

    int rc_out = CLI_EXIT_OK;
    if (dump) {
        rc_out = bench_dump(&b, dump, A, B);
        if (rc_out != CLI_EXIT_OK) {
            return rc_out;
        }
    }

    struct bench_result res[2][2];
    for (int c = 0; c < 2; c++) {
        for (int kd = 0; kd < 2; kd++) {
            const enum mpc_status st =
                bench_case(&b, MPC_CASE_TERMINAL_WEIGHTED + c, (enum mpc_solver_kind)kd, A, B, times,
                           &res[c][kd]);
            if (st != MPC_OK) {
                fprintf(stderr, "pendulum-mpc bench: case %d %s: %s somewhere on the reference\n",
                        3 + c, kd ? "structured" : "dense", mpc_status_name(st));
                rc_out = CLI_EXIT_FAILED;
            }
        }
    }

    printf("{\"horizon\":%d,\"T\":%.17g,\"lambda\":%.17g,\"runs\":%d,\"warmup\":%d,\n", b.N, b.T,
           b.lambda, b.runs, b.warmup);
    printf(" \"reference\":{\"status\":\"%s\",\"t_end\":%.17g,\"Tc\":%.17g},\n \"results\":[",
           ref_status_name(rs), b.ref.t_end, b.ref.Tc);
    for (int c = 0; c < 2; c++) {
        for (int kd = 0; kd < 2; kd++) {
            const struct bench_result *r = &res[c][kd];
            printf("%s\n  {\"case\":%d,\"solver\":\"%s\",\"online_median_us\":%.4f,"
                   "\"online_p99_us\":%.4f,\"ltv_median_us\":%.4f,\"ltv_p99_us\":%.4f,"
                   "\"solve_median_us\":%.4f,\"solve_p99_us\":%.4f,"
                   "\"solve_dU_median_us\":%.4f,\"solve_dU_p99_us\":%.4f,\"kernel\":\"%s\"}",
                   c || kd ? "," : "", 3 + c, kd ? "structured" : "dense", r->online_med,
                   r->online_p99, r->ltv_med, r->ltv_p99, r->solve_med, r->solve_p99,
                   r->solve_du_med, r->solve_du_p99,
                   kd ? mpc_kernel_name(r->kernel) : "-");
        }
    }
    printf("],\n \"dense_over_structured\":{\"3\":{\"online\":%.3f,\"solve\":%.3f},"
           "\"4\":{\"online\":%.3f,\"solve\":%.3f}}}\n",
           res[0][0].online_med / res[0][1].online_med, res[0][0].solve_med / res[0][1].solve_med,
           res[1][0].online_med / res[1][1].online_med, res[1][0].solve_med / res[1][1].solve_med);
    free(ref_mem);
    free(A);
    free(B);
    free(times);
    return rc_out;
}
