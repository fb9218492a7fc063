// The Q8 card conventions: counter quantisation and wrap, unwrapping, DAC and amplifier.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>

extern "C" {
#include "pendulum/q8.h"
#include "pendulum/q8_config.h"
}

namespace {

class Q8 : public ::testing::Test {
protected:
    void SetUp() override { q8_config_default(&c); }
    q8_config c;
};

TEST_F(Q8, DefaultsAreTheRig)
{
    EXPECT_EQ(c.counter_bits, 24);
    EXPECT_DOUBLE_EQ(c.cart_m_per_count, 22.75e-6);
    EXPECT_EQ(c.pend_counts_per_rev, 4096);
    EXPECT_EQ(c.dac_bits, 16);
    EXPECT_DOUBLE_EQ(c.dac_volts_max, 10.0);
    EXPECT_EQ(q8_config_check(&c), nullptr);
    // The controller's 40 N limit must pass through the DAC and amplifier unclipped.
    int ds = -1, as = -1;
    EXPECT_NEAR(q8_force_path(&c, 40.0, &ds, &as), 40.0, 0.01);
    EXPECT_EQ(ds, 0);
    EXPECT_EQ(as, 0);
    EXPECT_NEAR(q8_force_path(&c, -40.0, &ds, &as), -40.0, 0.01);
}

TEST_F(Q8, CheckRejectsNonsense)
{
    q8_config b = c;
    b.cart_m_per_count = 0.0;
    EXPECT_NE(q8_config_check(&b), nullptr);
    b = c;
    b.counter_bits = 40;
    EXPECT_NE(q8_config_check(&b), nullptr);
    b = c;
    b.amp_force_max = NAN;
    EXPECT_NE(q8_config_check(&b), nullptr);
    // The counter must hold two revolutions: 13 bits for 4096 counts, not 12.
    b = c;
    b.counter_bits = 13;
    EXPECT_EQ(q8_config_check(&b), nullptr);
    b.counter_bits = 12;
    EXPECT_NE(q8_config_check(&b), nullptr);
}

// The library's check holds a struct to the rows both programs' tables embed: each row's
// range, its ends in, one step beyond them out and named.
struct Q8Alone {
    q8_config q8;
};

TEST_F(Q8, CheckIsTheRowsRanges)
{
    const cfg_key rows[] = {Q8_CFG_ENCODER_KEYS(Q8Alone, q8, "q8"),
                            Q8_CFG_OUTPUT_KEYS(Q8Alone, q8, "q8")};
    for (const cfg_key &k : rows) {
        const double step = k.type == CFG_INT ? 1.0 : 1e-6 * std::fabs(k.min) + 1e-12;
        const double ends[4][2] = {{k.min, 1}, {k.max, 1}, {k.min - step, 0},
                                   {k.max + (k.type == CFG_INT ? 1.0 : 1e-6 * k.max), 0}};
        for (const auto &e : ends) {
            Q8Alone t{c};
            // A counter wide enough for any resolution, a resolution any counter holds.
            t.q8.counter_bits = 31;
            t.q8.pend_counts_per_rev = 4;
            char *slot = reinterpret_cast<char *>(&t) + k.offset;
            if (k.type == CFG_INT) {
                *reinterpret_cast<int *>(slot) = static_cast<int>(e[0]);
            } else {
                *reinterpret_cast<double *>(slot) = e[0];
            }
            const char *key = nullptr;
            const char *why = q8_config_check_key(&t.q8, &key);
            if (e[1] != 0) {
                EXPECT_EQ(why, nullptr) << k.key << " = " << e[0] << ": " << why;
            } else {
                ASSERT_NE(why, nullptr) << k.key << " = " << e[0];
                EXPECT_STREQ(key, k.key) << why;
            }
        }
    }
}

TEST_F(Q8, CountsWrapLikeA24BitCounter)
{
    EXPECT_EQ(q8_wrap_counts(24, 0), 0);
    EXPECT_EQ(q8_wrap_counts(24, -1), (1 << 24) - 1);
    EXPECT_EQ(q8_wrap_counts(24, 1 << 24), 0);
    EXPECT_EQ(q8_wrap_counts(24, (1 << 24) + 5), 5);
    EXPECT_EQ(q8_wrap_counts(24, -(int64_t(1) << 24) - 3), (1 << 24) - 3);
    EXPECT_EQ(q8_wrap_counts(16, 70000), 70000 - 65536);
}

TEST_F(Q8, QuantisationIsFloor)
{
    const double r = q8_cart_resolution(&c);
    EXPECT_EQ(q8_quantise(0.0, r, 0.0), 0);
    EXPECT_EQ(q8_quantise(0.999 * r, r, 0.0), 0);
    EXPECT_EQ(q8_quantise(1.001 * r, r, 0.0), 1);
    EXPECT_EQ(q8_quantise(-0.001 * r, r, 0.0), -1);
    // With the zero in the middle of a count, +-half a count still reads 0.
    EXPECT_EQ(q8_quantise(-0.49 * r, r, 0.5), 0);
    EXPECT_EQ(q8_quantise(0.49 * r, r, 0.5), 0);
    EXPECT_EQ(q8_quantise(0.51 * r, r, 0.5), 1);
    EXPECT_EQ(q8_quantise(NAN, r, 0.5), 0);
    // 0.1 m of cart travel.
    EXPECT_EQ(q8_quantise(0.1, r, 0.5), int64_t(std::floor(0.1 / 22.75e-6 + 0.5)));
    // A quarter turn of the rod.
    EXPECT_EQ(q8_quantise(M_PI / 2, q8_pend_resolution(&c), 0.5), 1024);
}

TEST_F(Q8, UnwrapTakesTheShortestWay)
{
    q8_unwrap u;
    q8_unwrap_reset(&u);
    // First reading below zero: the counter wrapped from its power-on 0.
    EXPECT_EQ(q8_unwrap_step(&u, 24, (1 << 24) - 1), -1);
    EXPECT_EQ(q8_unwrap_step(&u, 24, 2), 2);
    EXPECT_EQ(q8_unwrap_step(&u, 24, (1 << 24) - 100), -100);
    // Many turns the same way accumulate past the counter range.
    int64_t truth = -100;
    for (int i = 0; i < 5000; i++) {
        truth += 7000;
        EXPECT_EQ(q8_unwrap_step(&u, 24, q8_wrap_counts(24, truth)), truth);
    }
    for (int i = 0; i < 10000; i++) {
        truth -= 8191;
        EXPECT_EQ(q8_unwrap_step(&u, 24, q8_wrap_counts(24, truth)), truth);
    }
    q8_unwrap_reset(&u);
    EXPECT_EQ(q8_unwrap_step(&u, 24, 12), 12);
}

// A difference of exactly half the range is ambiguous; the counter is a two's complement
// register, so the half-range reading means the most negative count, as the card reads it
// signed. Steps just inside the half range keep their sign either way.
TEST_F(Q8, UnwrapHalfRangeIsTheSignedCounterValue)
{
    for (int bits : {16, 24, 32}) {
        const int64_t half = int64_t(1) << (bits - 1);
        q8_unwrap u;
        q8_unwrap_reset(&u);
        EXPECT_EQ(q8_unwrap_step(&u, bits, q8_wrap_counts(bits, half)), -half) << bits;
        q8_unwrap_reset(&u);
        EXPECT_EQ(q8_unwrap_step(&u, bits, q8_wrap_counts(bits, half - 1)), half - 1) << bits;
        EXPECT_EQ(q8_unwrap_step(&u, bits, q8_wrap_counts(bits, 2 * half - 2)), 2 * half - 2)
            << bits;
        q8_unwrap_reset(&u);
        EXPECT_EQ(q8_unwrap_step(&u, bits, q8_wrap_counts(bits, -half + 1)), -half + 1) << bits;
        // From there a step of exactly half the range goes down again.
        EXPECT_EQ(q8_unwrap_step(&u, bits, q8_wrap_counts(bits, 1)), -half + 1 - half) << bits;
    }
}

TEST_F(Q8, DecodeIsTheInverseOfQuantisation)
{
    for (double q1 : {-0.55, -0.1, 0.0, 0.0001, 0.3, 0.55}) {
        const int64_t n = q8_quantise(q1, q8_cart_resolution(&c), 0.5);
        q8_unwrap u;
        q8_unwrap_reset(&u);
        const int64_t back = q8_unwrap_step(&u, 24, q8_wrap_counts(24, n));
        EXPECT_EQ(back, n);
        EXPECT_NEAR(q8_cart_position(&c, back), q1, 0.5 * c.cart_m_per_count + 1e-12);
    }
    // The pendulum hangs at pi at power-on: counts 0 are pi, +1024 a quarter turn further.
    EXPECT_DOUBLE_EQ(q8_pend_angle(&c, 0), M_PI);
    EXPECT_NEAR(q8_pend_angle(&c, 1024), 1.5 * M_PI, 1e-12);
    EXPECT_NEAR(q8_pend_angle(&c, -2048), 0.0, 1e-12);
}

TEST_F(Q8, DacQuantisesAndSaturates)
{
    const double lsb = 20.0 / 65536.0;
    int sat = -1;
    EXPECT_EQ(q8_dac_code(&c, 0.0, &sat), 0);
    EXPECT_EQ(sat, 0);
    EXPECT_EQ(q8_dac_code(&c, 0.4 * lsb, &sat), 0);
    EXPECT_EQ(q8_dac_code(&c, 0.6 * lsb, &sat), 1);
    EXPECT_EQ(q8_dac_code(&c, 5.0, &sat), 16384);
    EXPECT_DOUBLE_EQ(q8_dac_volts(&c, 16384), 5.0);
    EXPECT_EQ(q8_dac_code(&c, 10.0, &sat), 32767);
    EXPECT_EQ(sat, 1);
    EXPECT_EQ(q8_dac_code(&c, -10.0, &sat), -32768);
    EXPECT_EQ(sat, 0);  // -10 V is exactly the lowest code
    EXPECT_EQ(q8_dac_code(&c, -11.0, &sat), -32768);
    EXPECT_EQ(sat, 1);
    EXPECT_EQ(q8_dac_code(&c, 1e300, &sat), 32767);
    EXPECT_EQ(q8_dac_code(&c, -INFINITY, &sat), -32768);
    EXPECT_EQ(q8_dac_code(&c, NAN, &sat), 0);
    EXPECT_EQ(sat, 1);
    // Every output is an exact multiple of the LSB, and within half an LSB of the request.
    for (double v = -9.99; v < 9.99; v += 0.0137) {
        const double out = q8_dac_volts(&c, q8_dac_code(&c, v, nullptr));
        EXPECT_NEAR(out, v, 0.5 * lsb + 1e-12);
        EXPECT_DOUBLE_EQ(std::fmod(std::fabs(out) / lsb, 1.0), 0.0);
    }
}

TEST_F(Q8, AmplifierSaturatesAtItsLimit)
{
    int ds = -1, as = -1;
    EXPECT_DOUBLE_EQ(q8_amp_force(&c, 2.0, &as), 10.0);
    EXPECT_EQ(as, 0);
    EXPECT_DOUBLE_EQ(q8_amp_force(&c, 9.5, &as), 45.0);
    EXPECT_EQ(as, 1);
    EXPECT_DOUBLE_EQ(q8_force_path(&c, 1e9, &ds, &as), 45.0);
    EXPECT_EQ(ds, 1);
    EXPECT_EQ(as, 1);
    EXPECT_DOUBLE_EQ(q8_force_path(&c, -46.0, &ds, &as), -45.0);
    EXPECT_EQ(ds, 0);
    EXPECT_EQ(as, 1);
    // The force resolution is one DAC LSB through the amplifier gain, 1.5 mN.
    EXPECT_NEAR(q8_force_path(&c, 1.2345, nullptr, nullptr), 1.2345, 0.5 * 5.0 * 20.0 / 65536.0);
}

}  // namespace
