// Both ends of the drive link without sockets: the bridge's logic (daemon/canbridge/bridge.c)
// against the simulator's drive emulator (plant_sim/drive_can.c), every frame passed between
// them on a simulated clock; then the emulator alone: its RPDO watchdog, heartbeat consumer,
// torque limit, current-loop lag and SDO server.
#include <gtest/gtest.h>

#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <ios>
#include <cstring>
#include <string>
#include <vector>

#include <linux/can.h>

extern "C" {
#include "bridge.h"
#include "drive_link.h"
}

namespace {

constexpr int64_t MS = 1000000;

class Link : public ::testing::Test {
protected:
    void SetUp() override
    {
        bridge_config_default(&bc);
        dcan_config_default(&dc);
        bridge_init(&b, &bc, 0);
        dcan_init(&d, &dc, 0);
        bridge_link(&b, 1, 0);
    }
    void exchange()
    {
        for (int round = 0; round < 6 && (b.ntx || d.ntx); round++) {
            std::vector<co_frame> to_d(b.tx, b.tx + b.ntx), to_b(d.tx, d.tx + d.ntx);
            b.ntx = d.ntx = 0;
            if (!bridge_alive) to_d.clear();
            for (auto &f : to_d) dcan_frame(&d, &f, now);
            for (auto &f : to_b) {
                bridge_frame(&b, &f, now);
                if (f.id == 0x081) emcys.push_back(f);
            }
        }
    }
    void run(int ms, double force = 0, bool commanding = false)
    {
        for (int i = 0; i < ms; i++) {
            now += MS;
            if (bridge_alive) {
                if (commanding && (now / MS) % 5 == 0) {
                    bridge_command(&b, force, 1, seq++, now);
                    bridge_command_end(&b, now);
                }
                bridge_tick(&b, now);
            }
            dcan_tick(&d, now);
            exchange();
            cart_force = dcan_step(&d, 1e-3);
        }
    }
    bridge_config bc;
    dcan_config dc;
    bridge b;
    dcan d;
    int64_t now = 0, seq = 0;
    bool bridge_alive = true;
    double cart_force = 0;
    std::vector<co_frame> emcys;
};

TEST_F(Link, BridgeBootsTheEmulatorAndCommandsTorque)
{
    run(300);
    ASSERT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(d.sm.state, CIA402_OPERATION_ENABLED);
    EXPECT_EQ(d.mode, CO_MODE_CST);
    EXPECT_EQ(d.nmt, CO_STATE_OPERATIONAL);
    run(50, 12.5, true);
    EXPECT_EQ(d.target, 250);
    EXPECT_NEAR(cart_force, 12.5, 1e-6);  // 50 lag time constants later
    EXPECT_NEAR(bridge_force_actual(&b), 12.5, 1e-9);
    EXPECT_EQ(d.applied_seq, (uint32_t)(seq - 1));  // the last command's sample
    EXPECT_EQ(d.watchdog_trips, 0);
    EXPECT_TRUE(emcys.empty());
}

TEST_F(Link, WatchdogStopsTheDriveWhenTheBridgeDies)
{
    run(300);
    run(50, 10.0, true);
    ASSERT_NEAR(cart_force, 10.0, 1e-6);
    const int64_t died = now;
    bridge_alive = false;
    run(100);
    EXPECT_EQ(d.watchdog_trips, 1);
    // The last RPDO came at `died` at the latest; 20 ms later (one 1 ms tick of ours late at
    // most) the drive has stopped by itself.
    EXPECT_LE(d.last_trip_ns - died, 21 * MS);
    EXPECT_GE(d.last_trip_ns - died, 15 * MS);  // not before the last RPDO's 20 ms ran out
    EXPECT_EQ(d.sm.state, CIA402_QUICK_STOP_ACTIVE);
    EXPECT_EQ(d.target, 0);
    EXPECT_NEAR(cart_force, 0.0, 1e-6);
    ASSERT_EQ(emcys.size(), 1u);
    EXPECT_EQ(emcys[0].data[0] | emcys[0].data[1] << 8, CO_EMCY_RPDO_TIMEOUT);
    // A bridge that comes back re-enables the drive and the torque returns.
    bridge_alive = true;
    run(100, 10.0, true);
    EXPECT_EQ(d.sm.state, CIA402_OPERATION_ENABLED);
    EXPECT_NEAR(cart_force, 10.0, 1e-6);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
}

TEST_F(Link, TorqueLimitIsTheDrivesAndTheBridgeSeesItClip)
{
    bc.scale.max_permille = 32767;  // the bridge would pass 1000 per mille...
    bridge_init(&b, &bc, now);
    bridge_link(&b, 1, now);
    run(300);
    ASSERT_EQ(b.phase, BRIDGE_RUN);
    d.max_torque = 600;  // ...but the drive's own limit is 30 N (changed behind the bridge)
    bridge_command(&b, 50.0, 1, seq++, now);
    bridge_command_end(&b, now);
    exchange();
    // Clipped at the drive, statusword bit 11 in the TPDO: the bridge halted the drive at once.
    EXPECT_EQ(b.phase, BRIDGE_HALTED);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
    EXPECT_NE(std::string(b.reason).find("clips 1000"), std::string::npos) << b.reason;
    EXPECT_EQ(d.target, 0);
    EXPECT_EQ(d.nmt, CO_STATE_STOPPED);
    run(20);
    EXPECT_NEAR(cart_force, 0.0, 1e-6);
}

TEST_F(Link, ConsumerHeartbeatLossStopsTheDrive)
{
    bc.drive_consumer_ms = 250;
    bridge_init(&b, &bc, now);
    bridge_link(&b, 1, now);
    run(300);
    ASSERT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(d.consumer, (127u << 16) | 250u);
    bc.master_node = 0;  // the bridge keeps sending PDOs but no more heartbeats
    b.c.master_node = 0;
    run(400, 5.0, true);
    EXPECT_EQ(d.hb_trips, 1);
    bool hb_emcy = false;
    for (auto &f : emcys) hb_emcy |= (f.data[0] | f.data[1] << 8) == CO_EMCY_HEARTBEAT;
    EXPECT_TRUE(hb_emcy);
}

// The bridge commands the torque with the scale the emulated drive has at power-on: the rig's
// one default (co_scale_default), not two copies of it.
TEST_F(Link, BothEndsStartFromTheRigsScale)
{
    co_scale rig;
    co_scale_default(&rig);
    for (const co_scale *s : {&bc.scale, &dc.scale}) {
        EXPECT_EQ(s->rated_torque, rig.rated_torque);
        EXPECT_EQ(s->force_per_torque, rig.force_per_torque);
        EXPECT_EQ(s->max_permille, rig.max_permille);
    }
}

TEST(DriveEmulator, CurrentLoopIsFirstOrder)
{
    dcan_config c;
    dcan_config_default(&c);
    c.current_lag = 0.002;
    dcan d;
    dcan_init(&d, &c, 0);
    d.sm.state = CIA402_OPERATION_ENABLED;
    d.target = 1000;  // 50 N
    double f = 0;
    for (int i = 0; i < 20; i++) f = dcan_step(&d, 1e-4);  // one time constant
    EXPECT_NEAR(f / 50.0, 1.0 - std::exp(-1.0), 1e-9);
    d.sm.state = CIA402_QUICK_STOP_ACTIVE;  // not enabled: the torque decays to zero
    for (int i = 0; i < 400; i++) f = dcan_step(&d, 1e-4);
    EXPECT_NEAR(f, 0.0, 1e-6);
}

TEST(DriveEmulator, SdoServer)
{
    dcan_config c;
    dcan_config_default(&c);
    dcan d;
    dcan_init(&d, &c, 0);
    ASSERT_EQ(d.ntx, 1);  // the bootup heartbeat
    EXPECT_EQ(d.tx[0].id, 0x701u);
    d.ntx = 0;
    auto ask = [&](co_sdo s) {
        co_frame f;
        co_sdo_encode(&f, 1, &s);
        dcan_frame(&d, &f, 0);
        co_sdo r;
        int n;
        EXPECT_EQ(d.ntx, 1);
        EXPECT_EQ(co_sdo_decode(&d.tx[0], &n, &r), CO_OK);
        d.ntx = 0;
        return r;
    };
    co_sdo r = ask({CO_SDO_DOWNLOAD_REQ, CO_OD_MODES_OF_OPERATION, 0, 1, 10});
    EXPECT_EQ(r.kind, CO_SDO_DOWNLOAD_RESP);
    EXPECT_EQ(d.mode, 10);
    r = ask({CO_SDO_DOWNLOAD_REQ, CO_OD_MODES_OF_OPERATION, 0, 1, 8});  // CSP: not this drive
    EXPECT_EQ(r.kind, CO_SDO_ABORT);
    EXPECT_EQ(r.value, CO_SDO_ABORT_RANGE);
    r = ask({CO_SDO_UPLOAD_REQ, CO_OD_STATUSWORD, 0, 0, 0});
    EXPECT_EQ(r.kind, CO_SDO_UPLOAD_RESP);
    EXPECT_EQ(r.size, 2);
    EXPECT_EQ(r.value, 0x0260u);  // switch on disabled, quick stop bit high, remote
    r = ask({CO_SDO_DOWNLOAD_REQ, CO_OD_STATUSWORD, 0, 2, 0});
    EXPECT_EQ(r.value, CO_SDO_ABORT_READONLY);
    r = ask({CO_SDO_UPLOAD_REQ, 0x7777, 0, 0, 0});
    EXPECT_EQ(r.value, CO_SDO_ABORT_NO_OBJECT);
    // A mapping entry is written only with the count at zero, and only as the link maps it.
    r = ask({CO_SDO_DOWNLOAD_REQ, CO_OD_RPDO1_MAP, 1, 4, co_rpdo1_map[0]});
    EXPECT_EQ(r.value, CO_SDO_ABORT_STATE);
    ask({CO_SDO_DOWNLOAD_REQ, CO_OD_RPDO1_MAP, 0, 1, 0});
    r = ask({CO_SDO_DOWNLOAD_REQ, CO_OD_RPDO1_MAP, 1, 4, 0x60FF0020});  // target velocity
    EXPECT_EQ(r.value, CO_SDO_ABORT_RANGE);
    r = ask({CO_SDO_UPLOAD_REQ, CO_OD_TPDO1_MAP, 2, 0, 0});
    EXPECT_EQ(r.value, co_tpdo1_map[1]);
}

TEST(DriveEmulator, NoProcessDataBeforeNmtStart)
{
    dcan_config c;
    dcan_config_default(&c);
    dcan d;
    dcan_init(&d, &c, 0);
    d.ntx = 0;
    co_frame f;
    co_rpdo1 p = {0x06, 100, 1};
    co_rpdo1_encode(&f, 1, &p);
    dcan_frame(&d, &f, 0);
    co_sync_encode(&f, 1);
    EXPECT_EQ(dcan_frame(&d, &f, 0), 0);  // pre-operational: SYNC ignored, no TPDO
    EXPECT_EQ(d.ntx, 0);
    EXPECT_EQ(d.sm.state, CIA402_SWITCH_ON_DISABLED);
    dcan_tick(&d, 1000 * MS);
    EXPECT_EQ(d.watchdog_trips, 0);  // never armed
}

// The emulator alone, driven frame by frame as a master would: the standard's behaviours a real
// drive has (and that the bridge, not the drive, must notice when another node uses them).
class Emulator : public ::testing::Test {
protected:
    void SetUp() override
    {
        dcan_config_default(&c);
        dcan_init(&d, &c, 0);
        d.ntx = 0;
    }
    void frame(const co_frame &f)
    {
        dcan_frame(&d, &f, now);
    }
    void nmt(co_nmt_cmd cmd)
    {
        co_frame f;
        co_nmt_encode(&f, cmd, 1);
        frame(f);
    }
    co_sdo sdo(co_sdo s)
    {
        d.ntx = 0;
        co_frame f;
        co_sdo_encode(&f, 1, &s);
        frame(f);
        co_sdo r{};
        int n;
        EXPECT_EQ(d.ntx, 1);
        if (d.ntx == 1) {
            EXPECT_EQ(co_sdo_decode(&d.tx[0], &n, &r), CO_OK);
        }
        d.ntx = 0;
        return r;
    }
    // RPDO then SYNC, @p ms later than the last; @return the TPDO that answered, if any.
    bool cycle(uint16_t cw, int16_t torque, uint32_t seq, co_tpdo1 *t = nullptr, int ms = 5)
    {
        now += ms * MS;
        dcan_tick(&d, now);
        d.ntx = 0;
        co_frame f;
        co_rpdo1 p = {cw, torque, seq};
        co_rpdo1_encode(&f, 1, &p);
        frame(f);
        co_sync_encode(&f, (uint8_t)(seq % 240 + 1));
        frame(f);
        for (int i = 0; i < d.ntx; i++) {
            co_tpdo1 tp;
            if (co_tpdo1_decode(&d.tx[i], 1, &tp) == CO_OK) {
                if (t) *t = tp;
                d.ntx = 0;
                return true;
            }
        }
        d.ntx = 0;
        return false;
    }
    void enable()
    {
        sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_MODES_OF_OPERATION, 0, 1, CO_MODE_CST});
        nmt(CO_NMT_START);
        cycle(0x06, 0, 1);
        cycle(0x07, 0, 2);
        cycle(0x0F, 0, 3);
        ASSERT_EQ(d.sm.state, CIA402_OPERATION_ENABLED);
    }
    dcan_config c;
    dcan d;
    int64_t now = 0;
};

