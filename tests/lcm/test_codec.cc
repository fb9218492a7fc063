// Every message round-trips through the generated C encoder and decoder, and a truncated,
// corrupted or random buffer is rejected without a crash (run it in the asan preset too).
#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <string>
#include <vector>

extern "C" {
#include "pendulum/msg_guard.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_force_cmd_t.h"
#include "pendulum_operator_cmd_t.h"
#include "pendulum_plant_truth_t.h"
#include "pendulum_q8_sample_t.h"
}

namespace {

template <typename T>
struct Codec;

#define PENDULUM_CODEC(T)                                                                   \
    template <>                                                                             \
    struct Codec<T> {                                                                       \
        static int size(const T *m) { return T##_encoded_size(m); }                       \
        static int encode(void *b, int n, const T *m) { return T##_encode(b, 0, n, m); }  \
        static int decode(const void *b, int n, T *m) { return T##_decode(b, 0, n, m); }  \
        static void cleanup(T *m) { T##_decode_cleanup(m); }                              \
    }
PENDULUM_CODEC(pendulum_q8_sample_t);
PENDULUM_CODEC(pendulum_force_cmd_t);
PENDULUM_CODEC(pendulum_plant_truth_t);
PENDULUM_CODEC(pendulum_ctrl_status_t);
PENDULUM_CODEC(pendulum_drive_status_t);
PENDULUM_CODEC(pendulum_operator_cmd_t);

template <typename T>
std::vector<uint8_t> encode(const T &m)
{
    std::vector<uint8_t> buf(Codec<T>::size(&m));
    EXPECT_EQ(Codec<T>::encode(buf.data(), (int)buf.size(), &m), (int)buf.size());
    return buf;
}

// Where the strings of a type start (offset from the fingerprint), how many there are, and
// how many fixed bytes follow them: what msg_strings_fit() needs. {0, 0, 0}: no strings.
struct StringLayout {
    int offset, n, tail;
};

// Every proper prefix must be rejected; every single-byte change of the fingerprint too;
// random bytes must not crash the decoder. A type with strings goes through msg_strings_fit()
// first, as the daemon does: LCM 1.5.3's decoder would malloc an untrusted string length.
template <typename T>
void expect_robust(const std::vector<uint8_t> &good, StringLayout sl = {0, 0, 0})
{
    // A failed decode can leave strings behind (LCM 1.5.3): zeroed first, cleaned up after.
    for (size_t n = 0; n < good.size(); n++) {
        T out;
        std::memset(&out, 0, sizeof out);
        EXPECT_LT(Codec<T>::decode(good.data(), (int)n, &out), 0) << "prefix of " << n << " bytes";
        Codec<T>::cleanup(&out);
    }
    for (size_t i = 0; i < 8; i++) {
        std::vector<uint8_t> bad = good;
        bad[i] ^= 0x5a;
        T out;
        std::memset(&out, 0, sizeof out);
        EXPECT_LT(Codec<T>::decode(bad.data(), (int)bad.size(), &out), 0) << "fingerprint byte " << i;
        Codec<T>::cleanup(&out);
    }
    std::mt19937 rng(42);
    for (int trial = 0; trial < 2000; trial++) {
        std::vector<uint8_t> junk = good;
        // Keep the fingerprint so the decoder goes past it, then scramble the body.
        for (size_t i = 8; i < junk.size(); i++) {
            if (rng() % 4 == 0) {
                junk[i] = (uint8_t)rng();
            }
        }
        junk.resize(8 + rng() % (junk.size() - 7));
        if (sl.n && !msg_strings_fit(junk.data(), (int)junk.size(), sl.offset, sl.n, sl.tail)) {
            continue;
        }
        T out;
        std::memset(&out, 0, sizeof out);
        if (Codec<T>::decode(junk.data(), (int)junk.size(), &out) >= 0 || sl.n) {
            Codec<T>::cleanup(&out);
        }
    }
}

TEST(Codec, Q8SampleRoundTrip)
{
    pendulum_q8_sample_t m = {123456789, 42, 0.042, 16777215, -5, 1, 6, 77, 88, {9}};
    auto buf = encode(m);
    pendulum_q8_sample_t d;
    ASSERT_EQ(Codec<pendulum_q8_sample_t>::decode(buf.data(), (int)buf.size(), &d), (int)buf.size());
    EXPECT_EQ(d.utime, m.utime);
    EXPECT_EQ(d.seq, m.seq);
    EXPECT_EQ(d.t_card, m.t_card);
    EXPECT_EQ(d.enc_cart, m.enc_cart);
    EXPECT_EQ(d.enc_pend, m.enc_pend);
    EXPECT_EQ(d.lockstep, m.lockstep);
    EXPECT_EQ(d.flags, m.flags);
    expect_robust<pendulum_q8_sample_t>(buf);
}

TEST(Codec, ForceCmdRoundTrip)
{
    pendulum_force_cmd_t m = {1, 2, 3, -39.75, PENDULUM_CTRL_STATUS_T_MODE_BALANCE, 1, 7, 8, {9}};
    auto buf = encode(m);
    pendulum_force_cmd_t d;
    ASSERT_EQ(Codec<pendulum_force_cmd_t>::decode(buf.data(), (int)buf.size(), &d), (int)buf.size());
    EXPECT_EQ(d.sample_seq, 3);
    EXPECT_EQ(d.force, -39.75);
    EXPECT_EQ(d.mode, PENDULUM_CTRL_STATUS_T_MODE_BALANCE);
    EXPECT_EQ(d.enable, 1);
    expect_robust<pendulum_force_cmd_t>(buf);
}

TEST(Codec, PlantTruthRoundTrip)
{
    pendulum_plant_truth_t m = {7, 8, 1.25, {0.1, -3.0, 0.2, 5.5}, 12.5, 13.0, -3.1,
                                PENDULUM_PLANT_TRUTH_T_FLAG_ENDSTOP_LEFT};
    auto buf = encode(m);
    pendulum_plant_truth_t d;
    ASSERT_EQ(Codec<pendulum_plant_truth_t>::decode(buf.data(), (int)buf.size(), &d), (int)buf.size());
    EXPECT_EQ(0, std::memcmp(d.x, m.x, sizeof m.x));
    EXPECT_EQ(d.t, 1.25);
    EXPECT_EQ(d.force, 12.5);
    EXPECT_EQ(d.force_cmd, 13.0);
    EXPECT_EQ(d.flags, PENDULUM_PLANT_TRUTH_T_FLAG_ENDSTOP_LEFT);
    expect_robust<pendulum_plant_truth_t>(buf);
}

TEST(Codec, CtrlStatusRoundTrip)
{
    pendulum_ctrl_status_t m;
    std::memset(&m, 0, sizeof m);
    char mode_name[] = "BALANCE";
    char reason[] = "cart near the track limit";
    m.utime = 99;
    m.seq = 5;
    m.mode = PENDULUM_CTRL_STATUS_T_MODE_BALANCE;
    m.mode_name = mode_name;
    m.reason = reason;
    m.n_gain = 5;
    for (int i = 0; i < 5; i++) {
        m.khat[i] = -10.0 * i;
    }
    m.x_est[1] = 0.01;
    m.latency_p99_us = 81.5;
    m.overruns = 3;
    m.retries_left = 2;
    auto buf = encode(m);
    pendulum_ctrl_status_t d;
    ASSERT_EQ(Codec<pendulum_ctrl_status_t>::decode(buf.data(), (int)buf.size(), &d), (int)buf.size());
    EXPECT_STREQ(d.mode_name, "BALANCE");
    EXPECT_STREQ(d.reason, reason);
    EXPECT_EQ(0, std::memcmp(d.khat, m.khat, sizeof m.khat));
    EXPECT_EQ(d.x_est[1], 0.01);
    EXPECT_EQ(d.latency_p99_us, 81.5);
    EXPECT_EQ(d.overruns, 3);
    EXPECT_EQ(d.retries_left, 2);
    Codec<pendulum_ctrl_status_t>::cleanup(&d);
    // mode_name and reason follow utime 8, seq 8, mode 1 after the fingerprint.
    const int strings = 4 + (int)std::strlen(mode_name) + 1 + 4 + (int)std::strlen(reason) + 1;
    const StringLayout sl = {25, 2, (int)buf.size() - 25 - strings};
    EXPECT_TRUE(msg_strings_fit(buf.data(), (int)buf.size(), sl.offset, sl.n, sl.tail));
    expect_robust<pendulum_ctrl_status_t>(buf, sl);
}

TEST(Codec, DriveStatusRoundTrip)
{
    pendulum_drive_status_t m;
    std::memset(&m, 0, sizeof m);
    char name[] = "FAULT";
    char why[] = "an RPDO for node 1 from another node";
    m.statusword = 0x0008;
    m.state = PENDULUM_DRIVE_STATUS_T_STATE_FAULT;
    m.state_name = name;
    m.fault_reason = why;
    m.torque_actual = -1000;
    m.error_code = (int16_t)0x2310;
    auto buf = encode(m);
    pendulum_drive_status_t d;
    ASSERT_EQ(Codec<pendulum_drive_status_t>::decode(buf.data(), (int)buf.size(), &d), (int)buf.size());
    EXPECT_STREQ(d.state_name, "FAULT");
    EXPECT_STREQ(d.fault_reason, why);
    EXPECT_EQ(d.state, PENDULUM_DRIVE_STATUS_T_STATE_FAULT);
    EXPECT_EQ(d.torque_actual, -1000);
    EXPECT_EQ(d.error_code, (int16_t)0x2310);
    Codec<pendulum_drive_status_t>::cleanup(&d);
    // Its layout (msg_layouts): the strings at 29, 255 bytes after them. The encoded size
    // proves both.
    const StringLayout sl = {29, 2, 255};
    EXPECT_EQ((int)buf.size(),
              29 + 4 + (int)std::strlen(name) + 1 + 4 + (int)std::strlen(why) + 1 + 255);
    EXPECT_TRUE(msg_strings_fit(buf.data(), (int)buf.size(), sl.offset, sl.n, sl.tail));
    for (int32_t bad : {0, -1, 0x7fffffff, (int32_t)0x90000000, 7}) {
        std::vector<uint8_t> b = buf;
        b[29] = (uint8_t)(bad >> 24);
        b[30] = (uint8_t)(bad >> 16);
        b[31] = (uint8_t)(bad >> 8);
        b[32] = (uint8_t)bad;
        EXPECT_FALSE(msg_strings_fit(b.data(), (int)b.size(), sl.offset, sl.n, sl.tail)) << bad;
    }
    EXPECT_FALSE(msg_strings_fit(buf.data(), (int)buf.size() - 1, sl.offset, sl.n, sl.tail));
    expect_robust<pendulum_drive_status_t>(buf, sl);
}

// A message of one type on another type's channel is foreign: its fingerprint differs.
TEST(Codec, ForeignTypeRejected)
{
    pendulum_force_cmd_t fc = {1, 2, 3, 4.0, 1, 1, 7, 8, {9}};
    auto buf = encode(fc);
    pendulum_q8_sample_t q8;
    EXPECT_LT(Codec<pendulum_q8_sample_t>::decode(buf.data(), (int)buf.size(), &q8), 0);
}

// msg_layouts (common/src/msg_guard.c) against the generated encoder: for every type, a message
// with each string at its stated maximum encodes to exactly msg_max_size() bytes and passes
// msg_check; one character more, one byte more or less, a string without its NUL do not.
template <typename T, typename Bind>
void expect_layout(enum msg_type t, Bind bind)
{
    const msg_layout &l = msg_layouts[t];
    auto encode_with = [&](std::vector<std::string> text) {
        T m;
        std::memset(&m, 0, sizeof m);
        char *p[MSG_STRINGS_MAX] = {nullptr, nullptr};
        for (int i = 0; i < l.nstrings; i++) {
            p[i] = &text[i][0];
        }
        bind(&m, p);
        return encode(m);
    };
    std::vector<std::string> full(l.nstrings);
    for (int i = 0; i < l.nstrings; i++) {
        full[i] = std::string(l.string_max[i], (char)('a' + i));
    }
    auto buf = encode_with(full);
    EXPECT_EQ((int)buf.size(), msg_max_size(t)) << l.name;
    EXPECT_EQ(msg_check(t, buf.data(), (int)buf.size()), 1) << l.name;
    T d;
    std::memset(&d, 0, sizeof d);
    EXPECT_EQ(Codec<T>::decode(buf.data(), (int)buf.size(), &d), (int)buf.size()) << l.name;
    Codec<T>::cleanup(&d);
    EXPECT_EQ(msg_check(t, buf.data(), (int)buf.size() - 1), 0) << l.name;
    auto longer = buf;
    longer.push_back(0);
    EXPECT_EQ(msg_check(t, longer.data(), (int)longer.size()), 0) << l.name;
    // Empty strings: the smallest message, where head and tail are what the encoder makes.
    auto small = encode_with(std::vector<std::string>(l.nstrings));
    EXPECT_EQ((int)small.size(), l.head + 5 * l.nstrings + l.tail) << l.name;
    EXPECT_EQ(msg_check(t, small.data(), (int)small.size()), 1) << l.name;
    for (int i = 0; i < l.nstrings; i++) {
        auto text = full;
        text[i] += 'z';
        auto over = encode_with(text);
        EXPECT_EQ(msg_check(t, over.data(), (int)over.size()), 0) << l.name << " string " << i;
    }
    if (l.nstrings) {
        // The first string's NUL replaced: the decoder would copy an unterminated string.
        auto bad = buf;
        bad[l.head + 4 + l.string_max[0]] = 'x';
        EXPECT_EQ(msg_check(t, bad.data(), (int)bad.size()), 0) << l.name;
        // A length that claims 2 GB.
        bad = buf;
        bad[l.head] = 0x7f;
        EXPECT_EQ(msg_check(t, bad.data(), (int)bad.size()), 0) << l.name;
    }
}

TEST(Codec, LayoutsAndMaxSizesMatchTheEncoder)
{
    auto none = [](auto *, char **) {};
    expect_layout<pendulum_q8_sample_t>(MSG_Q8_SAMPLE, none);
    expect_layout<pendulum_force_cmd_t>(MSG_FORCE_CMD, none);
    expect_layout<pendulum_plant_truth_t>(MSG_PLANT_TRUTH, none);
    expect_layout<pendulum_operator_cmd_t>(MSG_OPERATOR_CMD, none);
    expect_layout<pendulum_ctrl_status_t>(MSG_CTRL_STATUS, [](pendulum_ctrl_status_t *m, char **s) {
        m->mode_name = s[0];
        m->reason = s[1];
    });
    expect_layout<pendulum_drive_status_t>(MSG_DRIVE_STATUS,
                                           [](pendulum_drive_status_t *m, char **s) {
                                               m->state_name = s[0];
                                               m->fault_reason = s[1];
                                           });
}

}  // namespace
