// The bridge's logic (daemon/canbridge/bridge.c) against a drive made of the CiA 402 library,
// frame by frame on a simulated bus and clock: boot, commands, the hold after commands stop,
// and each fault (heartbeat, EMCY, bus-off, error passive, link down, SDO abort) with its
// recovery. The bus in the guest kernel (tests/can/test_can_guest.py) runs the real sockets.
#include <gtest/gtest.h>

#include <linux/can/error.h>

#include <map>
#include <string>
#include <vector>

extern "C" {
#include "bridge.h"
#include "pendulum_drive_status_t.h"
}

namespace {

constexpr int64_t MS = 1000000;

// A drive that answers as a real one does: SDO downloads stored (or aborted for one index) and
// uploaded back, NMT, RPDO stored and applied at SYNC, TPDO after SYNC, heartbeat every 100 ms.
// Its knobs let a test make it lie or misbehave the ways the bridge must notice.
struct Drive {
    cia402_drive d;
    co_nmt_state nmt = CO_STATE_PRE_OPERATIONAL;
    co_rpdo1 rpdo = {0, 0, 0};
    int16_t torque = 0;
    int heartbeat = 1;      // 0: silent
    int tpdos = 1;          // 0: no TPDO at SYNC
    uint16_t abort_index = 0;
    std::vector<co_sdo> written;
    std::vector<co_sdo> read;
    std::map<uint32_t, uint32_t> od;  // index << 8 | sub -> value
    int64_t next_hb = 0;
    // Misbehaviours: a torque of its own (the lag of a slow current loop), an echo or a mode
    // that is not what was sent, statusword bits added.
    double torque_scale = 1.0;
    int echo_offset = 0;
    int8_t mode_display = CO_MODE_CST;
    uint16_t sw_extra = 0;
    int sw_state = -1;      // a state its TPDO claims, whatever it is in (-1: the true one)
    int frozen = 0;         // a stalled drive: its torque does not move

    Drive() { cia402_drive_init(&d); cia402_drive_step(&d); }

