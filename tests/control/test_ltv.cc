// The LTV model along the reference: A_k = I + T A(t0 + kT), B_k = T B(t0 + kT) (eq. 21).
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "pendulum/ltv.h"
#include "pendulum/reference.h"

TEST(Ltv, MatchesEulerOfJacobiansAlongReference)
{
    model_params p;
    model_params_default(&p);
    ref_config c;
    ref_config_default(&c);
    const int cap = 4000;
    std::vector<unsigned char> mem(ref_memsize(cap));
    ref_trajectory r;
    ref_init(&r, cap, mem.data());
    const double x0[4] = {0.0, M_PI, 0.0, 0.0};
    ASSERT_EQ(ref_generate(&c, &p, x0, &r), REF_OK);

    const int N = 30;
    const double T = 0.04;
    std::vector<double> A(16 * N), B(4 * N);
    for (double t0 : {0.0, 0.0125, 1.0, 2.345, r.t_end - 0.5, r.t_end + 1.0}) {
        ltv_build(&p, &r, t0, T, N, A.data(), B.data());
        for (int k = 0; k < N; k++) {
            double x[4], u, Ac[16], Bc[4];
            ref_at(&r, t0 + k * T, x, &u);
            model_jacobians(&p, x, u, Ac, Bc, nullptr);
            for (int i = 0; i < 4; i++) {
                for (int j = 0; j < 4; j++) {
                    EXPECT_DOUBLE_EQ(A[16 * k + 4 * i + j], (i == j ? 1.0 : 0.0) + T * Ac[4 * i + j]);
                }
                EXPECT_DOUBLE_EQ(B[4 * k + i], T * Bc[i]);
            }
        }
    }
}

TEST(Ltv, UprightIsConstant)
{
    model_params p;
    model_params_default(&p);
    double buf[10];
    ref_trajectory r;
    ref_init(&r, 2, buf);
    ref_set_upright(&r, 0.0);
    const int N = 5;
    double A[16 * N], B[4 * N];
    ltv_build(&p, &r, 0.3, 0.05, N, A, B);
    for (int k = 1; k < N; k++) {
        for (int i = 0; i < 16; i++) {
            EXPECT_EQ(A[16 * k + i], A[i]);
        }
        for (int i = 0; i < 4; i++) {
            EXPECT_EQ(B[4 * k + i], B[i]);
        }
    }
    // Upright: the rod row has the unstable gravity term, the cart position integrates velocity.
    EXPECT_GT(A[4 * 3 + 1], 1.0 * 0.05);
    EXPECT_DOUBLE_EQ(A[4 * 0 + 2], 0.05);
    EXPECT_LT(B[3], 0.0);
}
