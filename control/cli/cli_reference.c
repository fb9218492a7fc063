/*
 * pendulum-mpc reference: the swing-up reference on the Tc grid as CSV or JSON, with its
 * figures (status, truncation time, max |F|, max |q1|).
 */
#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "pendulum/model.h"
#include "pendulum/reference.h"

static void ref_usage(FILE *f)
{
    fprintf(f,
            "usage: pendulum-mpc reference [--format csv|json] [--x0 q1,q2,q1dot,q2dot]\n"
            "                              [--out FILE] [--input FILE|-] [--OPTION VALUE ...]\n"
            "\n"
            "Generates the swing-up reference from x0 (default hanging at rest: 0,pi,0,0) on the\n"
            "Tc grid. CSV (default): header t,q1,q2,q1dot,q2dot,u, figures on stderr. JSON:\n"
            "{\"status\",\"t_end\",\"max_abs_force\",\"max_abs_q1\",\"x_end\",\"t\",\"x\",\"u\"}.\n"
            "\n"
            "--input reads a JSON object {\"x0\":[4], \"params\":{m0,m1,ls,theta,fr,c,fc,fc_vel,g},\n"
            "\"config\":{Tc,n_accel,k_energy,k_center_p,k_center_d,track_half,force_max,\n"
            "force_ref_max,t_max,upright_angle,upright_rate,upright_cart,catch_angle,\n"
            "catch_energy}}; flags given after it win. At most 1e5 samples (t_max / Tc + 1, Tc in\n"
            "[1e-4, 0.1] s; 4 MB of memory and 13 MB of CSV) and 1 MiB of input. Every config and params key is also a flag,\n"
            "e.g. --n_accel 0.6 --m1 0.4.\n"
            "Exit: 0 reference made (status ok), 1 no reference inside the limits (status says\n"
            "why, the partial trajectory is still written), 2 invalid input.\n");
}

struct ref_cli_key {
    const char *name;
    double *dst;
};

static int ref_parse_double(const char *s, double *v)
{
    char *end;
    errno = 0;
    *v = strtod(s, &end);
    return end != s && *end == '\0' && errno == 0 && isfinite(*v);
}

static int ref_parse_x0(const char *s, double x0[MODEL_NX])
{
    char buf[256];
    if (strlen(s) >= sizeof buf) {
        return 0;
    }
    strcpy(buf, s);
    int n = 0;
    char *save = NULL;
    for (char *tok = strtok_r(buf, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        if (n >= MODEL_NX || !ref_parse_double(tok, &x0[n])) {
            return 0;
        }
        n++;
    }
    return n == MODEL_NX;
}

/* Applies the numeric members of @p obj to the keys; @return NULL or the offending key. */
static const char *ref_apply_object(const cJSON *obj, const struct ref_cli_key *keys, int nkeys)
{
    const cJSON *it;
    cJSON_ArrayForEach(it, obj)
    {
        int found = 0;
        for (int i = 0; i < nkeys; i++) {
            if (!strcmp(it->string, keys[i].name)) {
                if (!cJSON_IsNumber(it) || !isfinite(it->valuedouble)) {
                    return it->string;
                }
                *keys[i].dst = it->valuedouble;
                found = 1;
            }
        }
        if (!found) {
            return it->string;
        }
    }
    return NULL;
}

static int ref_read_input(const char *path, double x0[MODEL_NX], const struct ref_cli_key *pk,
                          int npk, const struct ref_cli_key *ck, int nck)
{
    FILE *f = strcmp(path, "-") ? fopen(path, "r") : stdin;
    if (!f) {
        fprintf(stderr, "pendulum-mpc reference: cannot open --input '%s': %s\n", path,
                strerror(errno));
        return 0;
    }
    int status;
    char *text = cli_read_all(f, "pendulum-mpc reference", &status);
    if (f != stdin) {
        fclose(f);
    }
    if (!text) {
        return 0;
    }
    cJSON *root = cJSON_Parse(text);
    free(text);
    if (!cJSON_IsObject(root)) {
        fprintf(stderr, "pendulum-mpc reference: the input is not a JSON object\n");
        cJSON_Delete(root);
        return 0;
    }
    int ok = 1;
    const cJSON *it;
    cJSON_ArrayForEach(it, root)
    {
        if (!strcmp(it->string, "x0")) {
            if (!cJSON_IsArray(it) || cJSON_GetArraySize(it) != MODEL_NX) {
                fprintf(stderr, "pendulum-mpc reference: \"x0\" must be an array of 4 numbers\n");
                ok = 0;
                break;
            }
            for (int i = 0; i < MODEL_NX; i++) {
                const cJSON *v = cJSON_GetArrayItem(it, i);
                if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble)) {
                    fprintf(stderr, "pendulum-mpc reference: \"x0\"[%d] is not a number\n", i);
                    ok = 0;
                    break;
                }
                x0[i] = v->valuedouble;
            }
        } else if (!strcmp(it->string, "params") || !strcmp(it->string, "config")) {
            const int is_p = !strcmp(it->string, "params");
            if (!cJSON_IsObject(it)) {
                fprintf(stderr, "pendulum-mpc reference: \"%s\" must be an object\n", it->string);
                ok = 0;
                break;
            }
            const char *bad = ref_apply_object(it, is_p ? pk : ck, is_p ? npk : nck);
            if (bad) {
                fprintf(stderr, "pendulum-mpc reference: \"%s\".\"%s\" is unknown or not a number\n",
                        it->string, bad);
                ok = 0;
                break;
            }
        } else {
            fprintf(stderr, "pendulum-mpc reference: unknown input key \"%s\"\n", it->string);
            ok = 0;
            break;
        }
    }
    cJSON_Delete(root);
    return ok;
}

