/* The CiA 402 power state machine: see pendulum/cia402.h. */
#include "pendulum/cia402.h"

#include <stddef.h>

const char *cia402_state_name(enum cia402_state s)
{
    switch (s) {
    case CIA402_NOT_READY: return "NOT_READY";
    case CIA402_SWITCH_ON_DISABLED: return "SWITCH_ON_DISABLED";
    case CIA402_READY_TO_SWITCH_ON: return "READY_TO_SWITCH_ON";
    case CIA402_SWITCHED_ON: return "SWITCHED_ON";
    case CIA402_OPERATION_ENABLED: return "OPERATION_ENABLED";
    case CIA402_QUICK_STOP_ACTIVE: return "QUICK_STOP_ACTIVE";
    case CIA402_FAULT_REACTION: return "FAULT_REACTION";
    case CIA402_FAULT: return "FAULT";
    case CIA402_UNKNOWN: return "UNKNOWN";
    }
    return "?";
}

/* The standard table: state, mask, value. */
static const struct {
    enum cia402_state state;
    uint16_t mask, value;
} sw_table[] = {
    {CIA402_NOT_READY, 0x4F, 0x00},
    {CIA402_SWITCH_ON_DISABLED, 0x4F, 0x40},
    {CIA402_READY_TO_SWITCH_ON, 0x6F, 0x21},
    {CIA402_SWITCHED_ON, 0x6F, 0x23},
    {CIA402_OPERATION_ENABLED, 0x6F, 0x27},
    {CIA402_QUICK_STOP_ACTIVE, 0x6F, 0x07},
    {CIA402_FAULT_REACTION, 0x4F, 0x0F},
    {CIA402_FAULT, 0x4F, 0x08},
};

enum cia402_state cia402_state_from_statusword(uint16_t sw)
{
    for (size_t i = 0; i < sizeof sw_table / sizeof sw_table[0]; i++)
        if ((sw & sw_table[i].mask) == sw_table[i].value)
            return sw_table[i].state;
    return CIA402_UNKNOWN;
}

uint16_t cia402_statusword_bits(enum cia402_state s)
{
    for (size_t i = 0; i < sizeof sw_table / sizeof sw_table[0]; i++)
        if (sw_table[i].state == s)
            return sw_table[i].value;
    return 0;
}

const char *cia402_cmd_name(enum cia402_cmd c)
{
    switch (c) {
    case CIA402_CMD_NONE: return "NONE";
    case CIA402_CMD_SHUTDOWN: return "SHUTDOWN";
    case CIA402_CMD_SWITCH_ON: return "SWITCH_ON";
    case CIA402_CMD_ENABLE_OPERATION: return "ENABLE_OPERATION";
    case CIA402_CMD_DISABLE_VOLTAGE: return "DISABLE_VOLTAGE";
    case CIA402_CMD_QUICK_STOP: return "QUICK_STOP";
    case CIA402_CMD_FAULT_RESET: return "FAULT_RESET";
    }
    return "?";
}

uint16_t cia402_controlword(enum cia402_cmd c)
{
    switch (c) {
    case CIA402_CMD_SHUTDOWN: return CIA402_CW_SHUTDOWN;
    case CIA402_CMD_SWITCH_ON: return CIA402_CW_SWITCH_ON;
    case CIA402_CMD_ENABLE_OPERATION: return CIA402_CW_ENABLE_OPERATION;
    case CIA402_CMD_QUICK_STOP: return CIA402_CW_QUICK_STOP;
    case CIA402_CMD_FAULT_RESET: return CIA402_CW_FAULT_RESET;
    case CIA402_CMD_DISABLE_VOLTAGE:
    case CIA402_CMD_NONE:
        break;
    }
    return CIA402_CW_DISABLE_VOLTAGE;
}

enum cia402_cmd cia402_cmd_from_controlword(uint16_t cw)
{
    if (cw & 0x80)
        return CIA402_CMD_FAULT_RESET;
    /* Disable voltage (bit 1 low) takes precedence over quick stop (bit 2 low), as in the
     * standard's table, where both masks match 0x0000. */
    if ((cw & 0x82) == 0x00)
        return CIA402_CMD_DISABLE_VOLTAGE;
    if ((cw & 0x86) == 0x02)
        return CIA402_CMD_QUICK_STOP;
    if ((cw & 0x87) == 0x06)
        return CIA402_CMD_SHUTDOWN;
    if ((cw & 0x8F) == 0x07)
        return CIA402_CMD_SWITCH_ON;
    if ((cw & 0x8F) == 0x0F)
        return CIA402_CMD_ENABLE_OPERATION;
    return CIA402_CMD_NONE;
}

void cia402_drive_init(struct cia402_drive *d)
{
    d->state = CIA402_NOT_READY;
    d->last_cw = 0;
    d->fault_active = 0;
    d->error_code = 0;
    d->transition = 0;
}

static int go(struct cia402_drive *d, enum cia402_state to, int transition)
{
    d->state = to;
    d->transition = transition;
    return 1;
}

int cia402_drive_step(struct cia402_drive *d)
{
    if (d->state == CIA402_NOT_READY)
        return go(d, CIA402_SWITCH_ON_DISABLED, 1);
    if (d->state == CIA402_FAULT_REACTION)
        return go(d, CIA402_FAULT, 14);
    return 0;
}