    static uint32_t key(uint16_t index, uint8_t sub) { return (uint32_t)index << 8 | sub; }
    void answer(const co_sdo &r, std::vector<co_frame> &out)
    {
        co_frame o;
        co_sdo_encode(&o, 1, &r);
        out.push_back(o);
    }
    void rx(const co_frame &f, std::vector<co_frame> &out)
    {
        co_nmt_cmd cmd;
        int node;
        uint8_t counter;
        co_sdo s;
        if (co_nmt_decode(&f, &cmd, &node) == CO_OK) {
            if (cmd == CO_NMT_START) nmt = CO_STATE_OPERATIONAL;
            if (cmd == CO_NMT_PRE_OPERATIONAL) nmt = CO_STATE_PRE_OPERATIONAL;
            if (cmd == CO_NMT_STOP) nmt = CO_STATE_STOPPED;
            if (nmt != CO_STATE_OPERATIONAL && cia402_drive_torque_enabled(&d)) {
                cia402_drive_quick_stop(&d);  // the abort connection reaction (0x6007 = 3)
                cia402_drive_controlword(&d, CIA402_CW_DISABLE_VOLTAGE);
                torque = 0;
            }
        } else if (nmt != CO_STATE_STOPPED && co_sdo_decode(&f, &node, &s) == CO_OK &&
                   s.kind == CO_SDO_DOWNLOAD_REQ) {
            written.push_back(s);
            const bool abort = s.index == abort_index;
            if (!abort) od[key(s.index, s.sub)] = s.value;
            answer({abort ? CO_SDO_ABORT : CO_SDO_DOWNLOAD_RESP, s.index, s.sub, 0,
                    abort ? CO_SDO_ABORT_NO_OBJECT : 0}, out);
        } else if (nmt != CO_STATE_STOPPED && co_sdo_decode(&f, &node, &s) == CO_OK &&
                   s.kind == CO_SDO_UPLOAD_REQ) {
            read.push_back(s);
            auto it = od.find(key(s.index, s.sub));
            if (it == od.end())
                answer({CO_SDO_ABORT, s.index, s.sub, 0, CO_SDO_ABORT_NO_OBJECT}, out);
            else
                answer({CO_SDO_UPLOAD_RESP, s.index, s.sub, 4, it->second}, out);
        } else if (nmt == CO_STATE_OPERATIONAL && co_rpdo1_decode(&f, 1, &rpdo) == CO_OK) {
        } else if (co_sync_decode(&f, &counter) == CO_OK && nmt == CO_STATE_OPERATIONAL) {
            const int16_t was = torque;
            cia402_drive_controlword(&d, rpdo.controlword);
            cia402_drive_step(&d);
            if (!frozen)
                torque = cia402_drive_torque_enabled(&d)
                             ? (int16_t)(rpdo.target_torque * torque_scale)
                             : 0;
            if (!tpdos) return;
            // The torque actual at this SYNC: the one the last SYNC set (a fast current loop).
            uint16_t sw = cia402_drive_statusword(&d);
            if (sw_state >= 0) sw = cia402_statusword_bits((cia402_state)sw_state) | CIA402_SW_VOLTAGE;
            co_tpdo1 t = {(uint16_t)(sw | sw_extra), was, d.error_code,
                          mode_display, (uint8_t)(rpdo.sample_seq + echo_offset)};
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
    // A frame from another node on the bus: the drive hears it, and so does the bridge.
    void foreign(const co_frame &f)
    {
        std::vector<co_frame> back;
        if (link) drive.rx(f, back);
        bridge_frame(&b, &f, now);
        for (auto &r : back) bridge_frame(&b, &r, now);
        exchange();
    }
    void command(double force)
    {
        bridge_command(&b, force, 1, seq++, now);
        bridge_command_end(&b, now);
    }
    // Runs @p ms of time in 1 ms steps, with a force command every 5 ms while @p commanding.
    void run(int ms, double force = 0.0, bool commanding = false)
    {
        for (int i = 0; i < ms; i++) {
            now += MS;
            if (commanding && (now / MS) % 5 == 0) command(force);
            bridge_tick(&b, now);
            exchange();
        }
    }
    void boot()
    {
        bridge_link(&b, 1, now);
        run(200);
        ASSERT_EQ(b.phase, BRIDGE_RUN) << bridge_phase_name(b.phase) << " " << b.reason;
        ASSERT_EQ(b.fault, BRIDGE_FAULT_OK);
    }
    // Runs until the bridge is HALTED (at most @p ms, commanding @p force): the time it took.
    int64_t until_halted(int ms, double force = 5.0)
    {
        const int64_t t0 = now;
        for (int i = 0; i < ms && b.phase != BRIDGE_HALTED; i++) run(1, force, true);
        return now - t0;
    }
    // The drive as the safe state leaves it: disabled, NMT stopped, no torque.
    void expect_safe()
    {
        EXPECT_EQ(b.phase, BRIDGE_HALTED);
        EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
        EXPECT_TRUE(bridge_fault_latches(b.fault)) << bridge_fault_name(b.fault);
        EXPECT_EQ(drive.nmt, CO_STATE_STOPPED);
        EXPECT_EQ(drive.d.state, CIA402_SWITCH_ON_DISABLED);
        EXPECT_EQ(drive.torque, 0);
        EXPECT_EQ(b.torque_target, 0);
    }
    int count(uint32_t id, size_t from = 0)
    {
        int n = 0;
        for (size_t i = from; i < sent.size(); i++) n += sent[i].id == id;
        return n;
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
    EXPECT_EQ(BRIDGE_FAULT_DRIVE, PENDULUM_DRIVE_STATUS_T_LINK_DRIVE);
    EXPECT_EQ(BRIDGE_FAULT_NMT, PENDULUM_DRIVE_STATUS_T_LINK_NMT);
    EXPECT_EQ(BRIDGE_FAULT_REBOOT, PENDULUM_DRIVE_STATUS_T_LINK_REBOOT);
    EXPECT_EQ(BRIDGE_FAULT_TPDO_MISSING, PENDULUM_DRIVE_STATUS_T_LINK_TPDO_MISSING);
    EXPECT_EQ(BRIDGE_FAULT_MISMATCH, PENDULUM_DRIVE_STATUS_T_LINK_MISMATCH);
    EXPECT_EQ(BRIDGE_FAULT_INTRUSION, PENDULUM_DRIVE_STATUS_T_LINK_INTRUSION);
    EXPECT_EQ(BRIDGE_FAULT_CONFIG, PENDULUM_DRIVE_STATUS_T_LINK_CONFIG);
    EXPECT_EQ(BRIDGE_FAULT_WATCHDOG, PENDULUM_DRIVE_STATUS_T_LINK_WATCHDOG);
    EXPECT_EQ(BRIDGE_LINK_DOWN, PENDULUM_DRIVE_STATUS_T_PHASE_LINK_DOWN);
    EXPECT_EQ(BRIDGE_SDO, PENDULUM_DRIVE_STATUS_T_PHASE_SDO);
    EXPECT_EQ(BRIDGE_ENABLE, PENDULUM_DRIVE_STATUS_T_PHASE_ENABLE);
    EXPECT_EQ(BRIDGE_RUN, PENDULUM_DRIVE_STATUS_T_PHASE_RUN);
    EXPECT_EQ(BRIDGE_HALTED, PENDULUM_DRIVE_STATUS_T_PHASE_HALTED);
    EXPECT_EQ(BRIDGE_WARN_NONE, PENDULUM_DRIVE_STATUS_T_WARN_NONE);
    EXPECT_EQ(BRIDGE_WARN_SDO_READ, PENDULUM_DRIVE_STATUS_T_WARN_SDO_READ);
    EXPECT_EQ(BRIDGE_WARN_INTRUSION, PENDULUM_DRIVE_STATUS_T_WARN_INTRUSION);
    EXPECT_EQ(BRIDGE_RESET_NONE, PENDULUM_DRIVE_STATUS_T_RESET_NONE);
    EXPECT_EQ(BRIDGE_RESET_OPERATOR, PENDULUM_DRIVE_STATUS_T_RESET_OPERATOR);
    EXPECT_EQ(BRIDGE_RESET_AUTO, PENDULUM_DRIVE_STATUS_T_RESET_AUTO);
    EXPECT_EQ(BRIDGE_RESET_LINK, PENDULUM_DRIVE_STATUS_T_RESET_LINK);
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
    // The safety objects were read back after the writes, before NMT start.
    std::vector<uint16_t> read;
    for (auto &r : drive.read) read.push_back(r.index);
    EXPECT_EQ(read, (std::vector<uint16_t>{CO_OD_MODES_OF_OPERATION, CO_OD_MAX_TORQUE,
                                           CO_OD_ABORT_CONNECTION, CO_OD_PRODUCER_HB_TIME,
                                           CO_OD_WATCHDOG_TIME}));
    EXPECT_EQ(b.readbacks, 1);
    EXPECT_EQ(drive.od[Drive::key(CO_OD_ABORT_CONNECTION, 0)], (uint32_t)CO_ABORT_QUICK_STOP);
}

TEST_F(Bridge, EachCommandIsRpdoThenSync)
{
    boot();
    sent.clear();
    now += MS;
    bridge_command(&b, 10.0, 1, 0x123456789LL, now);
    EXPECT_EQ(b.ntx, 0);  // the cycle goes out at the end of the drain
    bridge_command_end(&b, now);
    ASSERT_EQ(b.ntx, 2);
    co_rpdo1 p;
    ASSERT_EQ(co_rpdo1_decode(&b.tx[0], 1, &p), CO_OK);
    EXPECT_EQ(p.controlword, CIA402_CW_ENABLE_OPERATION);
    EXPECT_EQ(p.target_torque, 200);  // 10 N at 0.05 N per mille
    EXPECT_EQ(p.sample_seq, 0x23456789u);  // low 32 bits
    EXPECT_EQ(b.tx[1].id, CO_ID_SYNC);
    exchange();
    EXPECT_EQ(drive.torque, 200);
    now += 5 * MS;
    command(10.0);
    exchange();
    EXPECT_EQ(b.torque_actual, 200);  // reported at the SYNC after the one that set it
    EXPECT_DOUBLE_EQ(bridge_force_actual(&b), 10.0);
    // Disabled commands send zero; a force beyond the limit is clipped and counted.
    now += 5 * MS;
    bridge_command(&b, 10.0, 0, 1, now);
    bridge_command_end(&b, now);
    co_rpdo1_decode(&b.tx[0], 1, &p);
    EXPECT_EQ(p.target_torque, 0);
    exchange();
    now += 5 * MS;
    bridge_command(&b, 1000.0, 1, 2, now);
    bridge_command_end(&b, now);
    co_rpdo1_decode(&b.tx[0], 1, &p);
    EXPECT_EQ(p.target_torque, 900);
    EXPECT_EQ(b.saturated, 1);
    exchange();
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
}

TEST_F(Bridge, CommandsOfOneDrainSendOneCycleTheNewest)
{
    boot();
    sent.clear();
    now += MS;
    // A drain after a stall holds three: the drive wants the newest, not the queue.
    bridge_command(&b, 1.0, 1, 7, now);
    bridge_command(&b, 2.0, 1, 8, now);
    bridge_command(&b, 3.0, 1, 9, now);
    bridge_command_end(&b, now);
    ASSERT_EQ(b.ntx, 2);
    co_rpdo1 p;
    ASSERT_EQ(co_rpdo1_decode(&b.tx[0], 1, &p), CO_OK);
    EXPECT_EQ(p.target_torque, 60);
    EXPECT_EQ(p.sample_seq, 9u);
    bridge_command_end(&b, now);  // nothing new: nothing sent
    EXPECT_EQ(b.ntx, 2);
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

TEST_F(Bridge, EmcyWithAnErrorHaltsUntilTheOperatorResets)
{
    boot();
    run(20, 5.0, true);
    co_emcy e = {CO_EMCY_OVERCURRENT, 0x01, {0}};
    co_frame f;
    co_emcy_encode(&f, 1, &e);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_EMCY);
    EXPECT_EQ(b.emcy_code, CO_EMCY_OVERCURRENT);
    EXPECT_NE(std::string(b.reason).find("0x2310"), std::string::npos) << b.reason;
    exchange();
    expect_safe();
    run(500, 5.0, true);  // commands go on: the drive stays halted, nothing enables it
    expect_safe();
    EXPECT_EQ(bridge_reset(&b, now), 1);
    EXPECT_EQ(b.resets, 1);
    EXPECT_EQ(b.last_reset, BRIDGE_RESET_OPERATOR);
    run(300, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
    EXPECT_EQ(drive.torque, 100);
    EXPECT_EQ(bridge_reset(&b, now), 0);  // nothing to reset now
    // An EMCY "error reset" (code 0) is no fault.
    e = {CO_EMCY_NO_ERROR, 0, {0}};
    co_emcy_encode(&f, 1, &e);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
}

TEST_F(Bridge, TheDrivesOwnWatchdogIsAFaultOfTheLinkThatRecovers)
{
    boot();
    run(20, 5.0, true);
    // The master went quiet (a stall): the drive quick-stopped itself and said so.
    cia402_drive_quick_stop(&drive.d);
    co_emcy e = {CO_EMCY_RPDO_TIMEOUT, 0x11, {0}};
    co_frame f;
    co_emcy_encode(&f, 1, &e);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_WATCHDOG);
    EXPECT_NE(b.phase, BRIDGE_HALTED);
    run(60, 5.0, true);  // the TPDO showing QUICK_STOP_ACTIVE is explained: re-enabled
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
    EXPECT_EQ(b.fault, BRIDGE_FAULT_OK);
    EXPECT_EQ(b.recoveries, 1);
    EXPECT_EQ(b.last_reset, BRIDGE_RESET_LINK);
    EXPECT_EQ(drive.torque, 100);
    // Again while it is being enabled (SWITCHED_ON, whose own quick stop disables it), with a
    // missing TPDO's fault said after the EMCY: explained all the same.
    cia402_drive_quick_stop(&drive.d);
    bridge_frame(&b, &f, now);
    run(10, 5.0, true);
    drive.tpdos = 0;
    run(15, 5.0, true);
    drive.tpdos = 1;
    run(60, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
}

TEST_F(Bridge, DriveFaultHaltsAndOnlyTheOperatorResetsIt)
{
    boot();
    run(20, 5.0, true);
    cia402_drive_fault(&drive.d, 0x2310);
    run(5, 5.0, true);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_DRIVE);
    EXPECT_EQ(b.state, CIA402_FAULT);
    EXPECT_EQ(b.error_code, 0x2310);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    EXPECT_EQ(b.phase, BRIDGE_HALTED);
    EXPECT_EQ(drive.nmt, CO_STATE_STOPPED);
    cia402_drive_fault_clear(&drive.d);  // the cause is gone, but nobody reset the fault
    const size_t before = sent.size();
    run(500, 5.0, true);
    for (size_t i = before; i < sent.size(); i++) {
        co_rpdo1 p;
        if (co_rpdo1_decode(&sent[i], 1, &p) == CO_OK) {
            EXPECT_FALSE(p.controlword & CIA402_CW_FAULT_RESET);  // no reset of its own
        }
    }
    EXPECT_EQ(drive.d.state, CIA402_FAULT);
    bridge_reset(&b, now);
    run(300, 5.0, true);
    EXPECT_EQ(drive.d.state, CIA402_OPERATION_ENABLED);  // booted, the fault reset, enabled
    EXPECT_EQ(b.phase, BRIDGE_RUN);
}

TEST_F(Bridge, AutoResetWithoutTheOperator)
{
    c.auto_reset = 1;
    bridge_init(&b, &c, now);
    boot();
    run(20, 5.0, true);
    co_frame f;
    co_nmt_encode(&f, CO_NMT_STOP, 1);
    foreign(f);
    EXPECT_EQ(b.phase, BRIDGE_HALTED);
    run(900, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_HALTED);  // boot_retry (1 s) not over
    run(400, 5.0, true);
    EXPECT_EQ(b.last_reset, BRIDGE_RESET_AUTO);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(drive.torque, 100);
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

TEST_F(Bridge, DriveRestartBeforeEnableIsBootedAgain)
{
    bridge_link(&b, 1, now);
    run(3);  // booting: a few SDOs written
    ASSERT_EQ(b.phase, BRIDGE_SDO);
    drive = Drive();  // power cycle: bootup heartbeat, pre-operational, forgotten mapping
    co_frame f;
    co_heartbeat_encode(&f, 1, CO_STATE_BOOTUP);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.phase, BRIDGE_SDO);
    run(200);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    // The whole configuration again, in order (a write queued before the restart may come
    // first).
    ASSERT_GE((int)drive.written.size(), b.n_sdo);
    for (int i = 0; i < b.n_sdo; i++) {
        const co_sdo &w = drive.written[drive.written.size() - b.n_sdo + i];
        EXPECT_EQ(w.index, b.sdo[i].index);
        EXPECT_EQ(w.sub, b.sdo[i].sub);
    }
}

TEST_F(Bridge, BootWhileEnabledHaltsAndAStormChangesNothing)
{
    boot();
    run(20, 5.0, true);
    drive = Drive();  // a brown-out: the drive booted again, pre-operational, disabled
    co_frame f;
    co_heartbeat_encode(&f, 1, CO_STATE_BOOTUP);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_REBOOT);
    EXPECT_EQ(b.phase, BRIDGE_HALTED);
    EXPECT_EQ(b.boots_enabled, 1);
    // A boot-up every 20 ms: no boot of the bridge's (no SDO), only counted.
    const size_t before = sent.size();
    for (int i = 0; i < 20; i++) {
        run(20, 5.0, true);
        bridge_frame(&b, &f, now);
    }
    EXPECT_EQ(count(0x601, before), 0);
    EXPECT_EQ(b.phase, BRIDGE_HALTED);
}

TEST_F(Bridge, BootReadBackOtherThanWrittenBootsAgain)
{
    // A drive that keeps its own torque limit whatever it is told.
    bridge_link(&b, 1, now);
    for (int i = 0; i < 300 && b.fault != BRIDGE_FAULT_SDO; i++) {
        run(1);
        drive.od[Drive::key(CO_OD_MAX_TORQUE, 0)] = 500;
    }
    EXPECT_EQ(b.fault, BRIDGE_FAULT_SDO);
    EXPECT_NE(std::string(b.reason).find("0x6072"), std::string::npos) << b.reason;
    EXPECT_EQ(drive.nmt, CO_STATE_PRE_OPERATIONAL);  // never started
}

TEST_F(Bridge, ReadBackInRunFindsAChangedConfiguration)
{
    // The torque limit changed at the drive's own service port: nothing on the bus shows it,
    // the next read-back (every readback_period, 1 s) does.
    boot();
    run(20, 5.0, true);
    drive.od[Drive::key(CO_OD_MAX_TORQUE, 0)] = 1;
    const int64_t t = until_halted(1500);
    EXPECT_LE(t, 1100 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_CONFIG);
    EXPECT_NE(std::string(b.reason).find("0x6072:0 reads 0x1"), std::string::npos) << b.reason;
    expect_safe();
    EXPECT_GE(b.readbacks, 1);
}

TEST_F(Bridge, NoDeadlineInThePastWhateverIsUnderWay)
{
    // A read-back under way when the link goes: nothing left waiting for it.
    boot();
    run(20, 5.0, true);
    for (int i = 0; i < 1200 && b.rb_step < 0; i++) run(1, 5.0, true);
    ASSERT_GE(b.rb_step, 0);
    link = false;
    bridge_link(&b, 0, now);
    for (int i = 0; i < 500; i++) {
        now += MS;
        ASSERT_GT(bridge_tick(&b, now), now) << i;
    }
}

TEST_F(Bridge, ReadBackUnansweredIsAFault)
{
    boot();
    run(20, 5.0, true);
    drive.od.erase(Drive::key(CO_OD_WATCHDOG_TIME, 0));  // aborts the upload
    until_halted(1500);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_CONFIG);
    EXPECT_NE(std::string(b.reason).find("0x2003"), std::string::npos) << b.reason;
}

// ---- what the drive applied ----

TEST_F(Bridge, TorqueOtherThanSentIsAMismatchWithinTwoSyncs)
{
    boot();
    run(30, 10.0, true);
    drive.torque_scale = 0.5;  // the drive applies half of what it is sent
    const int64_t t = until_halted(50, 10.0);
    EXPECT_LE(t, 10 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
    EXPECT_NE(std::string(b.reason).find("torque actual 100"), std::string::npos) << b.reason;
    expect_safe();
}

TEST_F(Bridge, ADriveThatStalledAnswersLateWithTheTorqueItHad)
{
    // A drive held up 30 ms (below the bridge's priority, in one CPU's guest): the bridge's
    // cycles for a new target wait, then come to it at once, and it answers each with the
    // torque it had, since its current loop did not run meanwhile. (TPDOs missing for 30 ms
    // would be a fault at the default two periods: here the guest's tpdo_periods.)
    c.tpdo_periods = 20;
    bridge_init(&b, &c, now);
    boot();
    run(30, 10.0, true);
    ASSERT_EQ(drive.torque, 200);
    std::vector<co_frame> held;
    for (int i = 0; i < 30; i++) {
        now += MS;
        if ((now / MS) % 5 == 0) command(-10.0);
        bridge_tick(&b, now);
        held.insert(held.end(), b.tx, b.tx + b.ntx);
        b.ntx = 0;
    }
    drive.frozen = 1;
    std::vector<co_frame> back;
    for (auto &f : held) drive.rx(f, back);
    for (auto &f : back) bridge_frame(&b, &f, now);
    ASSERT_EQ(b.phase, BRIDGE_RUN) << b.reason;
    EXPECT_EQ(b.torque_actual, 200);
    drive.frozen = 0;
    drive.torque = drive.rpdo.target_torque;  // running again, its current loop follows at once
    run(30, -10.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
    EXPECT_EQ(drive.torque, -200);
    // A drive that answers on time with a torque it was never sent is still found.
    drive.frozen = 1;
    EXPECT_LE(until_halted(30, 10.0), 15 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH) << b.reason;
}

TEST_F(Bridge, ASmallLagWithinTheToleranceIsNoFault)
{
    boot();
    drive.torque_scale = 0.98;  // 196 of 200 per mille: within 10
    run(200, 10.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
}

TEST_F(Bridge, EchoOfAnotherSampleIsAMismatch)
{
    boot();
    run(20, 5.0, true);
    drive.echo_offset = 3;  // another RPDO was applied at our SYNC
    EXPECT_LE(until_halted(20), 5 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
    EXPECT_NE(std::string(b.reason).find("another RPDO"), std::string::npos) << b.reason;
    expect_safe();
}

TEST_F(Bridge, ModeOtherThanCstIsAMismatch)
{
    boot();
    run(20, 5.0, true);
    drive.mode_display = 0;
    EXPECT_LE(until_halted(20), 5 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
    EXPECT_NE(std::string(b.reason).find("mode of operation display 0"), std::string::npos);
}

TEST_F(Bridge, ClippedByTheDriveIsAMismatch)
{
    boot();
    run(20, 5.0, true);
    drive.sw_extra = CIA402_SW_LIMIT;
    EXPECT_LE(until_halted(20), 5 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
    EXPECT_NE(std::string(b.reason).find("bit 11"), std::string::npos) << b.reason;
}

TEST_F(Bridge, AStatuswordJumpIsAMismatch)
{
    boot();
    run(20, 5.0, true);
    drive.sw_state = CIA402_SWITCHED_ON;  // enabled -> switched on, unasked
    EXPECT_LE(until_halted(20), 5 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
    EXPECT_NE(std::string(b.reason).find("OPERATION_ENABLED to SWITCHED_ON"), std::string::npos)
        << b.reason;
}

TEST_F(Bridge, TwoSyncsWithoutTheirTpdoAreAFault)
{
    boot();
    run(20, 5.0, true);
    drive.tpdos = 0;  // heartbeats go on, TPDOs stop
    // The first SYNC without its TPDO goes out 5 ms from now (a command every 5 ms): the fault
    // two periods after it, at the first tick past them, the torque cut at the next SYNC.
    int64_t t = 0;
    while (b.fault == BRIDGE_FAULT_OK && t < 50 * MS) {
        run(1, 5.0, true);
        t += MS;
    }
    EXPECT_EQ(t, 16 * MS);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_TPDO_MISSING);
    EXPECT_EQ(b.tpdo_missing, 1);
    EXPECT_EQ(bridge_reported_state(&b), CIA402_FAULT);
    EXPECT_EQ(b.torque_target, 0);
    run(5, 5.0, true);
    EXPECT_EQ(drive.torque, 0);  // disabled at the drive too
    EXPECT_NE(b.phase, BRIDGE_HALTED);  // a fault of the link: no reset needed
    // The SYNCs still unanswered set no deadline in the past (the caller would spin at its
    // real-time priority and starve the drive it waits for).
    EXPECT_GT(b.pending, 0);
    EXPECT_GT(bridge_tick(&b, now), now);
    drive.tpdos = 1;
    run(60, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
    EXPECT_EQ(b.recoveries, 1);
    EXPECT_EQ(drive.torque, 100);
}

TEST_F(Bridge, AStallOfTheBridgeItselfIsNotTheDrivesMissingTpdo)
{
    boot();
    run(20, 5.0, true);
    // A command's cycle goes out, and then the whole host stalls for 50 ms before anybody (the
    // drive or the bridge) runs again: the TPDO comes after the stall.
    command(5.0);
    std::vector<co_frame> held(b.tx, b.tx + b.ntx);
    b.ntx = 0;
    now += 50 * MS;
    bridge_tick(&b, now);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
    std::vector<co_frame> back;
    for (auto &f : held) drive.rx(f, back);
    for (auto &f : back) bridge_frame(&b, &f, now);
    run(50, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
}

TEST_F(Bridge, SyncsOfCommandsInQuickSuccessionWaitForTheirTpdos)
{
    // Three commands 0.3 ms apart, each its own drain: three SYNCs before the drive (at a lower
    // priority than the bridge) answers any. Not a fault: each answer comes within its time.
    boot();
    run(20, 5.0, true);
    std::vector<co_frame> held;
    for (int i = 0; i < 3; i++) {
        now += 300000;
        command(5.0);
        held.insert(held.end(), b.tx, b.tx + b.ntx);
        b.ntx = 0;
        bridge_tick(&b, now);
    }
    EXPECT_EQ(b.pending, 3);
    now += 2 * MS;
    std::vector<co_frame> back;
    for (auto &f : held) drive.rx(f, back);
    for (auto &f : back) bridge_frame(&b, &f, now);
    EXPECT_EQ(b.pending, 0);
    run(30, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;
}

TEST_F(Bridge, ACommandStampedAfterItsDrainBeganIsFresh)
{
    boot();
    sent.clear();
    bridge_command(&b, 5.0, 1, seq++, now + 200000);  // read 0.2 ms into the drain
    bridge_command_end(&b, now);
    co_rpdo1 p;
    ASSERT_EQ(co_rpdo1_decode(&b.tx[0], 1, &p), CO_OK);
    EXPECT_EQ(p.target_torque, 100);
}

TEST_F(Bridge, ATpdoThatAnswersNoSyncIsAFault)
{
    boot();
    run(22, 5.0, true);  // between cycles: every SYNC answered
    co_tpdo1 t = {cia402_statusword_bits(CIA402_SWITCHED_ON), 0, 0, CO_MODE_CST, 0};
    co_frame f;
    co_tpdo1_encode(&f, 1, &t);
    bridge_frame(&b, &f, now);  // another node claims to be the drive
    EXPECT_EQ(b.tpdo_extra, 1);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
    exchange();
    expect_safe();
}

TEST_F(Bridge, AHeartbeatNotOperationalIsAFault)
{
    boot();
    run(20, 5.0, true);
    co_frame f;
    co_heartbeat_encode(&f, 1, CO_STATE_PRE_OPERATIONAL);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_NMT);
    EXPECT_NE(std::string(b.reason).find("PRE"), std::string::npos) << b.reason;
}

// ---- other nodes ----

TEST_F(Bridge, AnotherMastersFramesAreAnIntrusion)
{
    struct Case {
        const char *what;
        co_frame f;
    };
    std::vector<Case> cases;
    co_frame f;
    co_nmt_encode(&f, CO_NMT_STOP, 1);
    cases.push_back({"NMT stop", f});
    co_nmt_encode(&f, CO_NMT_PRE_OPERATIONAL, 0);
    cases.push_back({"NMT pre-operational, all nodes", f});
    co_sync_encode(&f, 5);
    cases.push_back({"SYNC", f});
    co_rpdo1 p = {0x0F, 900, 0xFF};
    co_rpdo1_encode(&f, 1, &p);
    cases.push_back({"RPDO", f});
    co_sdo s = {CO_SDO_DOWNLOAD_REQ, CO_OD_MODES_OF_OPERATION, 0, 1, 0};
    co_sdo_encode(&f, 1, &s);
    cases.push_back({"SDO write", f});
    co_heartbeat_encode(&f, 127, CO_STATE_OPERATIONAL);
    cases.push_back({"the master's heartbeat", f});
    for (auto &k : cases) {
        SetUp();
        drive = Drive();
        now = 0;
        sent.clear();
        boot();
        run(20, 5.0, true);
        foreign(k.f);
        EXPECT_EQ(b.fault, BRIDGE_FAULT_INTRUSION) << k.what;
        EXPECT_EQ(b.intrusions, 1) << k.what;
        expect_safe();
    }
    // NMT for node 5 only: not an intrusion.
    SetUp();
    drive = Drive();
    now = 0;
    boot();
    co_nmt_encode(&f, CO_NMT_STOP, 5);
    bridge_frame(&b, &f, now);
    EXPECT_EQ(b.intrusions, 0);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
}

TEST_F(Bridge, AServiceToolReadingIsAWarning)
{
    boot();
    run(20, 5.0, true);
    co_sdo s = {CO_SDO_UPLOAD_REQ, CO_OD_STATUSWORD, 0, 0, 0};
    co_frame f;
    co_sdo_encode(&f, 1, &s);
    drive.od[Drive::key(CO_OD_STATUSWORD, 0)] = 0x0237;
    foreign(f);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(b.sdo_reads_foreign, 1);
    EXPECT_EQ(b.warning, BRIDGE_WARN_SDO_READ);
    run(50, 5.0, true);
    EXPECT_EQ(b.phase, BRIDGE_RUN) << b.reason;  // the other node's answer confused nothing
}

TEST_F(Bridge, IntrusionAsAWarningIsCountedAndTheDriveStillTellsOnIt)
{
    c.intrusion_warn = 1;
    bridge_init(&b, &c, now);
    boot();
    run(20, 5.0, true);
    co_sdo s = {CO_SDO_DOWNLOAD_REQ, CO_OD_MODES_OF_OPERATION, 0, 1, 0};
    co_frame f;
    co_sdo_encode(&f, 1, &s);
    foreign(f);
    EXPECT_EQ(b.phase, BRIDGE_RUN);
    EXPECT_EQ(b.intrusions, 1);
    EXPECT_EQ(b.warning, BRIDGE_WARN_INTRUSION);
    drive.mode_display = 0;  // what the write did, in the drive's next TPDO
    until_halted(50);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_MISMATCH);
}

TEST_F(Bridge, HaltedTheNodeStartedAgainIsStoppedAgain)
{
    boot();
    run(20, 5.0, true);
    co_frame f;
    co_nmt_encode(&f, CO_NMT_STOP, 1);
    foreign(f);
    ASSERT_EQ(b.phase, BRIDGE_HALTED);
    run(10, 5.0, true);
    const int64_t before = b.restops;
    for (int i = 0; i < 5; i++) {
        drive.nmt = CO_STATE_OPERATIONAL;  // started behind the bridge's back (no NMT seen)
        run(100, 5.0, true);                // its heartbeat says so
    }
    EXPECT_GE(b.restops, before + 5);
    EXPECT_EQ(drive.nmt, CO_STATE_STOPPED);
    EXPECT_EQ(drive.torque, 0);
}

TEST_F(Bridge, LinkDownAndUpWhileHaltedStaysHalted)
{
    boot();
    co_frame f;
    co_sync_encode(&f, 1);
    foreign(f);
    ASSERT_EQ(b.phase, BRIDGE_HALTED);
    bridge_link(&b, 0, now);
    run(50);
    bridge_link(&b, 1, now);
    run(50);
    EXPECT_EQ(b.phase, BRIDGE_HALTED);
    EXPECT_EQ(b.fault, BRIDGE_FAULT_INTRUSION);
    EXPECT_EQ(drive.nmt, CO_STATE_STOPPED);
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
