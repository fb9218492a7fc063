// The bridge's logic (daemon/canbridge/bridge.c) against a drive made of the CiA 402 library,
// frame by frame on a simulated bus and clock: boot, commands, the hold after commands stop,
// and each fault (heartbeat, EMCY, bus-off, error passive, link down, SDO abort) with its
// recovery. The bus in the guest kernel (tests/can/test_can_guest.py) runs the real sockets.
#include <gtest/gtest.h>

#include <linux/can/error.h>

#include <vector>

extern "C" {
#include "bridge.h"
#include "pendulum_drive_status_t.h"
}

namespace {

constexpr int64_t MS = 1000000;

// A drive that answers as the emulator does: SDO downloads acknowledged (or aborted for
// one index), NMT, RPDO stored and applied at SYNC, TPDO after SYNC, heartbeat every 100 ms.
struct Drive {
    cia402_drive d;
    co_nmt_state nmt = CO_STATE_PRE_OPERATIONAL;
    co_rpdo1 rpdo = {0, 0, 0};
    int16_t torque = 0;
    int heartbeat = 1;  // 0: silent
    uint16_t abort_index = 0;
    std::vector<co_sdo> written;
    int64_t next_hb = 0;

    Drive() { cia402_drive_init(&d); cia402_drive_step(&d); }

