#include "pendulum/model.h"

#include <math.h>
#include <stddef.h>

void model_params_default(struct model_params *p)
{
    p->m0 = 4.0;
    p->m1 = 0.36;
    p->ls = 0.451;
    p->theta = 0.0111;
    p->fr = 10.0;
    p->c = 0.00145;
    p->fc = 0.0;
    p->fc_vel = 0.01;
    p->g = 9.81;
}

/* The first parameter that is wrong: its name in @p key, the reason returned. */
const char *model_params_check_key(const struct model_params *p, const char **key)
{
    static const struct {
        const char *key;
        size_t off;
        int zero_ok;
        const char *why;
    } rule[] = {
        {"m0", offsetof(struct model_params, m0), 0, "cart mass m0 must be positive"},
        {"m1", offsetof(struct model_params, m1), 0, "rod mass m1 must be positive"},
        {"ls", offsetof(struct model_params, ls), 0,
         "rod centre-of-gravity distance ls must be positive"},
        {"theta", offsetof(struct model_params, theta), 1, "rod inertia theta must not be negative"},
        {"fr", offsetof(struct model_params, fr), 1,
         "cart viscous friction fr must be finite and not negative"},
        {"c", offsetof(struct model_params, c), 1,
         "rod viscous friction c must be finite and not negative"},
        {"fc", offsetof(struct model_params, fc), 1,
         "Coulomb friction fc must be finite and not negative"},
        {"fc_vel", offsetof(struct model_params, fc_vel), 0,
         "Coulomb smoothing velocity fc_vel must be positive"},
        {"g", offsetof(struct model_params, g), 0, "gravity g must be positive"},
    };
    for (size_t i = 0; i < sizeof rule / sizeof rule[0]; i++) {
        const double v = *(const double *)((const char *)p + rule[i].off);
        if (!isfinite(v) || !(rule[i].zero_ok ? v >= 0.0 : v > 0.0)) {
            if (key) {
                *key = rule[i].key;
            }
            return rule[i].why;
        }
    }
    return NULL;
}

const char *model_params_check(const struct model_params *p)
{
    return model_params_check_key(p, NULL);
}

double model_pivot_inertia(const struct model_params *p)
{
    return p->theta + p->m1 * p->ls * p->ls;
}

/*
 * Both accelerations and, when asked, their partial derivatives. The mass matrix of eq. 31 is
 * H = [M, mlc; mlc, J] with M = m0 + m1, mlc = m1 ls cos q2, J = theta + m1 ls^2, so
 * qdd = H^-1 (r1, r2) with r1 = F + m1 ls sin q2 q2d^2 - fr q1d - fc tanh(q1d / v),
 * r2 = m1 ls g sin q2 - c q2d. The Coulomb term is smoothed so that the Jacobian exists.
 */
void model_jacobians(const struct model_params *p, const double x[MODEL_NX], double u,
                     double A[MODEL_NX * MODEL_NX], double B[MODEL_NX], double xdot[MODEL_NX])
{
    const double ml = p->m1 * p->ls;
    const double M = p->m0 + p->m1;
    const double J = model_pivot_inertia(p);
    const double s = sin(x[1]);
    const double c = cos(x[1]);
    const double q1d = x[2];
    const double q2d = x[3];
    const double th = tanh(q1d / p->fc_vel);

    const double mlc = ml * c;
    const double det = M * J - mlc * mlc;
    const double r1 = u + ml * s * q2d * q2d - p->fr * q1d - p->fc * th;
    const double r2 = ml * p->g * s - p->c * q2d;
    const double n1 = J * r1 - mlc * r2;
    const double n2 = M * r2 - mlc * r1;
    const double q1dd = n1 / det;
    const double q2dd = n2 / det;
    /* The Jacobians multiply by 1 / det: one division instead of eight (the Euler form below
     * makes the same products, so that the two stay equal bit for bit). */
    const double inv = 1.0 / det;

    if (xdot) {
        xdot[0] = q1d;
        xdot[1] = q2d;
        xdot[2] = q1dd;
        xdot[3] = q2dd;
    }
    if (A) {
        /* d/dq2: mlc' = -ml s, det' = 2 ml^2 c s, r1' = ml c q2d^2, r2' = ml g c. */
        const double dmlc = -ml * s;
        const double ddet = 2.0 * ml * ml * c * s;
        const double dr1 = ml * c * q2d * q2d;
        const double dr2 = ml * p->g * c;
        const double dn1 = J * dr1 - (dmlc * r2 + mlc * dr2);
        const double dn2 = M * dr2 - (dmlc * r1 + mlc * dr1);
        /* d/dq1d: r1 only. d/dq2d: r1 and r2. */
        const double dr1_dq1d = -p->fr - p->fc * (1.0 - th * th) / p->fc_vel;
        const double dr1_dq2d = 2.0 * ml * s * q2d;
        const double dr2_dq2d = -p->c;

        for (int i = 0; i < MODEL_NX * MODEL_NX; i++) {
            A[i] = 0.0;
        }
        A[0 * 4 + 2] = 1.0;
        A[1 * 4 + 3] = 1.0;
        A[2 * 4 + 1] = (dn1 * det - n1 * ddet) * (inv * inv);
        A[2 * 4 + 2] = J * dr1_dq1d * inv;
        A[2 * 4 + 3] = (J * dr1_dq2d - mlc * dr2_dq2d) * inv;
        A[3 * 4 + 1] = (dn2 * det - n2 * ddet) * (inv * inv);
        A[3 * 4 + 2] = -mlc * dr1_dq1d * inv;
        A[3 * 4 + 3] = (M * dr2_dq2d - mlc * dr1_dq2d) * inv;
    }
    if (B) {
        B[0] = 0.0;
        B[1] = 0.0;
        B[2] = J * inv;
        B[3] = -mlc * inv;
    }
}