static int ref_write_csv(FILE *f, const struct ref_trajectory *r)
{
    fprintf(f, "t,q1,q2,q1dot,q2dot,u\n");
    for (int k = 0; k < r->len; k++) {
        const double *x = r->x + (size_t)k * MODEL_NX;
        fprintf(f, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", k * r->Tc, x[0], x[1], x[2], x[3],
                r->u[k]);
    }
    return ferror(f) == 0;
}

static int ref_write_json(FILE *f, const struct ref_trajectory *r)
{
    fprintf(f, "{\"status\":\"%s\",\"t_end\":%.17g,\"max_abs_force\":%.17g,\"max_abs_q1\":%.17g,",
            ref_status_name(r->status), r->t_end, r->max_abs_force, r->max_abs_q1);
    fprintf(f, "\"Tc\":%.17g,\"x_end\":[%.17g,%.17g,%.17g,%.17g],\n\"t\":[", r->Tc, r->x_end[0],
            r->x_end[1], r->x_end[2], r->x_end[3]);
    for (int k = 0; k < r->len; k++) {
        fprintf(f, "%s%.17g", k ? "," : "", k * r->Tc);
    }
    fprintf(f, "],\n\"x\":[");
    for (int k = 0; k < r->len; k++) {
        const double *x = r->x + (size_t)k * MODEL_NX;
        fprintf(f, "%s[%.17g,%.17g,%.17g,%.17g]", k ? ",\n" : "", x[0], x[1], x[2], x[3]);
    }
    fprintf(f, "],\n\"u\":[");
    for (int k = 0; k < r->len; k++) {
        fprintf(f, "%s%.17g", k ? "," : "", r->u[k]);
    }
    fprintf(f, "]}\n");
    return ferror(f) == 0;
}