    void rx(const co_frame &f, std::vector<co_frame> &out)
    {
        co_nmt_cmd cmd;
        int node;
        uint8_t counter;
        co_sdo s;
        if (co_nmt_decode(&f, &cmd, &node) == CO_OK) {
            if (cmd == CO_NMT_START) nmt = CO_STATE_OPERATIONAL;
            if (cmd == CO_NMT_PRE_OPERATIONAL) nmt = CO_STATE_PRE_OPERATIONAL;
        } else if (co_sdo_decode(&f, &node, &s) == CO_OK && s.kind == CO_SDO_DOWNLOAD_REQ) {
            written.push_back(s);
            co_sdo r = {s.index == abort_index ? CO_SDO_ABORT : CO_SDO_DOWNLOAD_RESP, s.index,
                        s.sub, 0, s.index == abort_index ? CO_SDO_ABORT_NO_OBJECT : 0};
            co_frame o;
            co_sdo_encode(&o, 1, &r);
            out.push_back(o);
        } else if (nmt == CO_STATE_OPERATIONAL && co_rpdo1_decode(&f, 1, &rpdo) == CO_OK) {
        } else if (co_sync_decode(&f, &counter) == CO_OK && nmt == CO_STATE_OPERATIONAL) {
            cia402_drive_controlword(&d, rpdo.controlword);
            cia402_drive_step(&d);
            torque = cia402_drive_torque_enabled(&d) ? rpdo.target_torque : 0;
            co_tpdo1 t = {cia402_drive_statusword(&d), torque, d.error_code, CO_MODE_CST,
                          (uint8_t)rpdo.sample_seq};
            co_frame o;
            co_tpdo1_encode(&o, 1, &t);
            out.push_back(o);
        }
    }
    void tick(int64_t now, std::vector<co_frame> &out)
    {
        if (heartbeat && now >= next_hb) {
            co_frame o;
            co_heartbeat_encode(&o, 1, nmt);
            out.push_back(o);
            next_hb = now + 100 * MS;
        }
    }
};

class Bridge : public ::testing::Test {
protected:
    void SetUp() override
    {
        bridge_config_default(&c);
        bridge_init(&b, &c, 0);
    }
    // Moves the frames the bridge queued to the drive, and the drive's back, in bus order.
    void exchange()
    {
        for (int round = 0; round < 4; round++) {
            std::vector<co_frame> to_drive(b.tx, b.tx + b.ntx);
            sent.insert(sent.end(), to_drive.begin(), to_drive.end());
            b.ntx = 0;
            std::vector<co_frame> back;
            if (link) for (auto &f : to_drive) drive.rx(f, back);
            if (link) drive.tick(now, back);
            for (auto &f : back) bridge_frame(&b, &f, now);
            if (!b.ntx && back.empty()) break;
        }
    }
    // Runs @p ms of time in 1 ms steps, with a force command every 5 ms while @p commanding.
    void run(int ms, double force = 0.0, bool commanding = false)
    {
        for (int i = 0; i < ms; i++) {
            now += MS;
            if (commanding && (now / MS) % 5 == 0) bridge_command(&b, force, 1, seq++, now);
            bridge_tick(&b, now);
            exchange();
        }
    }
    void boot()
    {
        bridge_link(&b, 1, now);
        run(200);
        ASSERT_EQ(b.phase, BRIDGE_RUN) << bridge_phase_name(b.phase);
        ASSERT_EQ(b.fault, BRIDGE_FAULT_OK);
    }
    bridge_config c;
    bridge b;
    Drive drive;
    int64_t now = 0;
    int64_t seq = 100;
    bool link = true;
    std::vector<co_frame> sent;
};

TEST(BridgeEnums, AreTheMessageConstants)
{
    EXPECT_EQ(BRIDGE_BUS_ACTIVE, PENDULUM_DRIVE_STATUS_T_BUS_ACTIVE);
    EXPECT_EQ(BRIDGE_BUS_WARNING, PENDULUM_DRIVE_STATUS_T_BUS_WARNING);
    EXPECT_EQ(BRIDGE_BUS_PASSIVE, PENDULUM_DRIVE_STATUS_T_BUS_PASSIVE);
    EXPECT_EQ(BRIDGE_BUS_OFF, PENDULUM_DRIVE_STATUS_T_BUS_OFF);
    EXPECT_EQ(BRIDGE_BUS_DOWN, PENDULUM_DRIVE_STATUS_T_BUS_DOWN);
    EXPECT_EQ(BRIDGE_FAULT_OK, PENDULUM_DRIVE_STATUS_T_LINK_OK);
    EXPECT_EQ(BRIDGE_FAULT_BOOT, PENDULUM_DRIVE_STATUS_T_LINK_BOOT);
    EXPECT_EQ(BRIDGE_FAULT_BUS_OFF, PENDULUM_DRIVE_STATUS_T_LINK_BUS_OFF);
    EXPECT_EQ(BRIDGE_FAULT_DOWN, PENDULUM_DRIVE_STATUS_T_LINK_DOWN);
    EXPECT_EQ(BRIDGE_FAULT_HEARTBEAT, PENDULUM_DRIVE_STATUS_T_LINK_HEARTBEAT);
    EXPECT_EQ(BRIDGE_FAULT_EMCY, PENDULUM_DRIVE_STATUS_T_LINK_EMCY);
    EXPECT_EQ(BRIDGE_FAULT_SDO, PENDULUM_DRIVE_STATUS_T_LINK_SDO);
}

TEST(BridgeConfig, Checks)
{
    bridge_config c;
    bridge_config_default(&c);
    const char *key = nullptr;
    EXPECT_EQ(bridge_config_check(&c, &key), nullptr);
    bridge_config d = c;
    d.master_node = d.node;
    EXPECT_NE(bridge_config_check(&d, &key), nullptr);
    EXPECT_STREQ(key, "can.master_node");
    d = c;
    d.zero_after = 0.3;
    EXPECT_NE(bridge_config_check(&d, &key), nullptr);
    EXPECT_STREQ(key, "bridge.zero_after");
    d = c;
    d.hb_timeout = 0.1;  // the heartbeat period itself
    EXPECT_NE(bridge_config_check(&d, &key), nullptr);
    d = c;
    d.drive_watchdog_ms = 9;  // under two 5 ms periods
    EXPECT_NE(bridge_config_check(&d, &key), nullptr);
    EXPECT_STREQ(key, "drive.watchdog_ms");
    d = c;
    d.drive_consumer_ms = 50;  // under the bridge's 100 ms heartbeat
    EXPECT_NE(bridge_config_check(&d, &key), nullptr);
}

TEST_F(Bridge, DownUntilTheLinkIsUp)
{
    run(50);
    EXPECT_EQ(b.phase, BRIDGE_LINK_DOWN);
    EXPECT_EQ(b.bus, BRIDGE_BUS_DOWN);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    EXPECT_TRUE(sent.empty());  // nothing is sent on an absent link
}

TEST_F(Bridge, BootWritesTheMappingAndModeThenEnables)
{
    bridge_link(&b, 1, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_BOOT);
    EXPECT_NE(bridge_reported_state(&b), CIA402_FAULT);  // booting is no fault
    boot();
    // The first frame is NMT pre-operational, then only SDOs until NMT start.
    ASSERT_FALSE(sent.empty());
    EXPECT_EQ(sent[0].id, 0x000u);
    EXPECT_EQ(sent[0].data[0], CO_NMT_PRE_OPERATIONAL);
    ASSERT_EQ((int)drive.written.size(), b.n_sdo);
    bool mode = false;
    std::vector<uint32_t> rmap, tmap;
    for (auto &s : drive.written) {
        if (s.index == CO_OD_MODES_OF_OPERATION) mode = s.value == CO_MODE_CST && s.size == 1;
        if (s.index == CO_OD_RPDO1_MAP && s.sub > 0) rmap.push_back(s.value);
        if (s.index == CO_OD_TPDO1_MAP && s.sub > 0) tmap.push_back(s.value);
    }
    EXPECT_TRUE(mode);
    EXPECT_EQ(rmap, std::vector<uint32_t>(co_rpdo1_map, co_rpdo1_map + CO_RPDO1_NMAP));
    EXPECT_EQ(tmap, std::vector<uint32_t>(co_tpdo1_map, co_tpdo1_map + CO_TPDO1_NMAP));
    // The last SDO is followed by NMT start.
    EXPECT_EQ(drive.nmt, CO_STATE_OPERATIONAL);
    EXPECT_EQ(drive.d.state, CIA402_OPERATION_ENABLED);
    EXPECT_EQ(b.recoveries, 0);  // the first enable is no recovery
    EXPECT_EQ(b.torque_target, 0);
}

TEST_F(Bridge, EachCommandIsRpdoThenSync)
{
    boot();
    sent.clear();
    now += MS;
    bridge_command(&b, 10.0, 1, 0x123456789LL, now);
    ASSERT_EQ(b.ntx, 2);
    co_rpdo1 p;
    ASSERT_EQ(co_rpdo1_decode(&b.tx[0], 1, &p), CO_OK);
    EXPECT_EQ(p.controlword, CIA402_CW_ENABLE_OPERATION);
    EXPECT_EQ(p.target_torque, 200);  // 10 N at 0.05 N per mille
    EXPECT_EQ(p.sample_seq, 0x23456789u);  // low 32 bits
    EXPECT_EQ(b.tx[1].id, CO_ID_SYNC);
    exchange();
    EXPECT_EQ(drive.torque, 200);
    EXPECT_EQ(b.torque_actual, 200);
    EXPECT_DOUBLE_EQ(bridge_force_actual(&b), 10.0);
    // Disabled commands send zero; a force beyond the limit is clipped and counted.
    bridge_command(&b, 10.0, 0, 1, now);
    co_rpdo1_decode(&b.tx[0], 1, &p);
    EXPECT_EQ(p.target_torque, 0);
    exchange();
    bridge_command(&b, 1000.0, 1, 2, now);
    co_rpdo1_decode(&b.tx[0], 1, &p);
    EXPECT_EQ(p.target_torque, 900);
    EXPECT_EQ(b.saturated, 1);
}

TEST_F(Bridge, CommandsDriveTheSyncAndTheTimerFillsIn)
{
    boot();
    run(10, 5.0, true);
    sent.clear();
    run(100, 5.0, true);  // 20 commands in 100 ms
    int syncs = 0;
    for (auto &f : sent) syncs += f.id == CO_ID_SYNC;
    EXPECT_EQ(syncs, 20);  // one SYNC per command, none from the timer in between
    sent.clear();
    run(100);  // no commands: the timer's SYNC every 5 ms, after 7.5 ms
    syncs = 0;
    for (auto &f : sent) syncs += f.id == CO_ID_SYNC;
    EXPECT_GE(syncs, 19);
    EXPECT_LE(syncs, 20);
}

TEST_F(Bridge, HoldThenZeroThenQuickStopThenBack)
{
    boot();
    run(20, 5.0, true);
    EXPECT_EQ(drive.torque, 100);
    run(45);  // under zero_after (50 ms) since the last command: the torque is held
    EXPECT_EQ(drive.torque, 100);
    run(20);  // past it
    EXPECT_EQ(drive.torque, 0);
    EXPECT_EQ(drive.d.state, CIA402_OPERATION_ENABLED);
    run(150);  // past quick_stop_after (200 ms)
    EXPECT_EQ(drive.d.state, CIA402_QUICK_STOP_ACTIVE);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);  // stopping for want of commands is no fault
    run(40, 5.0, true);  // commands again: re-enabled through SOD
    EXPECT_EQ(drive.d.state, CIA402_OPERATION_ENABLED);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(drive.torque, 100);
}

