// The plant simulator's library: physics, end stops, the Q8 emulation and the scenarios,
// called directly (no LCM, no clock).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

extern "C" {
#include "plant.h"
}

namespace {

class Plant : public ::testing::Test {
protected:
    void SetUp() override
    {
        ASSERT_EQ(sim_config_init(&c, &s, &e), 0) << e.msg;
    }
    void start()
    {
        ASSERT_EQ(sim_config_check(&c, &s, &e), 0) << e.where << ": " << e.msg;
        plant_init(&pl, &s);
    }
    void run(double seconds)
    {
        const long n = std::lround(seconds / s.step);
        for (long i = 0; i < n; i++) {
            plant_step(&pl);
        }
    }
    cfg c;
    sim_config s;
    cfg_error e;
    plant pl;
};

TEST_F(Plant, DefaultsAreThePaperAndTheRig)
{
    start();
    EXPECT_EQ(s.plant.m0, 4.0);
    EXPECT_EQ(s.plant.m1, 0.36);
    EXPECT_EQ(s.step, 0.001);
    EXPECT_EQ(s.control_period, 0.005);
    EXPECT_EQ(s.x0[1], M_PI);
    EXPECT_EQ(s.q8.counter_bits, 24);
    EXPECT_DOUBLE_EQ(pl.stop, 0.55);
}

TEST_F(Plant, HangingAtRestStaysAtRest)
{
    start();
    plant_reading r;
    for (int i = 0; i < 10000; i++) {
        plant_step(&pl);
        plant_read(&pl, &r);
        ASSERT_EQ(r.enc[0], 0);
        ASSERT_EQ(r.enc[1], 0);
    }
    EXPECT_NEAR(pl.t, 10.0, 1e-12);
    EXPECT_NEAR(pl.x[0], 0.0, 1e-12);
    EXPECT_NEAR(pl.x[1], M_PI, 1e-12);
    EXPECT_NEAR(pl.x[2], 0.0, 1e-12);
    EXPECT_NEAR(pl.x[3], 0.0, 1e-12);
    EXPECT_EQ(plant_flags(&pl), 0);
}

TEST_F(Plant, EnergyIsConservedWithoutFriction)
{
    s.plant.fr = 0.0;
    s.plant.c = 0.0;
    s.plant.fc = 0.0;
    // Released from horizontal, and a second run spinning over the top.
    for (double q2dot : {0.0, 9.0}) {
        s.x0[1] = M_PI / 2;
        s.x0[3] = q2dot;
        start();
        const double e0 = plant_total_energy(&pl.p, pl.x);
        double worst = 0.0;
        for (int i = 0; i < 10000; i++) {
            plant_step(&pl);
            worst = std::fmax(worst, std::fabs(plant_total_energy(&pl.p, pl.x) - e0));
        }
        ASSERT_EQ(pl.count.endstop_hits, 0);
        // RK4 at 1 kHz: the drift over 10 s stays near 1e-9 of the energy scale m1 g ls.
        const double scale = s.plant.m1 * s.plant.g * s.plant.ls;
        EXPECT_LT(worst / scale, 1e-8) << "q2dot0 " << q2dot;
        std::printf("energy drift over 10 s (q2dot0 = %g): %.3g J, %.3g relative\n", q2dot, worst,
                    worst / scale);
    }
}

TEST_F(Plant, KnownForceProfileMatchesTheLibraryModel)
{
    s.x0[1] = M_PI - 0.3;
    start();
    model_params p = s.plant;
    double x[4] = {s.x0[0], s.x0[1], s.x0[2], s.x0[3]};
    double raw[4] = {s.x0[0], s.x0[1], s.x0[2], s.x0[3]};
    for (int i = 0; i < 5000; i++) {
        const double t = i * s.step;
        const double f = 12.0 * std::sin(2.0 * M_PI * 0.7 * t) + 3.0 * std::cos(5.0 * t);
        plant_command(&pl, f, 1);
        // The same force as the card makes it: through the DAC and the amplifier.
        const double fq = q8_force_path(&s.q8, f, nullptr, nullptr);
        ASSERT_EQ(pl.force, fq);
        model_rk4_step(&p, x, fq, s.step);
        model_rk4_step(&p, raw, f, s.step);
        plant_step(&pl);
        for (int k = 0; k < 4; k++) {
            ASSERT_EQ(pl.x[k], x[k]) << "step " << i << " state " << k;
        }
    }
    ASSERT_EQ(pl.count.endstop_hits, 0);
    // The DAC's 1.5 mN steps barely move the trajectory.
    EXPECT_NEAR(pl.x[0], raw[0], 1e-4);
    EXPECT_NEAR(pl.x[1], raw[1], 1e-4);
}

TEST_F(Plant, EndStopsHold)
{
    start();
    plant_command(&pl, 40.0, 1);
    double max_q1 = 0.0;
    for (int i = 0; i < 3000; i++) {
        plant_step(&pl);
        max_q1 = std::fmax(max_q1, pl.x[0]);
    }
    EXPECT_EQ(max_q1, 0.55);
    EXPECT_EQ(pl.x[0], 0.55);
    EXPECT_EQ(pl.x[2], 0.0);
    EXPECT_EQ(pl.contact, 1);
    EXPECT_EQ(pl.count.endstop_hits, 1);
    EXPECT_TRUE(plant_flags(&pl) & PLANT_FLAG_ENDSTOP_RIGHT);
    // The rod still swings while the cart is pinned.
    EXPECT_GT(std::fabs(pl.x[3]) + std::fabs(model_wrap_angle(pl.x[1] - M_PI)), 1e-3);
    // Pulling away releases it, and the left stop holds as well.
    plant_command(&pl, -40.0, 1);
    double min_q1 = 1.0;
    for (int i = 0; i < 4000; i++) {
        plant_step(&pl);
        min_q1 = std::fmin(min_q1, pl.x[0]);
    }
    EXPECT_EQ(min_q1, -0.55);
    EXPECT_EQ(pl.contact, -1);
    EXPECT_TRUE(plant_flags(&pl) & PLANT_FLAG_ENDSTOP_LEFT);
    for (int k = 0; k < 4; k++) {
        EXPECT_TRUE(std::isfinite(pl.x[k]));
    }
}

TEST_F(Plant, AStopHandsTheCartMomentumToTheRod)
{
    // Hanging rod, cart coasting into the right stop at 1 m/s, no friction to confuse it.
    s.plant.fr = 0.0;
    s.plant.c = 0.0;
    s.x0[0] = 0.5495;
    s.x0[2] = 1.0;
    start();
    const double J = model_pivot_inertia(&pl.p);
    double before[4] = {0, 0, 0, 0};
    while (pl.contact == 0) {
        for (int k = 0; k < 4; k++) {
            before[k] = pl.x[k];
        }
        plant_step(&pl);
        ASSERT_LT(pl.t, 0.01);
    }
    // p2 = m1 ls cos(q2) q1dot + J q2dot is kept through the impulse on the cart.
    const double p2 = pl.p.m1 * pl.p.ls * std::cos(before[1]) * before[2] + J * before[3];
    EXPECT_NEAR(J * pl.x[3], p2, 0.01 * std::fabs(p2));
    EXPECT_LT(pl.x[3], -1.0);  // hanging: the rod swings on to the right, q2 decreasing
    EXPECT_EQ(pl.x[2], 0.0);
    EXPECT_EQ(pl.x[0], 0.55);
    // The swing comes back and pulls the cart off the stop.
    run(1.0);
    EXPECT_EQ(pl.contact, 0);
}

TEST_F(Plant, EncoderZerosAreWhereThePlantStartsAndCountersWrap)
{
    s.x0[0] = 0.2;
    start();
    plant_reading r;
    plant_read(&pl, &r);
    EXPECT_EQ(r.enc[0], 0);
    EXPECT_EQ(r.enc[1], 0);
    const double res = s.q8.cart_m_per_count;
    pl.x[0] = 0.2 + 100.2 * res;
    pl.x[1] = M_PI + 2.0 * M_PI / 4096 * 10.2;
    plant_read(&pl, &r);
    EXPECT_EQ(r.enc[0], 100);
    EXPECT_EQ(r.enc[1], 10);
    pl.x[0] = 0.2 - 100.2 * res;
    pl.x[1] = M_PI - 2.0 * M_PI / 4096 * 10.2;
    plant_read(&pl, &r);
    EXPECT_EQ(r.enc[0], (1 << 24) - 100);
    EXPECT_EQ(r.enc[1], (1 << 24) - 10);
    // Thousands of turns of the rod wrap the 24-bit counter; the controller unwraps them.
    q8_unwrap u;
    q8_unwrap_reset(&u);
    for (int turn = 0; turn <= 5000; turn += 1) {
        pl.x[1] = M_PI + turn * 2.0 * M_PI + 0.3;
        plant_read(&pl, &r);
        ASSERT_GE(r.enc[1], 0);
        ASSERT_LT(r.enc[1], 1 << 24);
        const int64_t n = q8_unwrap_step(&u, 24, r.enc[1]);
        ASSERT_NEAR(q8_pend_angle(&s.q8, n), pl.x[1], 2.0 * M_PI / 4096);
    }
}

TEST_F(Plant, APendulumStartedAwayFromHangingCountsFromHanging)
{
    s.x0[1] = 0.1;  // near upright, as a balance test starts
    start();
    plant_reading r;
    plant_read(&pl, &r);
    q8_unwrap u;
    q8_unwrap_reset(&u);
    const double q2 = q8_pend_angle(&s.q8, q8_unwrap_step(&u, 24, r.enc[1]));
    EXPECT_NEAR(model_wrap_angle(q2 - 0.1), 0.0, 2.0 * M_PI / 4096);
    s.x0[1] = -7.0;
    start();
    EXPECT_NEAR(pl.zero[1], -3.0 * M_PI, 1e-12);
    // Powered on where it starts: counts 0 there, and the controller's pi + counts is off.
    s.x0[1] = 0.1;
    s.pend_zero = SIM_PEND_ZERO_START;
    start();
    plant_read(&pl, &r);
    EXPECT_EQ(r.enc[1], 0);
}

TEST_F(Plant, TheCardQuantisesAndClipsTheForce)
{
    start();
    EXPECT_EQ(plant_command(&pl, 10.0, 1), 0);
    EXPECT_NEAR(pl.force, 10.0, 0.002);
    EXPECT_EQ(plant_command(&pl, 1e9, 1), 1);
    EXPECT_EQ(pl.force, 45.0);
    EXPECT_EQ(pl.dac_saturated, 1);
    plant_reading r;
    plant_read(&pl, &r);
    EXPECT_EQ(r.flags, PLANT_Q8_DAC_SATURATED);
    EXPECT_EQ(plant_command(&pl, -47.0, 1), 1);
    EXPECT_EQ(pl.force, -45.0);
    EXPECT_EQ(plant_command(&pl, 30.0, 0), 0);  // disabled drive: zero whatever is asked
    EXPECT_EQ(pl.force, 0.0);
    EXPECT_EQ(pl.count.amp_saturated, 2);
}

TEST_F(Plant, CoulombFrictionSticksAndSlips)
{
    s.plant.fc = 3.0;
    start();
    plant_command(&pl, 2.5, 1);  // below the friction force: the cart does not move at all
    run(2.0);
    EXPECT_EQ(pl.x[0], 0.0);
    EXPECT_EQ(pl.sticking, 1);
    plant_command(&pl, 6.0, 1);  // above it: slides against viscous plus Coulomb friction
    run(2.0);
    EXPECT_EQ(pl.sticking, 0);
    // Terminal velocity (6 - 3) / fr, give or take the rod's swing.
    EXPECT_NEAR(pl.x[2], 0.3, 0.05);
    plant_command(&pl, 0.0, 1);  // let go: friction brings it to rest, and it stays
    run(1.0);
    EXPECT_EQ(pl.x[2], 0.0);
    const double rest = pl.x[0];
    run(1.0);
    EXPECT_EQ(pl.x[0], rest);

    // The smoothed model of the controller creeps instead.
    s.coulomb = SIM_COULOMB_SMOOTH;
    start();
    plant_command(&pl, 2.5, 1);
    run(2.0);
    EXPECT_GT(pl.x[0], 0.005);
    EXPECT_LT(pl.x[0], 0.1);
}

TEST_F(Plant, NoiseChangesTheCountsReproducibly)
{
    s.noise_cart = 5 * s.q8.cart_m_per_count;
    s.noise_pend = 3 * 2 * M_PI / 4096;
    start();
    std::vector<int32_t> a;
    plant_reading r;
    double sum2 = 0.0;
    for (int i = 0; i < 2000; i++) {
        plant_read(&pl, &r);
        a.push_back(r.enc[1]);
        q8_unwrap u;
        q8_unwrap_reset(&u);
        const double d = double(q8_unwrap_step(&u, 24, r.enc[0]));
        sum2 += d * d;
    }
    EXPECT_NEAR(std::sqrt(sum2 / 2000), 5.0, 0.5);
    plant_init(&pl, &s);
    for (int i = 0; i < 2000; i++) {
        plant_read(&pl, &r);
        ASSERT_EQ(r.enc[1], a[i]);
    }
    s.seed = 2;
    plant_init(&pl, &s);
    int same = 0;
    for (int i = 0; i < 2000; i++) {
        plant_read(&pl, &r);
        same += r.enc[1] == a[i];
    }
    EXPECT_LT(same, 1000);
}

TEST_F(Plant, StuckAndJumpingCounts)
{
    s.glitch_mode = SIM_GLITCH_STUCK;
    s.glitch_channel = SIM_CH_CART;
    s.glitch_start = 0.1;
    s.glitch_duration = 0.2;
    start();
    plant_command(&pl, 20.0, 1);
    plant_reading r;
    std::vector<int32_t> cart;
    for (int i = 0; i < 500; i++) {
        plant_read(&pl, &r);
        cart.push_back(r.enc[0]);
        if (i == 200) {
            EXPECT_TRUE(plant_flags(&pl) & PLANT_FLAG_FAULT);
        }
        plant_step(&pl);
    }
    for (int i = 101; i < 300; i++) {
        ASSERT_EQ(cart[i], cart[100]) << i;
    }
    EXPECT_GT(cart[300], cart[299]);  // moving again, at the true position
    EXPECT_EQ(plant_flags(&pl) & PLANT_FLAG_FAULT, 0);

    s.glitch_mode = SIM_GLITCH_JUMP;
    s.glitch_channel = SIM_CH_PEND;
    s.glitch_jump = 77;
    start();
    for (int i = 0; i < 500; i++) {
        plant_read(&pl, &r);
        const int32_t want = (i >= 100 && i < 300) ? 77 : 0;
        ASSERT_EQ(r.enc[1], want) << i;
        plant_step(&pl);
    }
}

TEST_F(Plant, SampleLossPercentAndBurst)
{
    s.loss_percent = 20.0;
    s.loss_burst_start = 5.0;
    s.loss_burst_duration = 0.5;
    start();
    int lost = 0, lost_in_burst = 0;
    for (int i = 0; i < 10000; i++) {
        const int l = plant_sample_lost(&pl);
        if (pl.t >= 5.0 - 1e-9 && pl.t < 5.5 - 1e-9) {
            lost_in_burst += l;
        } else {
            lost += l;
        }
        plant_step(&pl);
    }
    EXPECT_EQ(lost_in_burst, 500);
    EXPECT_NEAR(lost / 9500.0, 0.20, 0.02);
}

TEST_F(Plant, DelayAndJitterStayInTheirBand)
{
    s.delay_mean = 0.004;
    s.delay_jitter = 0.002;
    start();
    double lo = 1, hi = 0, sum = 0;
    for (int i = 0; i < 5000; i++) {
        const double d = plant_sample_delay(&pl);
        lo = std::fmin(lo, d);
        hi = std::fmax(hi, d);
        sum += d;
    }
    EXPECT_GE(lo, 0.002);
    EXPECT_LE(hi, 0.006);
    EXPECT_LT(lo, 0.0021);
    EXPECT_GT(hi, 0.0059);
    EXPECT_NEAR(sum / 5000, 0.004, 1e-4);
}

TEST_F(Plant, APushMovesTheCartAtItsTime)
{
    s.push_time = 0.5;
    s.push_force = 30.0;
    s.push_duration = 0.1;
    start();
    int pushed_steps = 0;
    for (int i = 0; i < 1000; i++) {
        if (plant_flags(&pl) & PLANT_FLAG_PUSH) {
            pushed_steps++;
            EXPECT_GE(pl.t, 0.5 - 1e-9);
            EXPECT_LT(pl.t, 0.6);
        }
        if (i == 499) {
            EXPECT_NEAR(pl.x[0], 0.0, 1e-12);
        }
        plant_step(&pl);
    }
    EXPECT_EQ(pushed_steps, 100);
    EXPECT_GT(pl.x[0], 0.01);
    EXPECT_EQ(pl.force, 0.0);  // the push is not the amplifier's force
}

TEST_F(Plant, AMassAddedMidRunChangesTheDynamics)
{
    s.change_time = 1.0;
    s.change_tip_mass = 0.2;
    s.change_tip_distance = 0.9;
    s.change_m0_add = 1.0;
    s.x0[1] = M_PI - 0.2;
    start();
    run(0.999);
    EXPECT_EQ(pl.changed, 0);
    EXPECT_EQ(pl.p.m1, 0.36);
    run(0.002);
    EXPECT_EQ(pl.changed, 1);
    EXPECT_DOUBLE_EQ(pl.p.m0, 5.0);
    EXPECT_DOUBLE_EQ(pl.p.m1, 0.56);
    EXPECT_NEAR(pl.p.ls, (0.36 * 0.451 + 0.2 * 0.9) / 0.56, 1e-12);
    // Inertia about the pivot simply adds.
    EXPECT_NEAR(model_pivot_inertia(&pl.p), 0.0111 + 0.36 * 0.451 * 0.451 + 0.2 * 0.81, 1e-12);
    EXPECT_TRUE(plant_flags(&pl) & PLANT_FLAG_FAULT);
    // A longer, heavier pendulum swings slower than the nominal one.
    const double x_changed = pl.x[1];
    (void)x_changed;
    sim_config nominal = s;
    nominal.change_tip_mass = 0.0;
    nominal.change_m0_add = 0.0;
    plant ref;
    plant_init(&ref, &nominal);
    for (int i = 0; i < 3001; i++) {
        plant_step(&ref);
    }
    run(2.0);
    EXPECT_GT(std::fabs(ref.x[1] - pl.x[1]), 0.01);
}

TEST_F(Plant, SameSeedSameTrajectory)
{
    s.noise_cart = 1e-4;
    s.noise_pend = 1e-3;
    s.loss_percent = 10;
    s.plant.fc = 1.0;
    start();
    plant other;
    plant_init(&other, &s);
    plant_reading a, b;
    for (int i = 0; i < 3000; i++) {
        const double f = 20.0 * std::sin(0.01 * i);
        plant_command(&pl, f, 1);
        plant_command(&other, f, 1);
        plant_read(&pl, &a);
        plant_read(&other, &b);
        ASSERT_EQ(a.enc[0], b.enc[0]);
        ASSERT_EQ(a.enc[1], b.enc[1]);
        ASSERT_EQ(plant_sample_lost(&pl), plant_sample_lost(&other));
        plant_step(&pl);
        plant_step(&other);
    }
    for (int k = 0; k < 4; k++) {
        EXPECT_EQ(pl.x[k], other.x[k]);
    }
}

TEST_F(Plant, ConfigChecksAcrossKeys)
{
    EXPECT_EQ(sim_config_check(&c, &s, &e), 0);
    ASSERT_EQ(cfg_set(&c, "sim.sample_period=0.0015", &e), 0);
    EXPECT_NE(sim_config_check(&c, &s, &e), 0);
    EXPECT_NE(std::string(e.msg).find("sim.sample_period"), std::string::npos) << e.msg;
    ASSERT_EQ(cfg_set(&c, "sim.sample_period=0.002", &e), 0);
    ASSERT_EQ(cfg_set(&c, "plant.fc=20", &e), 0);
    ASSERT_EQ(cfg_set(&c, "plant.fc_vel=0.001", &e), 0);
    EXPECT_EQ(sim_config_check(&c, &s, &e), 0);  // stick-slip has no stiff term
    ASSERT_EQ(cfg_set(&c, "plant.coulomb=smooth", &e), 0);
    EXPECT_NE(sim_config_check(&c, &s, &e), 0);
    EXPECT_NE(std::string(e.msg).find("stiff"), std::string::npos) << e.msg;
    ASSERT_EQ(cfg_set(&c, "plant.fc=0", &e), 0);
    ASSERT_EQ(cfg_set(&c, "plant.coulomb=stick", &e), 0);
    ASSERT_EQ(cfg_set(&c, "sim.x0_q1=0.6", &e), 0);
    EXPECT_NE(sim_config_check(&c, &s, &e), 0);
    ASSERT_EQ(cfg_set(&c, "sim.x0_q1=0", &e), 0);
    EXPECT_NE(cfg_set(&c, "loss.percent=101", &e), 0);
    EXPECT_NE(cfg_set(&c, "glitch.mode=wobbly", &e), 0);
    EXPECT_NE(cfg_set(&c, "plant.nope=1", &e), 0);
    EXPECT_EQ(sim_config_check(&c, &s, &e), 0);
}

}  // namespace