TEST_F(Emulator, NmtStopWhileEnabledQuickStopsThenDisables)
{
    for (co_nmt_cmd cmd : {CO_NMT_STOP, CO_NMT_PRE_OPERATIONAL}) {
        SetUp();
        enable();
        cycle(0x0F, 400, 4);
        cycle(0x0F, 400, 5);
        ASSERT_EQ(d.target, 400);
        nmt(cmd);
        EXPECT_EQ(d.sm.state, CIA402_SWITCH_ON_DISABLED) << cmd;  // quick stop, then disabled
        EXPECT_EQ(d.target, 0);
        for (int i = 0; i < 20; i++) dcan_step(&d, 1e-3);
        EXPECT_NEAR(dcan_force(&d), 0.0, 1e-9);
        // No process data now: a SYNC is not answered, an RPDO not applied.
        EXPECT_FALSE(cycle(0x0F, 400, 6));
        EXPECT_EQ(d.target, 0);
        dcan_tick(&d, now + 500 * MS);  // and the watchdog, not fed, stays quiet
        EXPECT_EQ(d.watchdog_trips, 0);
    }
}

TEST_F(Emulator, AbortConnectionOptionCodes)
{
    // 0: no action. The drive holds its torque with nobody in charge: what a master must
    // never leave configured (the bridge reads 0x6007 back).
    enable();
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_ABORT_CONNECTION, 0, 2, 0}).kind, CO_SDO_DOWNLOAD_RESP);
    cycle(0x0F, 300, 4);
    nmt(CO_NMT_STOP);
    EXPECT_EQ(d.sm.state, CIA402_OPERATION_ENABLED);
    EXPECT_EQ(d.target, 300);
    // 1: a fault, with its EMCY; a fault reset clears it (the cause is past).
    SetUp();
    enable();
    sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_ABORT_CONNECTION, 0, 2, CO_ABORT_FAULT});
    d.ntx = 0;
    nmt(CO_NMT_PRE_OPERATIONAL);
    EXPECT_EQ(d.sm.state, CIA402_FAULT);
    EXPECT_EQ(d.sm.error_code, CO_EMCY_COMMUNICATION);
    ASSERT_EQ(d.ntx, 1);
    EXPECT_EQ(d.tx[0].id, 0x081u);
    nmt(CO_NMT_START);
    cycle(0x80, 0, 7);
    EXPECT_EQ(d.sm.state, CIA402_SWITCH_ON_DISABLED);
    // 2: disable voltage. Out of range: 4 and -1 refused.
    SetUp();
    enable();
    sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_ABORT_CONNECTION, 0, 2, CO_ABORT_DISABLE_VOLTAGE});
    nmt(CO_NMT_STOP);
    EXPECT_EQ(d.sm.state, CIA402_SWITCH_ON_DISABLED);
    nmt(CO_NMT_PRE_OPERATIONAL);
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_ABORT_CONNECTION, 0, 2, 4}).value, CO_SDO_ABORT_RANGE);
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_ABORT_CONNECTION, 0, 2, 0xFFFF}).value,
              CO_SDO_ABORT_RANGE);
}