TEST_F(Bridge, LockstepSyncsOnlyOnCommands)
{
    c.lockstep = 1;
    bridge_init(&b, &c, now);
    boot();  // the timer's SYNCs bring it up before the first command
    run(20, 5.0, true);
    sent.clear();
    run(50);
    for (auto &f : sent) EXPECT_NE(f.id, CO_ID_SYNC);
}

TEST_F(Bridge, MissingHeartbeatIsAFaultUntilTheDriveIsBack)
{
    boot();
    drive.heartbeat = 0;
    run(300, 5.0, true);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_HEARTBEAT);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    EXPECT_EQ(b.torque_target, 0);  // the force is cut
    EXPECT_EQ(drive.torque, 0);
    drive.heartbeat = 1;
    drive.next_hb = 0;
    run(100, 5.0, true);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(b.recoveries, 1);
    EXPECT_EQ(drive.torque, 100);
}

TEST_F(Bridge, EmcyWithAnErrorCutsAndRecovers)
{
    boot();
    run(20, 5.0, true);
    co_emcy e = {CO_EMCY_OVERCURRENT, 0x01, {0}};
    co_frame f;
    co_emcy_encode(&f, 1, &e);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_EMCY);
    EXPECT_EQ(b.emcy_code, CO_EMCY_OVERCURRENT);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    run(5, 5.0, true);
    EXPECT_NE(drive.d.state, CIA402_OPERATION_ENABLED);  // disabled at the drive as well
    run(40, 5.0, true);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
    EXPECT_EQ(b.recoveries, 1);
    EXPECT_EQ(drive.torque, 100);
    // An EMCY "error reset" (code 0) is no fault.
    e = {CO_EMCY_NO_ERROR, 0, {0}};
    co_emcy_encode(&f, 1, &e);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
    EXPECT_EQ(b.emcy_count, 2);
}

