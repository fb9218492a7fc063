// The model: analytic Jacobians against central differences, energy conservation without
// friction, the force-for-acceleration inverse, angle wrapping.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "pendulum/model.h"

namespace {

// Central differences with a step scaled to each variable; the truncation error is O(h^2) and
// rounding O(eps/h), so h ~ 1e-5 leaves both near 1e-10 of the entries.
void numeric_jacobians(const model_params &p, const double x[4], double u, double A[16],
                       double B[4])
{
    for (int j = 0; j < 4; j++) {
        const double h = 1e-5 * (1.0 + std::fabs(x[j]));
        double xp[4], xm[4], fp[4], fm[4];
        for (int i = 0; i < 4; i++) {
            xp[i] = x[i];
            xm[i] = x[i];
        }
        xp[j] += h;
        xm[j] -= h;
        model_f(&p, xp, u, fp);
        model_f(&p, xm, u, fm);
        for (int i = 0; i < 4; i++) {
            A[i * 4 + j] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    const double h = 1e-5 * (1.0 + std::fabs(u));
    double fp[4], fm[4];
    model_f(&p, x, u + h, fp);
    model_f(&p, x, u - h, fm);
    for (int i = 0; i < 4; i++) {
        B[i] = (fp[i] - fm[i]) / (2.0 * h);
    }
}

void check_jacobians(const model_params &p, unsigned seed)
{
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> pos(-0.5, 0.5), ang(-7.0, 7.0), vel(-2.0, 2.0),
        rate(-10.0, 10.0), force(-40.0, 40.0);
    for (int n = 0; n < 500; n++) {
        const double x[4] = {pos(rng), ang(rng), vel(rng), rate(rng)};
        const double u = force(rng);
        double A[16], B[4], An[16], Bn[4], f[4], f2[4];
        model_jacobians(&p, x, u, A, B, f);
        model_f(&p, x, u, f2);
        numeric_jacobians(p, x, u, An, Bn);
        // Scale of a row: the largest entry, so a zero entry is judged against its row.
        for (int i = 0; i < 4; i++) {
            EXPECT_EQ(f[i], f2[i]);
            double scale = 1e-3;
            for (int j = 0; j < 4; j++) {
                scale = std::fmax(scale, std::fabs(An[i * 4 + j]));
            }
            for (int j = 0; j < 4; j++) {
                EXPECT_NEAR(A[i * 4 + j], An[i * 4 + j], 1e-6 * scale)
                    << "A(" << i << "," << j << ") at sample " << n;
            }
            EXPECT_NEAR(B[i], Bn[i], 1e-6 * std::fmax(1e-3, std::fabs(Bn[i])))
                << "B(" << i << ") at sample " << n;
        }
    }
}

}  // namespace

TEST(Model, JacobiansMatchCentralDifferences)
{
    model_params p;
    model_params_default(&p);
    check_jacobians(p, 1);
}

TEST(Model, JacobiansMatchCentralDifferencesWithCoulombFriction)
{
    model_params p;
    model_params_default(&p);
    p.fc = 2.0;
    p.fc_vel = 0.5;  // smooth enough that differences of 1e-5 resolve the tanh
    check_jacobians(p, 2);
}

// The per-period Euler form must stay the very Jacobians model_jacobians() gives, with and
// without the Coulomb term, on perturbed parameters too: bit for bit, as the LTV build uses it.
TEST(Model, EulerJacobiansAreIPlusTTimesTheJacobians)
{
    std::mt19937 rng(17);
    std::uniform_real_distribution<double> pos(-0.5, 0.5), ang(-7.0, 7.0), vel(-2.0, 2.0),
        rate(-10.0, 10.0), force(-40.0, 40.0), scale(0.5, 2.0);
    for (int n = 0; n < 400; n++) {
        model_params p;
        model_params_default(&p);
        p.m0 *= scale(rng);
        p.m1 *= scale(rng);
        p.ls *= scale(rng);
        p.theta *= scale(rng);
        p.fr *= scale(rng);
        p.c *= scale(rng);
        p.fc = n % 2 ? 2.0 * scale(rng) : 0.0;
        const double x[4] = {pos(rng), ang(rng), vel(rng), rate(rng)};
        const double u = force(rng);
        const double T = 0.01 + 0.04 * (scale(rng) - 0.5);
        double A[16], B[4], Ad[16], Bd[4];
        model_jacobians(&p, x, u, A, B, nullptr);
        model_jacobians_euler(&p, x, u, T, Ad, Bd);
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) {
                EXPECT_EQ(Ad[4 * i + j], (i == j ? 1.0 : 0.0) + T * A[4 * i + j])
                    << "A(" << i << "," << j << ") at sample " << n;
            }
            EXPECT_EQ(Bd[i], T * B[i]) << "B(" << i << ") at sample " << n;
        }
    }
}