TEST_F(Emulator, OnlyAnRpdoASyncAppliedFeedsTheWatchdog)
{
    enable();
    const int64_t t0 = now;
    // RPDOs every 5 ms, but no SYNC: nothing is applied, and the 20 ms watchdog runs out.
    for (int i = 0; i < 10; i++) {
        now += 5 * MS;
        co_frame f;
        co_rpdo1 p = {0x0F, 100, 50u + i};
        co_rpdo1_encode(&f, 1, &p);
        frame(f);
        dcan_tick(&d, now);
    }
    EXPECT_EQ(d.watchdog_trips, 1);
    // Fed last at t0: the first 5 ms tick past its 20 ms.
    EXPECT_EQ(d.last_trip_ns - t0, 25 * MS);
    // SYNCs alone (no new RPDO) apply the last one again but do not feed it either.
    SetUp();
    enable();
    cycle(0x0F, 100, 4);
    for (int i = 0; i < 6; i++) {
        now += 5 * MS;
        co_frame f;
        co_sync_encode(&f, 1);
        frame(f);
        dcan_tick(&d, now);
    }
    EXPECT_EQ(d.watchdog_trips, 1);
}

TEST_F(Emulator, StatuswordBit11WhileTheTorqueIsClipped)
{
    enable();
    sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_MAX_TORQUE, 0, 2, 600});
    co_tpdo1 t;
    ASSERT_TRUE(cycle(0x0F, 800, 4, &t));
    ASSERT_TRUE(cycle(0x0F, 800, 5, &t));
    EXPECT_EQ(d.target, 600);
    EXPECT_TRUE(t.statusword & CIA402_SW_LIMIT);
    EXPECT_EQ(cia402_state_from_statusword(t.statusword), CIA402_OPERATION_ENABLED);
    ASSERT_TRUE(cycle(0x0F, -500, 6, &t));
    EXPECT_FALSE(t.statusword & CIA402_SW_LIMIT);
    EXPECT_EQ(d.target, -500);
}

