/*
 * The LTV prediction model along the reference (paper, eq. 19-21). Euler discretisation on
 * purpose: it is what the paper's closed-form solution was derived and tuned with.
 */
#include "pendulum/ltv.h"

void ltv_build(const struct model_params *p, const struct ref_trajectory *r, double t0, double T,
               int N, double *A, double *B)
{
    for (int k = 0; k < N; k++) {
        double x[MODEL_NX], u, Ac[MODEL_NX * MODEL_NX], Bc[MODEL_NX];
        double *Ak = A + (size_t)k * MODEL_NX * MODEL_NX;
        double *Bk = B + (size_t)k * MODEL_NX;

        ref_at(r, t0 + k * T, x, &u);
        model_jacobians(p, x, u, Ac, Bc, NULL);
        for (int i = 0; i < MODEL_NX; i++) {
            for (int j = 0; j < MODEL_NX; j++) {
                Ak[i * MODEL_NX + j] = (i == j ? 1.0 : 0.0) + T * Ac[i * MODEL_NX + j];
            }
            Bk[i] = T * Bc[i];
        }
    }
}