// The stages side by side (ltv_build's form): each stage of a batch bit for bit what one call
// for that stage alone gives, for batches that fill the vector lanes, leave some over, or span
// several blocks of them, with and without the Coulomb term.
TEST(Model, EulerJacobiansOfABatchAreThoseOfEachStage)
{
    std::mt19937 rng(23);
    std::uniform_real_distribution<double> pos(-0.5, 0.5), ang(-7.0, 7.0), vel(-2.0, 2.0),
        rate(-10.0, 10.0), force(-40.0, 40.0);
    for (int n : {1, 5, 8, 9, 16, 30, 31}) {
        for (double fc : {0.0, 1.5}) {
            model_params p;
            model_params_default(&p);
            p.fc = fc;
            std::vector<double> x(4 * n), u(n), Ad(16 * n, -1.0), Bd(4 * n, -1.0);
            for (int k = 0; k < n; k++) {
                x[4 * k] = pos(rng);
                x[4 * k + 1] = ang(rng);
                x[4 * k + 2] = vel(rng);
                x[4 * k + 3] = rate(rng);
                u[k] = force(rng);
            }
            model_jacobians_euler_n(&p, n, x.data(), u.data(), 0.04, Ad.data(), Bd.data());
            for (int k = 0; k < n; k++) {
                double A1[16], B1[4];
                model_jacobians_euler(&p, &x[4 * k], u[k], 0.04, A1, B1);
                for (int i = 0; i < 16; i++) {
                    EXPECT_EQ(Ad[16 * k + i], A1[i]) << "n " << n << " stage " << k << " A[" << i << "]";
                }
                for (int i = 0; i < 4; i++) {
                    EXPECT_EQ(Bd[4 * k + i], B1[i]) << "n " << n << " stage " << k << " B[" << i << "]";
                }
            }
        }
    }
}

TEST(Model, UprightIsAnEquilibrium)
{
    model_params p;
    model_params_default(&p);
    const double x[4] = {0.3, 2.0 * M_PI, 0.0, 0.0};
    double f[4];
    model_f(&p, x, 0.0, f);
    for (double v : f) {
        EXPECT_NEAR(v, 0.0, 1e-12);
    }
}

TEST(Model, EnergyConservedWithoutFriction)
{
    model_params p;
    model_params_default(&p);
    p.fr = 0.0;
    p.c = 0.0;
    p.fc = 0.0;
    double x[4] = {0.0, 2.0, 0.0, 0.0};
    // Without friction and force the rod energy alone is not conserved (the cart moves), but
    // the total is: E_rod + 1/2 M q1d^2 + m1 ls cos q2 q1d q2d.
    auto total = [&](const double *s) {
        const double M = p.m0 + p.m1;
        return model_energy(&p, s) + 0.5 * M * s[2] * s[2] +
               p.m1 * p.ls * std::cos(s[1]) * s[2] * s[3];
    };
    const double E0 = total(x);
    double worst = 0.0;
    for (int k = 0; k < 10000; k++) {
        model_rk4_step(&p, x, 0.0, 1e-3);
        worst = std::fmax(worst, std::fabs(total(x) - E0));
    }
    EXPECT_LT(worst, 1e-8 * std::fabs(E0) + 1e-10);
    // And with the cart held still (infinite mass) the rod energy is conserved on its own.
    model_params q = p;
    q.m0 = 1e12;
    double y[4] = {0.0, 3.0, 0.0, 0.0};
    const double Er = model_energy(&q, y);
    for (int k = 0; k < 10000; k++) {
        model_rk4_step(&q, y, 0.0, 1e-3);
    }
    EXPECT_NEAR(model_energy(&q, y), Er, 1e-8);
}

