/*
 * The LTV model along the reference (paper, eq. 19-21): A_k = I + T A(t0 + k T),
 * B_k = T B(t0 + k T), with A, B the analytic Jacobians of the model at the reference.
 */
#ifndef PENDULUM_LTV_H
#define PENDULUM_LTV_H

#include "pendulum/model.h"
#include "pendulum/reference.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * Fills @p A (16 N doubles, row-major 4x4 each) and @p B (4 N doubles) along @p r from time
 * @p t0 with step @p T. Does not allocate.
 */
void ltv_build(const struct model_params *p, const struct ref_trajectory *r, double t0, double T,
               int N, double *A, double *B);

#ifdef __cplusplus
}
#endif

#endif
