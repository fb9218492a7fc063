// The simulator's judge (plant_sim/judge.h): the run's figures from the true state, as a
// recorder of PENDULUM_TRUTH computes them (tools/lib/pendulum_hil.py, figures()).
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

extern "C" {
#include "judge.h"
}

namespace {

const judge_config kConfig = {5.0, 0.1, 0.2};

struct Sample {
    double t, q1, q2, force;
    int stop;
};

judge_figures judge_all(const std::vector<Sample> &v, double interval, judge_config c = kConfig)
{
    judge j;
    EXPECT_EQ(judge_init(&j, &c, interval), 0);
    for (const Sample &s : v) {
        const double x[4] = {s.q1, s.q2, 0.0, 0.0};
        judge_add(&j, s.t, x, s.force, s.stop);
    }
    judge_figures f;
    judge_report(&j, &f);
    judge_finalise(&j);
    return f;
}

TEST(Judge, WrapsAsNumpyDoes)
{
    // (a + pi) % (2 pi) - pi, numpy's floor remainder: into [-pi, pi).
    EXPECT_EQ(judge_wrap(0.0), 0.0);
    EXPECT_DOUBLE_EQ(judge_wrap(M_PI), -M_PI);
    EXPECT_DOUBLE_EQ(judge_wrap(-M_PI), -M_PI);
    EXPECT_NEAR(judge_wrap(2.0 * M_PI + 0.25), 0.25, 1e-12);
    EXPECT_NEAR(judge_wrap(-2.0 * M_PI - 0.25), -0.25, 1e-12);
    EXPECT_NEAR(judge_wrap(7.0 * M_PI - 0.1), M_PI - 0.1, 1e-12);
    EXPECT_NEAR(judge_wrap(-3.0), -3.0, 1e-15);
    EXPECT_NEAR(judge_wrap(3.5), 3.5 - 2.0 * M_PI, 1e-15);
}

TEST(Judge, SwingUpTimeIsTheFirstTimeUpAndUpTimeTheStayToTheEnd)
{
    // Hanging, up at 2 s (briefly: a swing over the top), down, up again from 4 s to the end.
    std::vector<Sample> v;
    for (int k = 0; k <= 2000; k++) {
        const double t = 0.005 * k;
        double q2 = M_PI;
        if ((t >= 2.0 && t < 2.1) || t >= 4.0) {
            q2 = 0.05;
        }
        v.push_back({t, 0.0, q2, 1.0, 0});
    }
    const judge_figures f = judge_all(v, 0.005);
    EXPECT_EQ(f.samples, 2001);
    EXPECT_DOUBLE_EQ(f.t_end, 10.0);
    EXPECT_NEAR(f.swingup_time, 2.0, 1e-9);
    EXPECT_NEAR(f.up_time, 4.0, 1e-9);
    EXPECT_TRUE(f.upright_at_end);
    EXPECT_NEAR(f.max_angle_last, 0.05, 1e-15);

    // Down again at the very end: up, but not to stay.
    v.back().q2 = 1.0;
    const judge_figures g = judge_all(v, 0.005);
    EXPECT_NEAR(g.swingup_time, 2.0, 1e-9);
    EXPECT_TRUE(std::isnan(g.up_time));
    EXPECT_FALSE(g.upright_at_end);
    EXPECT_DOUBLE_EQ(g.max_angle_last, 1.0);
}

TEST(Judge, TheLastSecondsAreEverySampleWithinLastOfTheEnd)
{
    // 20 s at 1 kHz, far more than the window holds: the figures are over t >= 15 s only,
    // computed here as a recorder would.
    std::vector<Sample> v;
    for (int k = 0; k <= 20000; k++) {
        const double t = 0.001 * k;
        v.push_back({t, 0.01 * std::sin(t), 0.02 * std::cos(3.0 * t), 5.0 * std::sin(7.0 * t), 0});
    }
    const judge_figures f = judge_all(v, 0.001);
    double sa = 0, sc = 0, sf = 0, ma = 0, mc = 0, mf = 0;
    int n = 0;
    for (const Sample &s : v) {
        mc = std::fmax(mc, std::fabs(s.q1));
        mf = std::fmax(mf, std::fabs(s.force));
        if (s.t >= v.back().t - 5.0) {
            sa += s.q2 * s.q2;
            sc += s.q1 * s.q1;
            sf += s.force * s.force;
            ma = std::fmax(ma, std::fabs(s.q2));
            n++;
        }
    }
    // Summed newest first, and the angle wrapped (a + pi - pi moves its last bits): equal to
    // far below any figure's meaning.
    EXPECT_EQ(n, 5001);
    EXPECT_NEAR(f.rms_angle_last, std::sqrt(sa / n), 1e-14);
    EXPECT_NEAR(f.rms_cart_last, std::sqrt(sc / n), 1e-14);
    EXPECT_NEAR(f.rms_force_last, std::sqrt(sf / n), 1e-12);
    EXPECT_NEAR(f.max_angle_last, ma, 1e-14);
    EXPECT_DOUBLE_EQ(f.max_abs_cart, mc);
    EXPECT_DOUBLE_EQ(f.max_abs_force, mf);
    EXPECT_NEAR(f.swingup_time, 0.0, 1e-15);
}

TEST(Judge, CountsEndStopSamplesAndReportsNothingOfNoSamples)
{
    std::vector<Sample> v;
    for (int k = 0; k < 100; k++) {
        v.push_back({0.005 * k, 0.55, M_PI, 0.0, k >= 90});
    }
    const judge_figures f = judge_all(v, 0.005);
    EXPECT_EQ(f.endstop_samples, 10);
    EXPECT_DOUBLE_EQ(f.max_abs_cart, 0.55);
    EXPECT_TRUE(std::isnan(f.swingup_time));

    const judge_figures none = judge_all({}, 0.005);
    EXPECT_EQ(none.samples, 0);
    EXPECT_TRUE(std::isnan(none.rms_angle_last) && std::isnan(none.t_end));
    EXPECT_FALSE(none.upright_at_end);
}

TEST(Judge, TheWindowHoldsJudgeLastAtTheTruthInterval)
{
    EXPECT_EQ(judge_window(&kConfig, 0.005), 1002u);
    EXPECT_EQ(judge_window(&kConfig, 0.001), 5002u);
}

} // namespace