TEST_F(Bridge, DriveFaultIsReportedAndReset)
{
    boot();
    run(20, 5.0, true);
    cia402_drive_fault(&drive.d, 0x2310);
    run(5, 5.0, true);
    EXPECT_EQ(b.state, CIA402_FAULT);
    EXPECT_EQ(b.error_code, 0x2310);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    run(50, 5.0, true);
    EXPECT_EQ(drive.d.state, CIA402_FAULT);  // the cause is still there: resets do nothing
    cia402_drive_fault_clear(&drive.d);
    run(50, 5.0, true);
    EXPECT_EQ(drive.d.state, CIA402_OPERATION_ENABLED);  // the bridge's fault reset worked
    EXPECT_EQ(b.phase, BRIDGE_RUN);
}

TEST_F(Bridge, ErrorPassiveWarnsBusOffCutsAndRecovers)
{
    boot();
    run(20, 5.0, true);
    uint8_t d[8] = {0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0};
    bridge_error_frame(&b, CAN_ERR_CRTL, d, now);
    EXPECT_EQ(b.bus, BRIDGE_BUS_PASSIVE);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);  // a warning only
    run(20, 5.0, true);
    EXPECT_EQ(drive.torque, 100);
    d[1] = CAN_ERR_CRTL_ACTIVE;
    bridge_error_frame(&b, CAN_ERR_CRTL, d, now);
    EXPECT_EQ(b.bus, BRIDGE_BUS_ACTIVE);

    uint8_t z[8] = {0};
    bridge_error_frame(&b, CAN_ERR_BUSOFF, z, now);
    EXPECT_EQ(b.bus, BRIDGE_BUS_OFF);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_BUS_OFF);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    sent.clear();
    run(150, 5.0, true);  // inside bus_off_hold (200 ms): the controller sends nothing
    for (auto &f : sent) EXPECT_NE(f.id, CO_ID_SYNC);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_BUS_OFF);
    run(200, 5.0, true);  // a heartbeat after the hold: the bus is back, the drive re-enabled
    EXPECT_EQ(b.bus, BRIDGE_BUS_ACTIVE);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
    EXPECT_EQ(b.recoveries, 1);
    EXPECT_EQ(drive.torque, 100);
    EXPECT_EQ(b.error_frames, 3);
}