void model_f(const struct model_params *p, const double x[MODEL_NX], double u,
             double xdot[MODEL_NX])
{
    model_jacobians(p, x, u, NULL, NULL, xdot);
}

void model_rk4_step(const struct model_params *p, double x[MODEL_NX], double u, double h)
{
    double k1[MODEL_NX], k2[MODEL_NX], k3[MODEL_NX], k4[MODEL_NX], xt[MODEL_NX];

    model_f(p, x, u, k1);
    for (int i = 0; i < MODEL_NX; i++) {
        xt[i] = x[i] + 0.5 * h * k1[i];
    }
    model_f(p, xt, u, k2);
    for (int i = 0; i < MODEL_NX; i++) {
        xt[i] = x[i] + 0.5 * h * k2[i];
    }
    model_f(p, xt, u, k3);
    for (int i = 0; i < MODEL_NX; i++) {
        xt[i] = x[i] + h * k3[i];
    }
    model_f(p, xt, u, k4);
    for (int i = 0; i < MODEL_NX; i++) {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

double model_force_for_accel(const struct model_params *p, const double x[MODEL_NX], double a)
{
    const double ml = p->m1 * p->ls;
    const double J = model_pivot_inertia(p);
    const double s = sin(x[1]);
    const double c = cos(x[1]);
    /* Second row of eq. 30 gives the rod's answer to the pivot acceleration; the first row
     * then gives the force. */
    const double q2dd = (ml * p->g * s - ml * c * a - p->c * x[3]) / J;
    return (p->m0 + p->m1) * a + ml * c * q2dd - ml * s * x[3] * x[3] + p->fr * x[2] +
           p->fc * tanh(x[2] / p->fc_vel);
}

double model_energy(const struct model_params *p, const double x[MODEL_NX])
{
    return 0.5 * model_pivot_inertia(p) * x[3] * x[3] + p->m1 * p->g * p->ls * (cos(x[1]) - 1.0);
}

double model_wrap_angle(double a)
{
    double w = fmod(a + M_PI, 2.0 * M_PI);
    if (w <= 0.0) {
        w += 2.0 * M_PI;
    }
    return w - M_PI;
}

/*
 * model_jacobians() fused with the Euler step of eq. 21, for the N stages of every period:
 * the same expressions in the same order (so the same bits), without the xdot branch, and
 * without tanh while the Coulomb term is off (fc = 0 makes its terms exactly zero anyway).
 * MODEL_LANES stages at a time, each step of the arithmetic as a loop over the lanes, so that
 * the compiler runs the stages side by side in vector registers: every lane does its own IEEE
 * operations, as one stage alone would (no reassociation, no contraction: the same bits). A
 * short block repeats its last stage in the lanes left over.
 */
#define MODEL_LANES 8

void model_jacobians_euler_n(const struct model_params *p, int n, const double *x, const double *u,
                             double T, double *Ad, double *Bd)
{
    const double ml = p->m1 * p->ls;
    const double M = p->m0 + p->m1;
    const double J = model_pivot_inertia(p);
    for (int k0 = 0; k0 < n; k0 += MODEL_LANES) {
        const int m = n - k0 < MODEL_LANES ? n - k0 : MODEL_LANES;
        double s[MODEL_LANES], c[MODEL_LANES], q1d[MODEL_LANES], q2d[MODEL_LANES];
        double uk[MODEL_LANES], fc_r1[MODEL_LANES], fc_dr1[MODEL_LANES];
        for (int i = 0; i < MODEL_LANES; i++) {
            if (i >= m) {
                s[i] = s[m - 1];
                c[i] = c[m - 1];
                q1d[i] = q1d[m - 1];
                q2d[i] = q2d[m - 1];
                uk[i] = uk[m - 1];
                fc_r1[i] = fc_r1[m - 1];
                fc_dr1[i] = fc_dr1[m - 1];
                continue;
            }
            const double *xk = x + (size_t)(k0 + i) * MODEL_NX;
            s[i] = sin(xk[1]);
            c[i] = cos(xk[1]);
            q1d[i] = xk[2];
            q2d[i] = xk[3];
            uk[i] = u[k0 + i];
            fc_r1[i] = 0.0;
            fc_dr1[i] = 0.0;
            if (p->fc != 0.0) {
                const double th = tanh(q1d[i] / p->fc_vel);
                fc_r1[i] = p->fc * th;
                fc_dr1[i] = p->fc * (1.0 - th * th) / p->fc_vel;
            }
        }
        double a9[MODEL_LANES], a10[MODEL_LANES], a11[MODEL_LANES], a13[MODEL_LANES];
        double a14[MODEL_LANES], a15[MODEL_LANES], b2[MODEL_LANES], b3[MODEL_LANES];
        for (int i = 0; i < MODEL_LANES; i++) {
            const double mlc = ml * c[i];
            const double det = M * J - mlc * mlc;
            const double r1 = uk[i] + ml * s[i] * q2d[i] * q2d[i] - p->fr * q1d[i] - fc_r1[i];
            const double r2 = ml * p->g * s[i] - p->c * q2d[i];
            const double n1 = J * r1 - mlc * r2;
            const double n2 = M * r2 - mlc * r1;
            const double inv = 1.0 / det;

            const double dmlc = -ml * s[i];
            const double ddet = 2.0 * ml * ml * c[i] * s[i];
            const double dr1 = ml * c[i] * q2d[i] * q2d[i];
            const double dr2 = ml * p->g * c[i];
            const double dn1 = J * dr1 - (dmlc * r2 + mlc * dr2);
            const double dn2 = M * dr2 - (dmlc * r1 + mlc * dr1);
            const double dr1_dq1d = -p->fr - fc_dr1[i];
            const double dr1_dq2d = 2.0 * ml * s[i] * q2d[i];
            const double dr2_dq2d = -p->c;

            a9[i] = T * ((dn1 * det - n1 * ddet) * (inv * inv));
            a10[i] = 1.0 + T * (J * dr1_dq1d * inv);
            a11[i] = T * ((J * dr1_dq2d - mlc * dr2_dq2d) * inv);
            a13[i] = T * ((dn2 * det - n2 * ddet) * (inv * inv));
            a14[i] = T * (-mlc * dr1_dq1d * inv);
            a15[i] = 1.0 + T * ((M * dr2_dq2d - mlc * dr1_dq2d) * inv);
            b2[i] = T * (J * inv);
            b3[i] = T * (-mlc * inv);
        }
        for (int i = 0; i < m; i++) {
            double *A = Ad + (size_t)(k0 + i) * MODEL_NX * MODEL_NX;
            double *B = Bd + (size_t)(k0 + i) * MODEL_NX;
            A[0] = 1.0;
            A[1] = 0.0;
            A[2] = T;
            A[3] = 0.0;
            A[4] = 0.0;
            A[5] = 1.0;
            A[6] = 0.0;
            A[7] = T;
            A[8] = 0.0;
            A[9] = a9[i];
            A[10] = a10[i];
            A[11] = a11[i];
            A[12] = 0.0;
            A[13] = a13[i];
            A[14] = a14[i];
            A[15] = a15[i];
            B[0] = 0.0;
            B[1] = 0.0;
            B[2] = b2[i];
            B[3] = b3[i];
        }
    }
}

void model_jacobians_euler(const struct model_params *p, const double x[MODEL_NX], double u,
                           double T, double Ad[MODEL_NX * MODEL_NX], double Bd[MODEL_NX])
{
    model_jacobians_euler_n(p, 1, x, &u, T, Ad, Bd);
}