TEST_F(Emulator, SdoTransfersTheStandardWay)
{
    // Wrong length, a missing sub-index, a missing object, a read-only object.
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_MODES_OF_OPERATION, 0, 2, 10}).value,
              CO_SDO_ABORT_LENGTH);
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_MAX_TORQUE, 0, 4, 500}).value, CO_SDO_ABORT_LENGTH);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_IDENTITY, 5, 0, 0}).value, CO_SDO_ABORT_SUB);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_MODES_OF_OPERATION, 1, 0, 0}).value, CO_SDO_ABORT_SUB);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, 0x6078, 0, 0, 0}).value, CO_SDO_ABORT_NO_OBJECT);
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_RATED_TORQUE, 0, 4, 1000}).value,
              CO_SDO_ABORT_READONLY);
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_IDENTITY, 2, 4, 1}).value, CO_SDO_ABORT_READONLY);
    // The communication objects a master reads: identity, SYNC, cycle period, EMCY.
    co_sdo r = sdo({CO_SDO_UPLOAD_REQ, CO_OD_IDENTITY, 0, 0, 0});
    EXPECT_EQ(r.kind, CO_SDO_UPLOAD_RESP);
    EXPECT_EQ(r.size, 1);
    EXPECT_EQ(r.value, 4u);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_IDENTITY, 2, 0, 0}).value, 0x402u);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_SYNC_COB_ID, 0, 0, 0}).value, 0x80u);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_EMCY_COB_ID, 0, 0, 0}).value, 0x81u);
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_CYCLE_PERIOD, 0, 4, 5000}).kind, CO_SDO_DOWNLOAD_RESP);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_CYCLE_PERIOD, 0, 0, 0}).value, 5000u);
    EXPECT_EQ(sdo({CO_SDO_DOWNLOAD_REQ, CO_OD_SYNC_COB_ID, 0, 4, 0x40000080u}).value,
              CO_SDO_ABORT_RANGE);  // a SYNC producer: not this drive
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_ABORT_CONNECTION, 0, 0, 0}).value,
              (uint32_t)CO_ABORT_QUICK_STOP);
    EXPECT_EQ(sdo({CO_SDO_UPLOAD_REQ, CO_OD_SYNC_OVERFLOW, 0, 0, 0}).value, 240u);
    // Every row of the dictionary answers an upload with its own size.
    for (size_t i = 0; i < dcan_object_count(); i++) {
        uint16_t index;
        uint8_t sub, size;
        int writable;
        ASSERT_EQ(dcan_object(i, &index, &sub, &size, &writable), 0);
        r = sdo({CO_SDO_UPLOAD_REQ, index, sub, 0, 0});
        EXPECT_EQ(r.kind, CO_SDO_UPLOAD_RESP) << std::hex << index << ":" << (int)sub;
        EXPECT_EQ(r.size, size) << std::hex << index << ":" << (int)sub;
    }
    EXPECT_EQ(dcan_object(dcan_object_count(), nullptr, nullptr, nullptr, nullptr), -1);
}