TEST_F(Bridge, BusOffEndsAtOnceOnARestart)
{
    boot();
    uint8_t z[8] = {0};
    bridge_error_frame(&b, CAN_ERR_BUSOFF, z, now);
    bridge_error_frame(&b, CAN_ERR_RESTARTED, z, now + MS);
    EXPECT_EQ(b.bus, BRIDGE_BUS_ACTIVE);
    run(30, 5.0, true);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
}

TEST_F(Bridge, LinkDownAndUpBootsAgain)
{
    boot();
    run(20, 5.0, true);
    size_t writes = drive.written.size();
    link = false;
    bridge_link(&b, 0, now);
    EXPECT_EQ(b.bus, BRIDGE_BUS_DOWN);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_DOWN);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    sent.clear();
    run(100, 5.0, true);
    EXPECT_TRUE(sent.empty());
    link = true;
    bridge_link(&b, 1, now);
    run(200, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
    EXPECT_EQ(drive.written.size(), 2 * writes);  // configured again
}

TEST_F(Bridge, SdoAbortRetriesTheBoot)
{
    drive.abort_index = CO_OD_WATCHDOG_TIME;
    bridge_link(&b, 1, now);
    run(300);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_SDO);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    EXPECT_EQ(b.phase, BRIDGE_SDO);
    drive.abort_index = 0;
    run(1200);  // boot_retry is 1 s
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
}

TEST_F(Bridge, UnansweredSdoIsSentAgainThenFails)
{
    link = false;  // frames go nowhere, but the interface is up
    bridge_link(&b, 1, now);
    run(350);  // three sends 100 ms apart
    int sdos = 0;
    for (auto &f : sent) sdos += f.id == 0x601u;
    EXPECT_EQ(sdos, 3);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_SDO);
}

TEST_F(Bridge, DriveRestartIsBootedAgain)
{
    boot();
    size_t writes = drive.written.size();
    drive = Drive();  // power cycle: bootup heartbeat, pre-operational, forgotten mapping
    co_frame f;
    co_heartbeat_encode(&f, 1, CO_STATE_BOOTUP);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.phase, BRIDGE_SDO);
    run(200);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(drive.written.size(), writes);
}

TEST_F(Bridge, BadFramesAreCounted)
{
    boot();
    co_frame f = {0x181, 3, {0}};  // a short TPDO
    int64_t bad = b.frames_bad;
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.frames_bad, bad + 1);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    f = {0x182, 8, {0}};  // another node's: not ours, not bad
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.frames_bad, bad + 1);
}

}  // namespace
