/*
 * The LTV prediction model along the reference (paper, eq. 19-21). Euler discretisation on
 * purpose: it is what the paper's closed-form solution was derived and tuned with.
 */
#include "pendulum/ltv.h"

#include <string.h>

/* Stages per call of model_jacobians_euler_n(): its states are gathered on the stack. */
#define LTV_BLOCK 32

void ltv_build(const struct model_params *p, const struct ref_trajectory *r, double t0, double T,
               int N, double *A, double *B)
{
    /* Past its end the reference is x_end with u = 0 (ref_at), so the stages there are all the
     * same, bit for bit: the first of them is computed and copied to the rest (all of them
     * while balancing). Stage k > 0 is such a copy when stage k - 1 is past the end. */
    int n = N;
    for (int k = 1; k < N; k++) {
        if (T >= 0.0 && (r->len <= 0 || t0 + (k - 1) * T > r->t_end)) {
            n = k;
            break;
        }
    }
    for (int k0 = 0; k0 < n; k0 += LTV_BLOCK) {
        const int m = n - k0 < LTV_BLOCK ? n - k0 : LTV_BLOCK;
        double x[LTV_BLOCK * MODEL_NX], u[LTV_BLOCK];
        for (int i = 0; i < m; i++) {
            ref_at(r, t0 + (k0 + i) * T, x + i * MODEL_NX, &u[i]);
        }
        model_jacobians_euler_n(p, m, x, u, T, A + (size_t)k0 * MODEL_NX * MODEL_NX,
                                B + (size_t)k0 * MODEL_NX);
    }
    for (int k = n; k < N; k++) {
        memcpy(A + (size_t)k * MODEL_NX * MODEL_NX, A + (size_t)(n - 1) * MODEL_NX * MODEL_NX,
               MODEL_NX * MODEL_NX * sizeof(double));
        memcpy(B + (size_t)k * MODEL_NX, B + (size_t)(n - 1) * MODEL_NX, MODEL_NX * sizeof(double));
    }
}
