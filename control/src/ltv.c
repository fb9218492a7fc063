/*
 * The LTV prediction model along the reference (paper, eq. 19-21). Euler discretisation on
 * purpose: it is what the paper's closed-form solution was derived and tuned with.
 */
#include "pendulum/ltv.h"

void ltv_build(const struct model_params *p, const struct ref_trajectory *r, double t0, double T,
               int N, double *A, double *B)
{
    for (int k = 0; k < N; k++) {
        double x[MODEL_NX], u;
        ref_at(r, t0 + k * T, x, &u);
        model_jacobians_euler(p, x, u, T, A + (size_t)k * MODEL_NX * MODEL_NX,
                              B + (size_t)k * MODEL_NX);
    }
}
