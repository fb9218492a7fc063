/*
 * The LTV prediction model along the reference (paper, eq. 19-21). Euler discretisation on
 * purpose: it is what the paper's closed-form solution was derived and tuned with.
 */
#include "pendulum/ltv.h"

#include <string.h>

void ltv_build(const struct model_params *p, const struct ref_trajectory *r, double t0, double T,
               int N, double *A, double *B)
{
    for (int k = 0; k < N; k++) {
        double *Ak = A + (size_t)k * MODEL_NX * MODEL_NX;
        double *Bk = B + (size_t)k * MODEL_NX;
        const double t = t0 + k * T;
        /* Past its end the reference is x_end with u = 0 (ref_at), so the stages there are all
         * the same, bit for bit: the first is copied (all of them while balancing). */
        if (k > 0 && T >= 0.0 && (r->len <= 0 || t0 + (k - 1) * T > r->t_end)) {
            memcpy(Ak, Ak - MODEL_NX * MODEL_NX, MODEL_NX * MODEL_NX * sizeof(double));
            memcpy(Bk, Bk - MODEL_NX, MODEL_NX * sizeof(double));
            continue;
        }
        double x[MODEL_NX], u;
        ref_at(r, t, x, &u);
        model_jacobians_euler(p, x, u, T, Ak, Bk);
    }
}