int cli_reference(int argc, char **argv)
{
    struct model_params p;
    struct ref_config c;
    double x0[MODEL_NX] = {0.0, M_PI, 0.0, 0.0};
    const char *format = "csv";
    const char *out = NULL;

    model_params_default(&p);
    ref_config_default(&c);
    const struct ref_cli_key pk[] = {
        {"m0", &p.m0}, {"m1", &p.m1}, {"ls", &p.ls}, {"theta", &p.theta}, {"fr", &p.fr},
        {"c", &p.c},   {"fc", &p.fc}, {"fc_vel", &p.fc_vel}, {"g", &p.g},
    };
    const struct ref_cli_key ck[] = {
        {"Tc", &c.Tc},
        {"n_accel", &c.n_accel},
        {"k_energy", &c.k_energy},
        {"k_center_p", &c.k_center_p},
        {"k_center_d", &c.k_center_d},
        {"track_half", &c.track_half},
        {"force_max", &c.force_max},
        {"force_ref_max", &c.force_ref_max},
        {"t_max", &c.t_max},
        {"upright_angle", &c.upright_angle},
        {"upright_rate", &c.upright_rate},
        {"upright_cart", &c.upright_cart},
        {"catch_angle", &c.catch_angle},
        {"catch_energy", &c.catch_energy},
    };
    const int npk = (int)(sizeof pk / sizeof pk[0]);
    const int nck = (int)(sizeof ck / sizeof ck[0]);

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            ref_usage(stdout);
            return CLI_EXIT_OK;
        }
        if (strncmp(a, "--", 2) != 0 || i + 1 >= argc) {
            fprintf(stderr, "pendulum-mpc reference: '%s' needs a value or is not an option\n", a);
            ref_usage(stderr);
            return CLI_EXIT_INPUT;
        }
        const char *v = argv[++i];
        const char *name = a + 2;
        if (!strcmp(name, "format")) {
            if (strcmp(v, "csv") && strcmp(v, "json")) {
                fprintf(stderr, "pendulum-mpc reference: --format must be csv or json, not '%s'\n",
                        v);
                return CLI_EXIT_INPUT;
            }
            format = v;
        } else if (!strcmp(name, "x0")) {
            if (!ref_parse_x0(v, x0)) {
                fprintf(stderr,
                        "pendulum-mpc reference: --x0 must be four numbers q1,q2,q1dot,q2dot, "
                        "not '%s'\n",
                        v);
                return CLI_EXIT_INPUT;
            }
        } else if (!strcmp(name, "out")) {
            out = v;
        } else if (!strcmp(name, "input")) {
            if (!ref_read_input(v, x0, pk, npk, ck, nck)) {
                return CLI_EXIT_INPUT;
            }
        } else {
            double *dst = NULL;
            for (int j = 0; j < npk && !dst; j++) {
                if (!strcmp(name, pk[j].name)) {
                    dst = pk[j].dst;
                }
            }
            for (int j = 0; j < nck && !dst; j++) {
                if (!strcmp(name, ck[j].name)) {
                    dst = ck[j].dst;
                }
            }
            if (!dst) {
                fprintf(stderr, "pendulum-mpc reference: unknown option '%s'\n", a);
                ref_usage(stderr);
                return CLI_EXIT_INPUT;
            }
            if (!ref_parse_double(v, dst)) {
                fprintf(stderr, "pendulum-mpc reference: %s must be a number, not '%s'\n", a, v);
                return CLI_EXIT_INPUT;
            }
        }
    }
    const char *bad = model_params_check(&p);
    if (bad) {
        fprintf(stderr, "pendulum-mpc reference: invalid params: %s\n", bad);
        return CLI_EXIT_INPUT;
    }
    /* Before anything is allocated: t_max / Tc is the memory, the work and the output. */
    const char *field = NULL;
    bad = ref_config_check(&c, &field);
    if (bad) {
        fprintf(stderr, "pendulum-mpc reference: config.%s: %s (Tc %g s, t_max %g s)\n", field,
                bad, c.Tc, c.t_max);
        return CLI_EXIT_INPUT;
    }
    if (!(fabs(x0[0]) < c.track_half)) {
        fprintf(stderr, "pendulum-mpc reference: x0 has the cart at %.17g m, outside the track "
                        "(|q1| must be below track_half = %.17g m)\n",
                x0[0], c.track_half);
        return CLI_EXIT_INPUT;
    }
    const int cap = (int)ceil(c.t_max / c.Tc - 1e-9) + 2;
    void *mem = malloc(ref_memsize(cap));
    if (!mem) {
        fprintf(stderr, "pendulum-mpc reference: out of memory\n");
        return CLI_EXIT_FAILED;
    }
    struct ref_trajectory r;
    ref_init(&r, cap, mem);
    enum ref_status st = ref_generate(&c, &p, x0, &r);
    if (st == REF_ERR_ARGUMENT) {
        fprintf(stderr,
                "pendulum-mpc reference: invalid configuration or initial state (check gains, "
                "limits, truncation set, force_ref_max <= force_max, |q1| < track_half)\n");
        free(mem);
        return CLI_EXIT_INPUT;
    }
    FILE *f = stdout;
    if (out) {
        f = fopen(out, "w");
        if (!f) {
            fprintf(stderr, "pendulum-mpc reference: cannot write '%s': %s\n", out,
                    strerror(errno));
            free(mem);
            return CLI_EXIT_INPUT;
        }
    }
    int ok = !strcmp(format, "json") ? ref_write_json(f, &r) : ref_write_csv(f, &r);
    if (f != stdout) {
        ok = (fclose(f) == 0) && ok;
    } else {
        ok = (fflush(f) == 0) && ok;
    }
    if (!strcmp(format, "csv") || out) {
        fprintf(stderr, "status %s t_end %.17g max_abs_force %.17g max_abs_q1 %.17g\n",
                ref_status_name(st), r.t_end, r.max_abs_force, r.max_abs_q1);
    }
    free(mem);
    if (!ok) {
        fprintf(stderr, "pendulum-mpc reference: write failed\n");
        return CLI_EXIT_FAILED;
    }
    return st == REF_OK ? CLI_EXIT_OK : CLI_EXIT_FAILED;
}
