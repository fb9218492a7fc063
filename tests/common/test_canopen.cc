// The CANopen frames of the drive link, both ways, byte for byte against CiA 301; the torque
// scaling and its limits; the watchdog and the master's command timeout.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <string>
#include <vector>

extern "C" {
#include "pendulum/canopen.h"
#include "pendulum/canopen_config.h"
}

namespace {

std::vector<uint8_t> bytes(const co_frame &f) { return {f.data, f.data + f.len}; }
using B = std::vector<uint8_t>;

TEST(CanopenNmt, BothWays)
{
    co_frame f;
    co_nmt_encode(&f, CO_NMT_START, 5);
    EXPECT_EQ(f.id, 0x000u);
    EXPECT_EQ(bytes(f), (B{0x01, 0x05}));
    co_nmt_cmd c;
    int n;
    ASSERT_EQ(co_nmt_decode(&f, &c, &n), CO_OK);
    EXPECT_EQ(c, CO_NMT_START);
    EXPECT_EQ(n, 5);
    for (co_nmt_cmd k : {CO_NMT_STOP, CO_NMT_PRE_OPERATIONAL, CO_NMT_RESET_NODE, CO_NMT_RESET_COMM}) {
        co_nmt_encode(&f, k, 0);
        ASSERT_EQ(co_nmt_decode(&f, &c, &n), CO_OK);
        EXPECT_EQ(c, k);
        EXPECT_EQ(n, 0);  // all nodes
    }
    f.data[0] = 0x03;
    EXPECT_EQ(co_nmt_decode(&f, &c, &n), CO_ERR_VALUE);
    f.data[0] = 0x01;
    f.data[1] = 128;
    EXPECT_EQ(co_nmt_decode(&f, &c, &n), CO_ERR_NODE);
    f.len = 1;
    EXPECT_EQ(co_nmt_decode(&f, &c, &n), CO_ERR_LEN);
    f.id = 0x80;
    EXPECT_EQ(co_nmt_decode(&f, &c, &n), CO_ERR_ID);
}

TEST(CanopenSync, CounterBothWaysAndWrap)
{
    co_frame f;
    uint8_t c;
    co_sync_encode(&f, 7);
    EXPECT_EQ(f.id, 0x080u);
    EXPECT_EQ(bytes(f), (B{7}));
    ASSERT_EQ(co_sync_decode(&f, &c), CO_OK);
    EXPECT_EQ(c, 7);
    co_sync_encode(&f, 0);  // no counter: an empty frame
    EXPECT_EQ(f.len, 0);
    ASSERT_EQ(co_sync_decode(&f, &c), CO_OK);
    EXPECT_EQ(c, 0);
    EXPECT_EQ(co_sync_next(0), 1);
    EXPECT_EQ(co_sync_next(1), 2);
    EXPECT_EQ(co_sync_next(239), 240);
    EXPECT_EQ(co_sync_next(240), 1);  // 0x1019 = 240: back to 1, never 0
    co_sync_encode(&f, 241);
    EXPECT_EQ(co_sync_decode(&f, &c), CO_ERR_VALUE);
    f.len = 2;
    EXPECT_EQ(co_sync_decode(&f, &c), CO_ERR_LEN);
    f.id = 0x81;
    EXPECT_EQ(co_sync_decode(&f, &c), CO_ERR_ID);
}

TEST(CanopenHeartbeat, BothWays)
{
    co_frame f;
    int n;
    co_nmt_state s;
    for (co_nmt_state k : {CO_STATE_BOOTUP, CO_STATE_STOPPED, CO_STATE_OPERATIONAL,
                           CO_STATE_PRE_OPERATIONAL}) {
        co_heartbeat_encode(&f, 127, k);
        EXPECT_EQ(f.id, 0x77Fu);
        EXPECT_EQ(bytes(f), (B{(uint8_t)k}));
        ASSERT_EQ(co_heartbeat_decode(&f, &n, &s), CO_OK);
        EXPECT_EQ(n, 127);
        EXPECT_EQ(s, k);
    }
    f.data[0] = 0x06;
    EXPECT_EQ(co_heartbeat_decode(&f, &n, &s), CO_ERR_VALUE);
    f.data[0] = 0x05;
    f.len = 2;
    EXPECT_EQ(co_heartbeat_decode(&f, &n, &s), CO_ERR_LEN);
    f.id = 0x700;  // node 0 is not a node
    EXPECT_EQ(co_heartbeat_decode(&f, &n, &s), CO_ERR_ID);
    f.id = 0x780;
    EXPECT_EQ(co_heartbeat_decode(&f, &n, &s), CO_ERR_ID);
    EXPECT_STREQ(co_nmt_state_name(CO_STATE_OPERATIONAL), "OPERATIONAL");
}

TEST(CanopenEmcy, BothWays)
{
    co_emcy e = {CO_EMCY_RPDO_TIMEOUT, 0x11, {1, 2, 3, 4, 5}};
    co_frame f;
    co_emcy_encode(&f, 1, &e);
    EXPECT_EQ(f.id, 0x081u);
    EXPECT_EQ(bytes(f), (B{0x50, 0x82, 0x11, 1, 2, 3, 4, 5}));
    co_emcy d;
    int n;
    ASSERT_EQ(co_emcy_decode(&f, &n, &d), CO_OK);
    EXPECT_EQ(n, 1);
    EXPECT_EQ(d.code, CO_EMCY_RPDO_TIMEOUT);
    EXPECT_EQ(d.reg, 0x11);
    EXPECT_EQ(d.vendor[4], 5);
    f.len = 7;
    EXPECT_EQ(co_emcy_decode(&f, &n, &d), CO_ERR_LEN);
    f.id = 0x080;  // that is SYNC
    EXPECT_EQ(co_emcy_decode(&f, &n, &d), CO_ERR_ID);
}

TEST(CanopenSdo, ExpeditedDownloadEverySize)
{
    // CiA 301: 0x2F, 0x2B, 0x27, 0x23 for 1, 2, 3, 4 bytes.
    const uint8_t cmd[5] = {0, 0x2F, 0x2B, 0x27, 0x23};
    for (uint8_t size = 1; size <= 4; size++) {
        co_sdo s = {CO_SDO_DOWNLOAD_REQ, 0x6060, 0, size, 0xA1B2C3D4u};
        co_frame f;
        ASSERT_EQ(co_sdo_encode(&f, 1, &s), CO_OK);
        EXPECT_EQ(f.id, 0x601u);
        EXPECT_EQ(f.len, 8);
        EXPECT_EQ(f.data[0], cmd[size]);
        EXPECT_EQ(f.data[1], 0x60);
        EXPECT_EQ(f.data[2], 0x60);
        EXPECT_EQ(f.data[3], 0x00);
        EXPECT_EQ(f.data[4], 0xD4);
        // Bytes beyond the size are zero.
        for (int i = 4 + size; i < 8; i++)
            EXPECT_EQ(f.data[i], 0) << "size " << int(size) << " byte " << i;
        co_sdo d;
        int n;
        ASSERT_EQ(co_sdo_decode(&f, &n, &d), CO_OK);
        EXPECT_EQ(n, 1);
        EXPECT_EQ(d.kind, CO_SDO_DOWNLOAD_REQ);
        EXPECT_EQ(d.index, 0x6060);
        EXPECT_EQ(d.size, size);
        uint32_t mask = size == 4 ? 0xFFFFFFFFu : (1u << (8 * size)) - 1u;
        EXPECT_EQ(d.value, 0xA1B2C3D4u & mask);
    }
    co_sdo bad = {CO_SDO_DOWNLOAD_REQ, 0x6060, 0, 5, 0};
    co_frame f;
    EXPECT_EQ(co_sdo_encode(&f, 1, &bad), CO_ERR_VALUE);
    bad.size = 0;
    EXPECT_EQ(co_sdo_encode(&f, 1, &bad), CO_ERR_VALUE);
}

TEST(CanopenSdo, ResponsesUploadAndAbort)
{
    co_frame f;
    co_sdo d;
    int n;
    co_sdo s = {CO_SDO_DOWNLOAD_RESP, 0x1600, 2, 0, 0};
    ASSERT_EQ(co_sdo_encode(&f, 3, &s), CO_OK);
    EXPECT_EQ(f.id, 0x583u);
    EXPECT_EQ(bytes(f), (B{0x60, 0x00, 0x16, 0x02, 0, 0, 0, 0}));
    ASSERT_EQ(co_sdo_decode(&f, &n, &d), CO_OK);
    EXPECT_EQ(d.kind, CO_SDO_DOWNLOAD_RESP);
    EXPECT_EQ(d.index, 0x1600);
    EXPECT_EQ(d.sub, 2);

    s = {CO_SDO_UPLOAD_REQ, 0x6041, 0, 0, 0};
    ASSERT_EQ(co_sdo_encode(&f, 3, &s), CO_OK);
    EXPECT_EQ(f.id, 0x603u);
    EXPECT_EQ(bytes(f), (B{0x40, 0x41, 0x60, 0x00, 0, 0, 0, 0}));
    ASSERT_EQ(co_sdo_decode(&f, &n, &d), CO_OK);
    EXPECT_EQ(d.kind, CO_SDO_UPLOAD_REQ);

    s = {CO_SDO_UPLOAD_RESP, 0x6041, 0, 2, 0x0237};
    ASSERT_EQ(co_sdo_encode(&f, 3, &s), CO_OK);
    EXPECT_EQ(f.id, 0x583u);
    EXPECT_EQ(bytes(f), (B{0x4B, 0x41, 0x60, 0x00, 0x37, 0x02, 0, 0}));
    ASSERT_EQ(co_sdo_decode(&f, &n, &d), CO_OK);
    EXPECT_EQ(d.kind, CO_SDO_UPLOAD_RESP);
    EXPECT_EQ(d.size, 2);
    EXPECT_EQ(d.value, 0x0237u);

    s = {CO_SDO_ABORT, 0x7000, 1, 0, CO_SDO_ABORT_NO_OBJECT};
    ASSERT_EQ(co_sdo_encode(&f, 3, &s), CO_OK);
    EXPECT_EQ(bytes(f), (B{0x80, 0x00, 0x70, 0x01, 0x00, 0x00, 0x02, 0x06}));
    ASSERT_EQ(co_sdo_decode(&f, &n, &d), CO_OK);
    EXPECT_EQ(d.kind, CO_SDO_ABORT);
    EXPECT_EQ(d.value, CO_SDO_ABORT_NO_OBJECT);
    // A client's abort (on 0x600+n) decodes the same.
    f.id = 0x603;
    ASSERT_EQ(co_sdo_decode(&f, &n, &d), CO_OK);
    EXPECT_EQ(d.kind, CO_SDO_ABORT);
}

TEST(CanopenSdo, RejectsWhatThisLinkDoesNotSpeak)
{
    co_frame f = {0x601, 8, {0x21, 0x00, 0x10, 0, 0, 0, 0, 0}};  // segmented download
    co_sdo d;
    int n;
    EXPECT_EQ(co_sdo_decode(&f, &n, &d), CO_ERR_VALUE);
    f.data[0] = 0x60;  // a client's upload segment request
    EXPECT_EQ(co_sdo_decode(&f, &n, &d), CO_ERR_VALUE);
    f.data[0] = 0x41;
    f.id = 0x581;  // on the response id: segmented upload, not expedited
    EXPECT_EQ(co_sdo_decode(&f, &n, &d), CO_ERR_VALUE);
    f.data[0] = 0xC0;  // block transfer
    EXPECT_EQ(co_sdo_decode(&f, &n, &d), CO_ERR_VALUE);
    f.len = 4;
    EXPECT_EQ(co_sdo_decode(&f, &n, &d), CO_ERR_LEN);
    f.id = 0x181;
    EXPECT_EQ(co_sdo_decode(&f, &n, &d), CO_ERR_ID);
}

TEST(CanopenPdo, Rpdo1BothWays)
{
    co_rpdo1 p = {0x000F, -412, 0x89ABCDEFu};
    co_frame f;
    co_rpdo1_encode(&f, 1, &p);
    EXPECT_EQ(f.id, 0x201u);
    // -412 = 0xFE64
    EXPECT_EQ(bytes(f), (B{0x0F, 0x00, 0x64, 0xFE, 0xEF, 0xCD, 0xAB, 0x89}));
    co_rpdo1 d;
    ASSERT_EQ(co_rpdo1_decode(&f, 1, &d), CO_OK);
    EXPECT_EQ(d.controlword, 0x000F);
    EXPECT_EQ(d.target_torque, -412);
    EXPECT_EQ(d.sample_seq, 0x89ABCDEFu);
    EXPECT_EQ(co_rpdo1_decode(&f, 2, &d), CO_ERR_ID);  // another node's
    f.len = 4;
    EXPECT_EQ(co_rpdo1_decode(&f, 1, &d), CO_ERR_LEN);
}

TEST(CanopenPdo, Tpdo1BothWays)
{
    co_tpdo1 p = {0x0237, 1000, 0x8250, CO_MODE_CST, 0xEF};
    co_frame f;
    co_tpdo1_encode(&f, 1, &p);
    EXPECT_EQ(f.id, 0x181u);
    EXPECT_EQ(bytes(f), (B{0x37, 0x02, 0xE8, 0x03, 0x50, 0x82, 0x0A, 0xEF}));
    co_tpdo1 d;
    ASSERT_EQ(co_tpdo1_decode(&f, 1, &d), CO_OK);
    EXPECT_EQ(d.statusword, 0x0237);
    EXPECT_EQ(d.torque_actual, 1000);
    EXPECT_EQ(d.error_code, 0x8250);
    EXPECT_EQ(d.mode_display, 10);
    EXPECT_EQ(d.sample_seq8, 0xEF);
    p.torque_actual = -32768;
    co_tpdo1_encode(&f, 1, &p);
    ASSERT_EQ(co_tpdo1_decode(&f, 1, &d), CO_OK);
    EXPECT_EQ(d.torque_actual, -32768);
    f.len = 7;
    EXPECT_EQ(co_tpdo1_decode(&f, 1, &d), CO_ERR_LEN);
}

TEST(CanopenPdo, MappingIsTheFrameLayout)
{
    // The mapping entries written at boot add up to the frames the codec builds.
    int bits = 0;
    for (uint32_t m : co_rpdo1_map)
        bits += m & 0xFF;
    EXPECT_EQ(bits, 64);
    bits = 0;
    for (uint32_t m : co_tpdo1_map)
        bits += m & 0xFF;
    EXPECT_EQ(bits, 64);
    EXPECT_EQ(co_rpdo1_map[0], 0x60400010u);
    EXPECT_EQ(co_rpdo1_map[1], 0x60710010u);
    EXPECT_EQ(co_tpdo1_map[1], 0x60770010u);
}

class Scale : public ::testing::Test {
protected:
    // 0.5 N m rated at 100 N per N m (1 cm pulley): 1 per mille = 0.05 N; limit 45 N.
    co_scale s = {0.5, 100.0, 900};
};

TEST_F(Scale, ConfigCheck)
{
    EXPECT_EQ(co_scale_check(&s), nullptr);
    co_scale b = s;
    b.rated_torque = 0;
    EXPECT_NE(co_scale_check(&b), nullptr);
    b = s;
    b.force_per_torque = NAN;
    EXPECT_NE(co_scale_check(&b), nullptr);
    b = s;
    b.max_permille = 32768;
    EXPECT_NE(co_scale_check(&b), nullptr);
    b.max_permille = 0;
    EXPECT_NE(co_scale_check(&b), nullptr);
}

struct ScaleAlone {
    co_scale scale;
};

// The rig's scale, the one default the bridge and the drive emulator both start from.
TEST_F(Scale, DefaultIsTheRigAndPassesItsRows)
{
    co_scale d;
    co_scale_default(&d);
    EXPECT_DOUBLE_EQ(d.rated_torque, s.rated_torque);
    EXPECT_DOUBLE_EQ(d.force_per_torque, s.force_per_torque);
    EXPECT_EQ(d.max_permille, s.max_permille);
    EXPECT_EQ(co_scale_check(&d), nullptr);
}

// The library's check holds a struct to the rows both programs' tables embed.
TEST_F(Scale, CheckIsTheRowsRanges)
{
    const cfg_key rows[] = {CO_SCALE_CFG_KEYS(ScaleAlone, scale, "drive", "torque limit")};
    for (const cfg_key &k : rows) {
        const double step = k.type == CFG_INT ? 1.0 : 1e-3 * k.min;
        const double up = k.type == CFG_INT ? 1.0 : 1e-3 * k.max;
        const double ends[4][2] = {{k.min, 1}, {k.max, 1}, {k.min - step, 0}, {k.max + up, 0}};
        for (const auto &e : ends) {
            ScaleAlone t{s};
            char *slot = reinterpret_cast<char *>(&t) + k.offset;
            if (k.type == CFG_INT) {
                *reinterpret_cast<int *>(slot) = static_cast<int>(e[0]);
            } else {
                *reinterpret_cast<double *>(slot) = e[0];
            }
            const char *why = co_scale_check(&t.scale);
            if (e[1] != 0) {
                EXPECT_EQ(why, nullptr) << k.key << " = " << e[0] << ": " << why;
            } else {
                ASSERT_NE(why, nullptr) << k.key << " = " << e[0];
                EXPECT_NE(std::string(why).find(k.key), std::string::npos) << why;
            }
        }
    }
}

TEST_F(Scale, BothWaysAndRounding)
{
    int sat = -1;
    EXPECT_DOUBLE_EQ(co_permille_to_force(&s, 1), 0.05);
    EXPECT_DOUBLE_EQ(co_permille_to_force(&s, -900), -45.0);
    EXPECT_EQ(co_force_to_permille(&s, 10.0, &sat), 200);
    EXPECT_EQ(sat, 0);
    EXPECT_EQ(co_force_to_permille(&s, 0.0249, &sat), 0);   // below half a per mille
    EXPECT_EQ(co_force_to_permille(&s, 0.0251, &sat), 1);
    EXPECT_EQ(co_force_to_permille(&s, 0.075, &sat), 2);    // 1.5: half away from zero
    EXPECT_EQ(co_force_to_permille(&s, -0.075, &sat), -2);
    // Every per mille in range comes back exactly.
    for (int p = -900; p <= 900; p++)
        ASSERT_EQ(co_force_to_permille(&s, co_permille_to_force(&s, p), &sat), p);
    EXPECT_EQ(sat, 0);
}

TEST_F(Scale, LimitsAndNan)
{
    int sat = -1;
    EXPECT_EQ(co_force_to_permille(&s, 45.0, &sat), 900);
    EXPECT_EQ(sat, 0);
    EXPECT_EQ(co_force_to_permille(&s, 45.02, &sat), 900);  // rounds to 900: not clipped
    EXPECT_EQ(sat, 0);
    EXPECT_EQ(co_force_to_permille(&s, 45.03, &sat), 900);  // 900.6 rounds to 901: clipped
    EXPECT_EQ(sat, 1);
    EXPECT_EQ(co_force_to_permille(&s, -1e300, &sat), -900);
    EXPECT_EQ(sat, 1);
    EXPECT_EQ(co_force_to_permille(&s, std::numeric_limits<double>::infinity(), &sat), 900);
    EXPECT_EQ(sat, 1);
    EXPECT_EQ(co_force_to_permille(&s, NAN, &sat), 0);
    EXPECT_EQ(sat, 1);
    co_scale full = {0.5, 100.0, 32767};
    EXPECT_EQ(co_force_to_permille(&full, 1e9, &sat), 32767);
    EXPECT_EQ(co_force_to_permille(&full, -1e9, &sat), -32767);
    EXPECT_EQ(co_force_to_permille(&full, 10.0, nullptr), 200);  // saturated may be NULL
}

TEST(CanopenWatchdog, ExpiresOnceAndRecovers)
{
    co_watchdog w;
    co_watchdog_init(&w, 20'000'000);
    EXPECT_EQ(co_watchdog_check(&w, 1'000'000'000), 0);  // never fed: nothing to miss
    EXPECT_EQ(co_watchdog_feed(&w, 0), 0);
    EXPECT_EQ(co_watchdog_check(&w, 20'000'000), 0);     // exactly the timeout: still alive
    EXPECT_EQ(co_watchdog_check(&w, 20'000'001), 1);     // past it: expires
    EXPECT_EQ(co_watchdog_check(&w, 30'000'000), 0);     // once
    EXPECT_EQ(co_watchdog_feed(&w, 31'000'000), 1);      // the feed that ends it says so
    EXPECT_EQ(co_watchdog_feed(&w, 35'000'000), 0);
    EXPECT_EQ(co_watchdog_check(&w, 55'000'000), 0);
    EXPECT_EQ(co_watchdog_check(&w, 55'000'001), 1);
    co_watchdog_disarm(&w);
    EXPECT_EQ(co_watchdog_check(&w, 999'000'000), 0);
    co_watchdog off;
    co_watchdog_init(&off, 0);
    co_watchdog_feed(&off, 0);
    EXPECT_EQ(co_watchdog_check(&off, INT64_MAX), 0);    // timeout 0: disabled
}

TEST(CanopenHold, Phases)
{
    const int64_t zero = 50'000'000, qs = 200'000'000;
    EXPECT_EQ(co_hold_phase(-1, zero, qs), CO_HOLD_ZERO);  // no command yet: enabled at zero
    EXPECT_EQ(co_hold_phase(0, zero, qs), CO_HOLD_TRACK);
    EXPECT_EQ(co_hold_phase(zero, zero, qs), CO_HOLD_TRACK);
    EXPECT_EQ(co_hold_phase(zero + 1, zero, qs), CO_HOLD_ZERO);
    EXPECT_EQ(co_hold_phase(qs, zero, qs), CO_HOLD_ZERO);
    EXPECT_EQ(co_hold_phase(qs + 1, zero, qs), CO_HOLD_QUICK_STOP);
    EXPECT_STREQ(co_hold_name(CO_HOLD_ZERO), "ZERO");
    EXPECT_STREQ(co_status_name(CO_ERR_LEN), "wrong length");
}

}  // namespace