TEST(Model, EnergyValues)
{
    model_params p;
    model_params_default(&p);
    const double up[4] = {0, 0, 0, 0}, down[4] = {0, M_PI, 0, 0};
    EXPECT_DOUBLE_EQ(model_energy(&p, up), 0.0);
    EXPECT_NEAR(model_energy(&p, down), -2.0 * p.m1 * p.g * p.ls, 1e-12);
}

TEST(Model, ForceForAccelGivesThatAccel)
{
    model_params p;
    model_params_default(&p);
    p.fc = 1.5;
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> d(-3.0, 3.0);
    for (int n = 0; n < 200; n++) {
        const double x[4] = {0.1 * d(rng), d(rng), d(rng), 3.0 * d(rng)};
        const double a = 2.0 * d(rng);
        const double F = model_force_for_accel(&p, x, a);
        double f[4];
        model_f(&p, x, F, f);
        EXPECT_NEAR(f[2], a, 1e-10 * (1.0 + std::fabs(a)));
    }
}

TEST(Model, WrapAngle)
{
    EXPECT_DOUBLE_EQ(model_wrap_angle(M_PI), M_PI);
    EXPECT_DOUBLE_EQ(model_wrap_angle(-M_PI), M_PI);
    EXPECT_NEAR(model_wrap_angle(3.0 * M_PI / 2.0), -M_PI / 2.0, 1e-15);
    EXPECT_NEAR(model_wrap_angle(2.0 * M_PI + 0.1), 0.1, 1e-15);
    EXPECT_NEAR(model_wrap_angle(-4.0 * M_PI - 0.1), -0.1, 1e-14);
    EXPECT_DOUBLE_EQ(model_wrap_angle(0.0), 0.0);
}

TEST(Model, ParamsCheck)
{
    model_params p;
    model_params_default(&p);
    EXPECT_EQ(model_params_check(&p), nullptr);
    p.m1 = -1.0;
    EXPECT_NE(model_params_check(&p), nullptr);
}

// Values worked out from Table 2 and eq. 30 outside the library (the mass matrix
// H = [m0 + m1, m1 ls cos q2; m1 ls cos q2, theta + m1 ls^2] solved against the right-hand side
// [F + m1 ls sin q2 q2d^2 - fr q1d; m1 ls g sin q2 - c q2d]): the energy and Jacobian checks above
// agree with whatever the model computes, these only with the paper.
TEST(Model, PivotInertiaIsTable2)
{
    model_params p;
    model_params_default(&p);
    // 0.0111 + 0.36 * 0.451^2 = 0.0111 + 0.07322436; Table 2 prints 0.08433 (four digits,
    // rounded up). Without the m1 ls^2 term it would be 0.0111, with m1 ls instead 0.1735.
    EXPECT_NEAR(model_pivot_inertia(&p), 0.08432436, 1e-15);
    EXPECT_NEAR(model_pivot_inertia(&p), 0.08433, 1e-5);
}

TEST(Model, AccelerationsAreTable2ByHand)
{
    model_params p;
    model_params_default(&p);
    struct Case {
        double x[4], u, q1dd, q2dd;
    };
    const Case cases[] = {
        // Upright at rest, 1 N: q1dd = J / det, q2dd = -m1 ls / det, det = M J - (m1 ls)^2.
        {{0.0, 0.0, 0.0, 0.0}, 1.0, 0.247072900082697, -0.475719662235524},
        {{0.1, 0.3, -0.2, 1.5}, -5.0, -0.921258608094437, 7.25069553454257},
        {{0.0, M_PI / 2.0, 0.5, -3.0}, 10.0, 1.48193577981651, 18.9399789100089},
        {{0.0, 2.5, 1.0, 4.0}, 20.0, 3.12935837433072, 16.0625543649771},
    };
    for (const Case &c : cases) {
        double f[4];
        model_f(&p, c.x, c.u, f);
        EXPECT_DOUBLE_EQ(f[0], c.x[2]);
        EXPECT_DOUBLE_EQ(f[1], c.x[3]);
        EXPECT_NEAR(f[2], c.q1dd, 1e-12 * (1.0 + std::fabs(c.q1dd)));
        EXPECT_NEAR(f[3], c.q2dd, 1e-12 * (1.0 + std::fabs(c.q2dd)));
    }
}