TEST_F(Emulator, StoppedServesNoSdo)
{
    nmt(CO_NMT_STOP);
    d.ntx = 0;
    co_frame f;
    co_sdo s = {CO_SDO_UPLOAD_REQ, CO_OD_STATUSWORD, 0, 0, 0};
    co_sdo_encode(&f, 1, &s);
    frame(f);
    EXPECT_EQ(d.ntx, 0);
}

// dcan_link_service's socket loop, on a datagram socket pair that carries struct can_frame as a CAN_RAW
// socket does: several SYNCs in one call (a guest that stalled the emulator), the awaited one not
// the last.
class Service : public ::testing::Test {
protected:
    void SetUp() override
    {
        ASSERT_EQ(socketpair(AF_UNIX, SOCK_SEQPACKET | SOCK_NONBLOCK, 0, sv), 0);
        dcan_config c;
        dcan_config_default(&c);
        dcan_init(&d, &c, 0);
        cansock_init(&sock);
        sock.fd = sv[0];
        co_frame f;
        co_nmt_encode(&f, CO_NMT_START, 1);
        send(f);
        dcan_link_service(&d, &sock, 0, 0, nullptr);
        drain();
    }
    void TearDown() override
    {
        cansock_close(&sock);
        close(sv[1]);
    }
    void send(const co_frame &f)
    {
        can_frame cf;
        std::memset(&cf, 0, sizeof cf);
        cf.can_id = f.id;
        cf.len = f.len;
        std::memcpy(cf.data, f.data, f.len);
        ASSERT_EQ(write(sv[1], &cf, sizeof cf), (ssize_t)sizeof cf);
    }
    void cycle(uint32_t seq)
    {
        co_frame f;
        co_rpdo1 p = {0x06, 0, seq};
        co_rpdo1_encode(&f, 1, &p);
        send(f);
        co_sync_encode(&f, (uint8_t)(seq % 240 + 1));
        send(f);
    }
    // The TPDOs the emulator sent back, by the sample sequence each echoes.
    std::vector<int> drain()
    {
        std::vector<int> echoes;
        can_frame cf;
        while (read(sv[1], &cf, sizeof cf) == (ssize_t)sizeof cf)
            if (cf.can_id == 0x181) echoes.push_back(cf.data[7]);
        return echoes;
    }
    int sv[2] = {-1, -1};
    dcan d;
    can_socket sock;
};

TEST_F(Service, EverySyncOfABatchIsSeenNotOnlyTheLast)
{
    cycle(41);
    cycle(42);
    cycle(43);
    int seen = 0;
    EXPECT_EQ(dcan_link_service(&d, &sock, MS, 42, &seen), 3);
    EXPECT_EQ(seen, 1);  // the second of three
    EXPECT_EQ(d.applied_seq, 43u);
    EXPECT_EQ(drain(), (std::vector<int>{41, 42, 43}));  // each SYNC answered by its TPDO
    cycle(44);
    EXPECT_EQ(dcan_link_service(&d, &sock, 2 * MS, 45, &seen), 1);
    EXPECT_EQ(seen, 1);  // left as it was: the caller resets it per awaited sample
    seen = 0;
    EXPECT_EQ(dcan_link_service(&d, &sock, 3 * MS, 45, &seen), 0);
    EXPECT_EQ(seen, 0);
}

}  // namespace
