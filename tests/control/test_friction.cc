// Cart Coulomb friction: the smoothed friction term's Jacobian against central differences
// where it is smooth, and the controller's linearisation, which a [model] friction setting must
// leave bounded (the friction is cancelled by a feedforward, not fed back through the gains).
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "pendulum/controller.h"
#include "pendulum/model.h"

namespace {

model_params friction_model(double fc)
{
    model_params p;
    model_params_default(&p);
    p.fc = fc;
    p.fc_vel = 0.01;
    return p;
}

}  // namespace

TEST(Friction, JacobianMatchesCentralDifferencesWhereSmooth)
{
    const model_params p = friction_model(3.0);
    // Cart speeds from 0 (the tanh's steepest point) to well past fc_vel; the step of the
    // differences (1e-7 m/s) is far below fc_vel, so the tanh is smooth on its scale.
    for (double v : {0.0, 0.004, -0.02, 0.3, -1.2}) {
        const double x[4] = {0.1, 0.3, v, -0.7};
        double A[16], B[4];
        model_jacobians(&p, x, 2.0, A, B, nullptr);
        for (int j = 0; j < 4; j++) {
            const double h = 1e-7;
            double xp[4] = {x[0], x[1], x[2], x[3]}, xm[4] = {x[0], x[1], x[2], x[3]};
            xp[j] += h;
            xm[j] -= h;
            double fp[4], fm[4];
            model_f(&p, xp, 2.0, fp);
            model_f(&p, xm, 2.0, fm);
            for (int i = 0; i < 4; i++) {
                const double num = (fp[i] - fm[i]) / (2.0 * h);
                EXPECT_NEAR(A[i * 4 + j], num, 1e-6 * (1.0 + std::fabs(num)))
                    << "v " << v << " A[" << i << "][" << j << "]";
            }
        }
    }
    // At rest the smoothed term reads as fc / fc_vel of damping: the reason the controller
    // must not linearise through it.
    const double x0[4] = {0.0, 0.0, 0.0, 0.0};
    double A0[16], Af[16];
    const model_params p0 = friction_model(0.0);
    model_jacobians(&p0, x0, 0.0, A0, nullptr, nullptr);
    model_jacobians(&p, x0, 0.0, Af, nullptr, nullptr);
    EXPECT_GT(std::fabs(Af[2 * 4 + 2]), 10.0 * std::fabs(A0[2 * 4 + 2]));
}

namespace {

// The balance gain of a controller made with the given model, case @p mc, at the upright.
std::vector<double> balance_gain(const model_params &p, mpc_case mc, double v, double *u)
{
    ctl_config c;
    ctl_config_default(&c);
    c.mpc_case = mc;
    std::vector<unsigned char> mem(ctl_memsize(&c));
    ctl *k = nullptr;
    EXPECT_EQ(ctl_create(&c, &p, mem.data(), &k), nullptr);
    const double x[4] = {0.0, 0.0, v, 0.0};
    ctl_start_balance(k, x, 0.0);
    ctl_output out;
    EXPECT_EQ(ctl_step(k, 0.0, x, &out), MPC_OK);
    *u = out.u;
    return std::vector<double>(out.khat, out.khat + out.n_gain);
}

}  // namespace

TEST(Friction, ModelFrictionLeavesTheGainsBounded)
{
    for (mpc_case mc : {MPC_CASE_TERMINAL_WEIGHTED, MPC_CASE_INTEGRATOR}) {
        double u0, u3;
        const std::vector<double> k0 = balance_gain(friction_model(0.0), mc, 0.0, &u0);
        const std::vector<double> k3 = balance_gain(friction_model(3.0), mc, 0.0, &u3);
        ASSERT_EQ(k0.size(), k3.size());
        // Before: fc = 3 N changed the gains several-fold (the force saturated, the cart hit
        // the end). Now the friction setting leaves the linearisation as it is.
        for (size_t i = 0; i < k0.size(); i++) {
            EXPECT_NEAR(k3[i], k0[i], 1e-9 * (1.0 + std::fabs(k0[i]))) << "case " << mc << " i "
                                                                         << i;
        }
        EXPECT_DOUBLE_EQ(u3, u0);
    }
}

TEST(Friction, FeedforwardIsBoundedByTheFriction)
{
    // Moving right at 0.2 m/s on the balance reference: the friction feedforward is +fc (to
    // within the smoothing), never more, so the force differs from the frictionless one by fc.
    double u0, u3;
    balance_gain(friction_model(0.0), MPC_CASE_TERMINAL_WEIGHTED, 0.2, &u0);
    balance_gain(friction_model(3.0), MPC_CASE_TERMINAL_WEIGHTED, 0.2, &u3);
    EXPECT_NEAR(u3 - u0, 3.0, 1e-6);
    // and at rest it is at most fc in the direction the feedback pushes.
    double v0, v3;
    balance_gain(friction_model(0.0), MPC_CASE_TERMINAL_WEIGHTED, 1e-4, &v0);
    balance_gain(friction_model(3.0), MPC_CASE_TERMINAL_WEIGHTED, 1e-4, &v3);
    EXPECT_LE(std::fabs(v3 - v0), 3.0 + 1e-12);
    EXPECT_GT((v3 - v0) * v0, 0.0);
}