int cia402_drive_controlword(struct cia402_drive *d, uint16_t cw)
{
    /* Bit 7 is the fault reset in FAULT alone; elsewhere the other bits are the command. */
    enum cia402_cmd c = cia402_cmd_from_controlword(
        d->state == CIA402_FAULT ? cw : (uint16_t)(cw & ~CIA402_CW_FAULT_RESET));
    int rising_reset = (cw & 0x80) && !(d->last_cw & 0x80);
    d->last_cw = cw;
    switch (d->state) {
    case CIA402_SWITCH_ON_DISABLED:
        if (c == CIA402_CMD_SHUTDOWN)
            return go(d, CIA402_READY_TO_SWITCH_ON, 2);
        break;
    case CIA402_READY_TO_SWITCH_ON:
        if (c == CIA402_CMD_SWITCH_ON)
            return go(d, CIA402_SWITCHED_ON, 3);
        if (c == CIA402_CMD_ENABLE_OPERATION) {
            go(d, CIA402_SWITCHED_ON, 3);  /* switch on and enable operation: 3, then 4 */
            return go(d, CIA402_OPERATION_ENABLED, 4);
        }
        if (c == CIA402_CMD_DISABLE_VOLTAGE || c == CIA402_CMD_QUICK_STOP)
            return go(d, CIA402_SWITCH_ON_DISABLED, 7);
        break;
    case CIA402_SWITCHED_ON:
        if (c == CIA402_CMD_ENABLE_OPERATION)
            return go(d, CIA402_OPERATION_ENABLED, 4);
        if (c == CIA402_CMD_SHUTDOWN)
            return go(d, CIA402_READY_TO_SWITCH_ON, 6);
        if (c == CIA402_CMD_DISABLE_VOLTAGE || c == CIA402_CMD_QUICK_STOP)
            return go(d, CIA402_SWITCH_ON_DISABLED, 10);
        break;
    case CIA402_OPERATION_ENABLED:
        if (c == CIA402_CMD_SWITCH_ON)
            return go(d, CIA402_SWITCHED_ON, 5);
        if (c == CIA402_CMD_SHUTDOWN)
            return go(d, CIA402_READY_TO_SWITCH_ON, 8);
        if (c == CIA402_CMD_DISABLE_VOLTAGE)
            return go(d, CIA402_SWITCH_ON_DISABLED, 9);
        if (c == CIA402_CMD_QUICK_STOP)
            return go(d, CIA402_QUICK_STOP_ACTIVE, 11);
        break;
    case CIA402_QUICK_STOP_ACTIVE:
        if (c == CIA402_CMD_DISABLE_VOLTAGE)
            return go(d, CIA402_SWITCH_ON_DISABLED, 12);
        if (c == CIA402_CMD_ENABLE_OPERATION)
            return go(d, CIA402_OPERATION_ENABLED, 16);
        break;
    case CIA402_FAULT:
        if (rising_reset && !d->fault_active) {
            d->error_code = 0;
            return go(d, CIA402_SWITCH_ON_DISABLED, 15);
        }
        break;
    case CIA402_NOT_READY:
    case CIA402_FAULT_REACTION:
    case CIA402_UNKNOWN:
        break;
    }
    return 0;
}

void cia402_drive_fault(struct cia402_drive *d, uint16_t code)
{
    d->fault_active = 1;
    d->error_code = code;
    if (d->state != CIA402_FAULT && d->state != CIA402_FAULT_REACTION)
        go(d, CIA402_FAULT_REACTION, 13);
}

void cia402_drive_fault_clear(struct cia402_drive *d)
{
    d->fault_active = 0;
}

int cia402_drive_quick_stop(struct cia402_drive *d)
{
    switch (d->state) {
    case CIA402_OPERATION_ENABLED: return go(d, CIA402_QUICK_STOP_ACTIVE, 11);
    case CIA402_SWITCHED_ON: return go(d, CIA402_SWITCH_ON_DISABLED, 10);
    case CIA402_READY_TO_SWITCH_ON: return go(d, CIA402_SWITCH_ON_DISABLED, 7);
    default: return 0;
    }
}

uint16_t cia402_drive_statusword(const struct cia402_drive *d)
{
    uint16_t sw = cia402_statusword_bits(d->state) | CIA402_SW_REMOTE;
    switch (d->state) {
    case CIA402_READY_TO_SWITCH_ON:
    case CIA402_SWITCHED_ON:
    case CIA402_OPERATION_ENABLED:
    case CIA402_QUICK_STOP_ACTIVE:
    case CIA402_FAULT_REACTION:
        sw |= CIA402_SW_VOLTAGE;
        break;
    default:
        break;
    }
    /* Quick stop (bit 5) is high whenever no quick stop is active, also in SOD and FAULT
     * (the masks of those states ignore it). */
    if (d->state == CIA402_SWITCH_ON_DISABLED || d->state == CIA402_FAULT)
        sw |= CIA402_SW_QUICK_STOP;
    return sw;
}

int cia402_drive_torque_enabled(const struct cia402_drive *d)
{
    return d->state == CIA402_OPERATION_ENABLED;
}

uint16_t cia402_master_next(enum cia402_state state, uint16_t last_cw)
{
    switch (state) {
    case CIA402_SWITCH_ON_DISABLED: return CIA402_CW_SHUTDOWN;
    case CIA402_READY_TO_SWITCH_ON: return CIA402_CW_SWITCH_ON;
    case CIA402_SWITCHED_ON:
    case CIA402_OPERATION_ENABLED: return CIA402_CW_ENABLE_OPERATION;
    case CIA402_FAULT:
        return (last_cw & CIA402_CW_FAULT_RESET) ? CIA402_CW_DISABLE_VOLTAGE
                                                 : CIA402_CW_FAULT_RESET;
    case CIA402_QUICK_STOP_ACTIVE:
    case CIA402_FAULT_REACTION:
    case CIA402_NOT_READY:
    case CIA402_UNKNOWN:
        break;
    }
    return CIA402_CW_DISABLE_VOLTAGE;
}
