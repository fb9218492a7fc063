// The CiA 402 power state machine: the statusword masks, the controlword commands, every
// transition of the drive (0-16, with fault and fault reset), and the master walking a drive
// from every state to OPERATION_ENABLED.
#include <gtest/gtest.h>

#include <cstdint>

extern "C" {
#include "pendulum/cia402.h"
#include "pendulum_drive_status_t.h"
}

namespace {

TEST(Cia402, StatesAreTheMessageStates)
{
    EXPECT_EQ(CIA402_NOT_READY, PENDULUM_DRIVE_STATUS_T_STATE_NOT_READY);
    EXPECT_EQ(CIA402_SWITCH_ON_DISABLED, PENDULUM_DRIVE_STATUS_T_STATE_SWITCH_ON_DISABLED);
    EXPECT_EQ(CIA402_READY_TO_SWITCH_ON, PENDULUM_DRIVE_STATUS_T_STATE_READY_TO_SWITCH_ON);
    EXPECT_EQ(CIA402_SWITCHED_ON, PENDULUM_DRIVE_STATUS_T_STATE_SWITCHED_ON);
    EXPECT_EQ(CIA402_OPERATION_ENABLED, PENDULUM_DRIVE_STATUS_T_STATE_OPERATION_ENABLED);
    EXPECT_EQ(CIA402_QUICK_STOP_ACTIVE, PENDULUM_DRIVE_STATUS_T_STATE_QUICK_STOP_ACTIVE);
    EXPECT_EQ(CIA402_FAULT_REACTION, PENDULUM_DRIVE_STATUS_T_STATE_FAULT_REACTION);
    EXPECT_EQ(CIA402_FAULT, PENDULUM_DRIVE_STATUS_T_STATE_FAULT);
}

TEST(Cia402, StatuswordMasks)
{
    // The standard's table; bits outside each mask must not matter.
    EXPECT_EQ(cia402_state_from_statusword(0x0000), CIA402_NOT_READY);
    EXPECT_EQ(cia402_state_from_statusword(0xFFB0), CIA402_NOT_READY);
    EXPECT_EQ(cia402_state_from_statusword(0x0040), CIA402_SWITCH_ON_DISABLED);
    EXPECT_EQ(cia402_state_from_statusword(0x0270), CIA402_SWITCH_ON_DISABLED);
    EXPECT_EQ(cia402_state_from_statusword(0x0021), CIA402_READY_TO_SWITCH_ON);
    EXPECT_EQ(cia402_state_from_statusword(0x0231), CIA402_READY_TO_SWITCH_ON);
    EXPECT_EQ(cia402_state_from_statusword(0x0233), CIA402_SWITCHED_ON);
    EXPECT_EQ(cia402_state_from_statusword(0x0237), CIA402_OPERATION_ENABLED);
    EXPECT_EQ(cia402_state_from_statusword(0x1E37), CIA402_OPERATION_ENABLED);
    EXPECT_EQ(cia402_state_from_statusword(0x0217), CIA402_QUICK_STOP_ACTIVE);
    EXPECT_EQ(cia402_state_from_statusword(0x000F), CIA402_FAULT_REACTION);
    EXPECT_EQ(cia402_state_from_statusword(0x003F), CIA402_FAULT_REACTION);
    EXPECT_EQ(cia402_state_from_statusword(0x0008), CIA402_FAULT);
    EXPECT_EQ(cia402_state_from_statusword(0x0228), CIA402_FAULT);
    // Bit 6 with ready set matches no state.
    EXPECT_EQ(cia402_state_from_statusword(0x0061), CIA402_UNKNOWN);
    EXPECT_EQ(cia402_state_from_statusword(0x0001), CIA402_UNKNOWN);
    for (int s = CIA402_NOT_READY; s <= CIA402_FAULT; s++)
        EXPECT_EQ(cia402_state_from_statusword(cia402_statusword_bits((cia402_state)s)), s)
            << cia402_state_name((cia402_state)s);
    EXPECT_STREQ(cia402_state_name(CIA402_OPERATION_ENABLED), "OPERATION_ENABLED");
}

TEST(Cia402, ControlwordCommands)
{
    const struct {
        cia402_cmd c;
        uint16_t cw;
    } t[] = {
        {CIA402_CMD_SHUTDOWN, 0x0006},     {CIA402_CMD_SWITCH_ON, 0x0007},
        {CIA402_CMD_ENABLE_OPERATION, 0x000F}, {CIA402_CMD_DISABLE_VOLTAGE, 0x0000},
        {CIA402_CMD_QUICK_STOP, 0x0002},   {CIA402_CMD_FAULT_RESET, 0x0080},
    };
    for (auto &e : t) {
        EXPECT_EQ(cia402_controlword(e.c), e.cw) << cia402_cmd_name(e.c);
        EXPECT_EQ(cia402_cmd_from_controlword(e.cw), e.c) << cia402_cmd_name(e.c);
    }
    // The don't-care bits of each mask.
    EXPECT_EQ(cia402_cmd_from_controlword(0x000E), CIA402_CMD_SHUTDOWN);
    EXPECT_EQ(cia402_cmd_from_controlword(0x0105), CIA402_CMD_DISABLE_VOLTAGE);  // bit 1 low
    EXPECT_EQ(cia402_cmd_from_controlword(0x000A), CIA402_CMD_QUICK_STOP);
    EXPECT_EQ(cia402_cmd_from_controlword(0x7F0F), CIA402_CMD_ENABLE_OPERATION);
    EXPECT_EQ(cia402_cmd_from_controlword(0x008F), CIA402_CMD_FAULT_RESET);
    EXPECT_EQ(cia402_cmd_from_controlword(0x0003), CIA402_CMD_QUICK_STOP);  // 0b011: bit 2 low
}

class Drive : public ::testing::Test {
protected:
    void SetUp() override { cia402_drive_init(&d); }
    // Puts the drive in @p s the way a master would.
    void reach(cia402_state s)
    {
        cia402_drive_init(&d);
        cia402_drive_step(&d);
        if (s == CIA402_SWITCH_ON_DISABLED) return;
        if (s == CIA402_FAULT || s == CIA402_FAULT_REACTION) {
            cia402_drive_fault(&d, 0x2310);
            if (s == CIA402_FAULT) cia402_drive_step(&d);
            return;
        }
        cia402_drive_controlword(&d, 0x06);
        if (s == CIA402_READY_TO_SWITCH_ON) return;
        cia402_drive_controlword(&d, 0x07);
        if (s == CIA402_SWITCHED_ON) return;
        cia402_drive_controlword(&d, 0x0F);
        if (s == CIA402_OPERATION_ENABLED) return;
        cia402_drive_controlword(&d, 0x02);
    }
    // Asserts that controlword @p cw in @p from leads to @p to by transition @p n.
    void expect(cia402_state from, uint16_t cw, cia402_state to, int n)
    {
        reach(from);
        ASSERT_EQ(d.state, from);
        EXPECT_EQ(cia402_drive_controlword(&d, cw), 1) << cia402_state_name(from) << " cw " << cw;
        EXPECT_EQ(d.state, to) << cia402_state_name(from) << " cw " << cw;
        EXPECT_EQ(d.transition, n);
        EXPECT_EQ(cia402_state_from_statusword(cia402_drive_statusword(&d)), to);
    }
    cia402_drive d;
};

TEST_F(Drive, PowerOnAutomaticTransitions)
{
    EXPECT_EQ(d.state, CIA402_NOT_READY);
    EXPECT_EQ(d.transition, 0);
    EXPECT_EQ(cia402_drive_statusword(&d) & 0x4F, 0x00);
    EXPECT_EQ(cia402_drive_controlword(&d, 0x06), 0);  // commands are ignored until ready
    EXPECT_EQ(cia402_drive_step(&d), 1);
    EXPECT_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    EXPECT_EQ(d.transition, 1);
    EXPECT_EQ(cia402_drive_step(&d), 0);  // nothing automatic from here
}

TEST_F(Drive, EveryCommandedTransition)
{
    expect(CIA402_SWITCH_ON_DISABLED, 0x06, CIA402_READY_TO_SWITCH_ON, 2);
    expect(CIA402_READY_TO_SWITCH_ON, 0x07, CIA402_SWITCHED_ON, 3);
    expect(CIA402_SWITCHED_ON, 0x0F, CIA402_OPERATION_ENABLED, 4);
    expect(CIA402_OPERATION_ENABLED, 0x07, CIA402_SWITCHED_ON, 5);
    expect(CIA402_SWITCHED_ON, 0x06, CIA402_READY_TO_SWITCH_ON, 6);
    expect(CIA402_READY_TO_SWITCH_ON, 0x00, CIA402_SWITCH_ON_DISABLED, 7);
    expect(CIA402_READY_TO_SWITCH_ON, 0x02, CIA402_SWITCH_ON_DISABLED, 7);
    expect(CIA402_OPERATION_ENABLED, 0x06, CIA402_READY_TO_SWITCH_ON, 8);
    expect(CIA402_OPERATION_ENABLED, 0x00, CIA402_SWITCH_ON_DISABLED, 9);
    expect(CIA402_SWITCHED_ON, 0x00, CIA402_SWITCH_ON_DISABLED, 10);
    expect(CIA402_SWITCHED_ON, 0x02, CIA402_SWITCH_ON_DISABLED, 10);
    expect(CIA402_OPERATION_ENABLED, 0x02, CIA402_QUICK_STOP_ACTIVE, 11);
    expect(CIA402_QUICK_STOP_ACTIVE, 0x00, CIA402_SWITCH_ON_DISABLED, 12);
    expect(CIA402_QUICK_STOP_ACTIVE, 0x0F, CIA402_OPERATION_ENABLED, 16);
    // Switch on and enable operation at once from READY_TO_SWITCH_ON: 3, then 4.
    expect(CIA402_READY_TO_SWITCH_ON, 0x0F, CIA402_OPERATION_ENABLED, 4);
}

TEST_F(Drive, Bit7IsAFaultResetInFaultAlone)
{
    // Anywhere else the other bits are the command, bit 7 or not.
    expect(CIA402_SWITCH_ON_DISABLED, 0x86, CIA402_READY_TO_SWITCH_ON, 2);
    expect(CIA402_SWITCHED_ON, 0x8F, CIA402_OPERATION_ENABLED, 4);
    expect(CIA402_OPERATION_ENABLED, 0x82, CIA402_QUICK_STOP_ACTIVE, 11);
    reach(CIA402_OPERATION_ENABLED);
    EXPECT_EQ(cia402_drive_controlword(&d, 0x8F), 0);  // enable operation again: no change
    EXPECT_EQ(d.state, CIA402_OPERATION_ENABLED);
}

TEST_F(Drive, CommandsWithoutATransitionChangeNothing)
{
    // Skipping a step (enable from SOD) or repeating one is no transition.
    reach(CIA402_SWITCH_ON_DISABLED);
    EXPECT_EQ(cia402_drive_controlword(&d, 0x0F), 0);
    EXPECT_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    reach(CIA402_OPERATION_ENABLED);
    EXPECT_EQ(cia402_drive_controlword(&d, 0x0F), 0);
    EXPECT_EQ(d.state, CIA402_OPERATION_ENABLED);
    EXPECT_EQ(cia402_drive_torque_enabled(&d), 1);
    reach(CIA402_QUICK_STOP_ACTIVE);
    EXPECT_EQ(cia402_drive_controlword(&d, 0x06), 0);
    EXPECT_EQ(cia402_drive_torque_enabled(&d), 0);
}

TEST_F(Drive, FaultReactionFaultAndReset)
{
    for (int s = CIA402_SWITCH_ON_DISABLED; s <= CIA402_QUICK_STOP_ACTIVE; s++) {
        reach((cia402_state)s);
        cia402_drive_fault(&d, 0x2310);
        EXPECT_EQ(d.state, CIA402_FAULT_REACTION) << s;
        EXPECT_EQ(d.transition, 13);
        EXPECT_EQ(cia402_drive_torque_enabled(&d), 0);
        EXPECT_EQ(cia402_state_from_statusword(cia402_drive_statusword(&d)),
                  CIA402_FAULT_REACTION);
        EXPECT_EQ(cia402_drive_controlword(&d, 0x80), 0);  // no reset during the reaction
        EXPECT_EQ(cia402_drive_step(&d), 1);
        EXPECT_EQ(d.state, CIA402_FAULT);
        EXPECT_EQ(d.transition, 14);
        EXPECT_EQ(d.error_code, 0x2310);
    }
    // A second fault while in FAULT changes the code, not the state.
    cia402_drive_fault(&d, 0x8250);
    EXPECT_EQ(d.state, CIA402_FAULT);
    EXPECT_EQ(d.error_code, 0x8250);
    // While the cause is present, a reset does nothing.
    cia402_drive_controlword(&d, 0x00);
    EXPECT_EQ(cia402_drive_controlword(&d, 0x80), 0);
    EXPECT_EQ(d.state, CIA402_FAULT);
    cia402_drive_fault_clear(&d);
    // Bit 7 held high is no edge.
    EXPECT_EQ(cia402_drive_controlword(&d, 0x80), 0);
    EXPECT_EQ(d.state, CIA402_FAULT);
    cia402_drive_controlword(&d, 0x00);
    EXPECT_EQ(cia402_drive_controlword(&d, 0x80), 1);
    EXPECT_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    EXPECT_EQ(d.transition, 15);
    EXPECT_EQ(d.error_code, 0);
}

TEST_F(Drive, OwnQuickStop)
{
    reach(CIA402_OPERATION_ENABLED);
    EXPECT_EQ(cia402_drive_quick_stop(&d), 1);
    EXPECT_EQ(d.state, CIA402_QUICK_STOP_ACTIVE);
    EXPECT_EQ(d.transition, 11);
    EXPECT_EQ(cia402_drive_quick_stop(&d), 0);
    reach(CIA402_SWITCHED_ON);
    EXPECT_EQ(cia402_drive_quick_stop(&d), 1);
    EXPECT_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    reach(CIA402_READY_TO_SWITCH_ON);
    EXPECT_EQ(cia402_drive_quick_stop(&d), 1);
    EXPECT_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    reach(CIA402_FAULT);
    EXPECT_EQ(cia402_drive_quick_stop(&d), 0);
}

TEST_F(Drive, StatuswordBits)
{
    reach(CIA402_OPERATION_ENABLED);
    EXPECT_EQ(cia402_drive_statusword(&d), 0x0237);  // as a python-canopen CST drive answers
    reach(CIA402_READY_TO_SWITCH_ON);
    EXPECT_EQ(cia402_drive_statusword(&d), 0x0231);
    reach(CIA402_SWITCHED_ON);
    EXPECT_EQ(cia402_drive_statusword(&d), 0x0233);
    reach(CIA402_QUICK_STOP_ACTIVE);
    EXPECT_EQ(cia402_drive_statusword(&d) & CIA402_SW_QUICK_STOP, 0);
    reach(CIA402_SWITCH_ON_DISABLED);
    EXPECT_EQ(cia402_drive_statusword(&d) & CIA402_SW_VOLTAGE, 0);
}

// The master's view: from every state, its controlwords bring the drive to OPERATION_ENABLED
// within a handful of periods and keep it there.
TEST_F(Drive, MasterReachesOperationEnabledFromEveryState)
{
    for (int s = CIA402_SWITCH_ON_DISABLED; s <= CIA402_FAULT; s++) {
        reach((cia402_state)s);
        cia402_drive_fault_clear(&d);
        uint16_t cw = 0x80;  // worst case for the edge: bit 7 was high
        int periods = 0;
        for (; periods < 10 && d.state != CIA402_OPERATION_ENABLED; periods++) {
            cia402_drive_step(&d);
            cw = cia402_master_next(cia402_state_from_statusword(cia402_drive_statusword(&d)), cw);
            cia402_drive_controlword(&d, cw);
        }
        EXPECT_EQ(d.state, CIA402_OPERATION_ENABLED) << cia402_state_name((cia402_state)s);
        // FAULT: 0x00, 0x80 (-> SOD), 0x06, 0x07, 0x0F is the longest way, five controlwords.
        EXPECT_LE(periods, 6) << cia402_state_name((cia402_state)s);
        cw = cia402_master_next(CIA402_OPERATION_ENABLED, cw);
        EXPECT_EQ(cw, 0x000F);
        EXPECT_EQ(cia402_drive_controlword(&d, cw), 0);
    }
}

TEST(Cia402Master, NextControlword)
{
    EXPECT_EQ(cia402_master_next(CIA402_NOT_READY, 0), 0x0000);
    EXPECT_EQ(cia402_master_next(CIA402_SWITCH_ON_DISABLED, 0), 0x0006);
    EXPECT_EQ(cia402_master_next(CIA402_READY_TO_SWITCH_ON, 0x06), 0x0007);
    EXPECT_EQ(cia402_master_next(CIA402_SWITCHED_ON, 0x07), 0x000F);
    EXPECT_EQ(cia402_master_next(CIA402_OPERATION_ENABLED, 0x0F), 0x000F);
    EXPECT_EQ(cia402_master_next(CIA402_QUICK_STOP_ACTIVE, 0x02), 0x0000);
    EXPECT_EQ(cia402_master_next(CIA402_FAULT_REACTION, 0x0F), 0x0000);
    EXPECT_EQ(cia402_master_next(CIA402_FAULT, 0x0F), 0x0080);
    EXPECT_EQ(cia402_master_next(CIA402_FAULT, 0x80), 0x0000);
    EXPECT_EQ(cia402_master_next(CIA402_UNKNOWN, 0x0F), 0x0000);
}

}  // namespace
