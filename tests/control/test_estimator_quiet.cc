// The estimator's tuning for a quiet force: little rate noise from the encoder quantisation,
// and still a fast answer to what the model did not see (a kick on the rod, an unknown force
// on the cart), through the force noise along B and the innovation-scaled process noise.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>

#include "pendulum/estimator.h"
#include "pendulum/model.h"
#include "pendulum/q8.h"

namespace {

constexpr double kCart = 22.75e-6;
constexpr double kRod = 2.0 * M_PI / 4096.0;

// Floor quantisation with the zero in the middle of a count, as the Q8 card gives it.
double quantise(double v, double count, double zero)
{
    return zero + count * std::floor((v - zero) / count + 0.5);
}

struct Figures {
    double rate_rms;       // rod-rate error, rad/s, over the window
    double cart_rate_rms;  // cart-velocity error, m/s
};

// The hanging rod swinging 0.05 rad with the plant pushed by @p force_extra (unknown to the
// filter) from 1 s on, and a rod kick of @p kick rad/s at 2 s; errors over [t0, t1).
Figures run(double force_extra, double kick, double t0, double t1)
{
    model_params p;
    model_params_default(&p);
    est_config c;
    q8_config q8;
    q8_config_default(&q8);
    est_config_default(&c, &q8);
    est e;
    EXPECT_EQ(est_init(&e, &c, &p), nullptr);
    double x[4] = {0.0, M_PI + 0.05, 0.0, 0.0};
    est_reset(&e, x);
    double sr = 0.0, sc = 0.0;
    int n = 0;
    for (int k = 0; k < 800; k++) {
        const double t = k * c.Tc;
        const double u = 1.0 * std::sin(2.0 * M_PI * 0.3 * t);
        double xh[4];
        est_update(&e, quantise(x[0], kCart, 0.0), quantise(x[1], kRod, M_PI), u, xh);
        if (t >= t0 && t < t1) {
            sr += (xh[3] - x[3]) * (xh[3] - x[3]);
            sc += (xh[2] - x[2]) * (xh[2] - x[2]);
            n++;
        }
        if (kick != 0.0 && std::fabs(t - 2.0) < 0.5 * c.Tc) {
            x[3] += kick;
        }
        const double f = u + (t >= 1.0 ? force_extra : 0.0);
        for (int i = 0; i < 5; i++) {
            model_rk4_step(&p, x, f, c.Tc / 5);
        }
    }
    return {std::sqrt(sr / n), std::sqrt(sc / n)};
}

}  // namespace

TEST(EstimatorQuiet, RateNoiseFromQuantisationIsSmall)
{
    const Figures f = run(0.0, 0.0, 0.5, 4.0);
    std::printf("quantisation only: rod rate error %.4f rad/s rms, cart %.5f m/s rms\n",
                f.rate_rms, f.cart_rate_rms);
    // A one-period difference of one count is 0.3 rad/s. Measured 0.0048 rad/s (the earlier
    // tuning, accelerations 0.5 and 2 without the force noise: 0.0095) and 0.0019 m/s.
    EXPECT_LT(f.rate_rms, 0.008);
    EXPECT_LT(f.cart_rate_rms, 0.004);
}

TEST(EstimatorQuiet, UnknownCartForceIsFollowed)
{
    // 3 N the filter does not know about from 1 s on (a friction, a push): after 0.5 s the
    // rates are back near their quantisation-only figures.
    const Figures f = run(3.0, 0.0, 1.5, 4.0);
    std::printf("unknown 3 N: rod rate error %.4f rad/s rms, cart %.5f m/s rms\n", f.rate_rms,
                f.cart_rate_rms);
    // Measured 0.0070 rad/s and 0.0023 m/s (independent accelerations alone: 0.028 rad/s).
    EXPECT_LT(f.rate_rms, 0.015);
    EXPECT_LT(f.cart_rate_rms, 0.005);
}

TEST(EstimatorQuiet, KickIsCaughtQuickly)
{
    // A 4 rad/s kick on the rod at 2 s: the innovation-scaled process noise catches it up
    // within 0.1 s. Measured 0.0046 rad/s rms after it; without the scaling 0.031.
    const Figures f = run(0.0, 4.0, 2.1, 4.0);
    std::printf("kick 4 rad/s: rod rate error after 0.1 s %.4f rad/s rms\n", f.rate_rms);
    EXPECT_LT(f.rate_rms, 0.012);
}

TEST(EstimatorQuiet, LearnsANoisyEncoder)
{
    // 6 mrad of white noise on the rod encoder (four counts), not configured: the filter learns
    // the variance from the second differences within a few seconds, and keeps the
    // quantisation's for the cart, which has none.
    model_params p;
    model_params_default(&p);
    est_config c;
    q8_config q8;
    q8_config_default(&q8);
    est_config_default(&c, &q8);
    est e;
    ASSERT_EQ(est_init(&e, &c, &p), nullptr);
    double x[4] = {0.0, M_PI + 0.05, 0.0, 0.0};
    est_reset(&e, x);
    uint64_t s = 12345;
    auto normal = [&s]() {
        // Box-Muller on a 64-bit LCG: enough for a noise figure, and the same on every run.
        auto uni = [&s]() {
            s = s * 6364136223846793005ULL + 1442695040888963407ULL;
            return ((s >> 11) + 0.5) / 9007199254740992.0;
        };
        return std::sqrt(-2.0 * std::log(uni())) * std::cos(2.0 * M_PI * uni());
    };
    for (int k = 0; k < 1600; k++) {
        double xh[4];
        est_update(&e, quantise(x[0], kCart, 0.0), quantise(x[1] + 0.006 * normal(), kRod, M_PI),
                   0.0, xh);
        for (int i = 0; i < 5; i++) {
            model_rk4_step(&p, x, 0.0, c.Tc / 5);
        }
    }
    const double rod = std::sqrt(e.noise_var[1]);
    const double cart = std::sqrt(e.noise_var[0]);
    std::printf("learned noise: rod %.5f rad (true 0.006 and a count / sqrt(12)), cart %.3g m\n",
                rod, cart);
    // The 3-sigma clip takes a few per cent off a Gaussian's spread.
    EXPECT_NEAR(rod, 0.006, 0.0009);
    EXPECT_NEAR(cart, c.meas_std_q1, 0.2 * c.meas_std_q1);
}
