/*
 * The CiA 402 (IEC 61800-7-201) power drive state machine, pure: the statusword decoding and
 * controlword commands with the standard masks, the drive's transitions (the emulator's side)
 * and the master's choice of the next controlword (the bridge's side).
 *
 * State numbers are drive_status_t.STATE_* (lcmtypes/drive_status_t.lcm); the enum below keeps
 * them equal, and tests/common/test_cia402.cc checks it against the generated type.
 *
 * Transitions (numbers as in CiA 402 figure "state machine"):
 *   0 start -> NOT_READY, 1 NOT_READY -> SWITCH_ON_DISABLED (both automatic, cia402_drive_step),
 *   2 SOD -> READY on shutdown, 3 READY -> SWITCHED_ON on switch on (and on enable operation,
 *   which goes on to 4 at once),
 *   4 SWITCHED_ON -> OP_ENABLED on enable operation, 5 OP_ENABLED -> SWITCHED_ON on disable
 *   operation, 6 SWITCHED_ON -> READY and 8 OP_ENABLED -> READY on shutdown,
 *   7 READY, 9 OP_ENABLED, 10 SWITCHED_ON -> SOD on disable voltage (7 and 10 also on quick stop),
 *   11 OP_ENABLED -> QUICK_STOP on quick stop, 12 QUICK_STOP -> SOD on disable voltage,
 *   16 QUICK_STOP -> OP_ENABLED on enable operation (quick stop option code 6: stay in quick
 *   stop until told), 13 any -> FAULT_REACTION on a fault, 14 FAULT_REACTION -> FAULT
 *   (automatic once the reaction is done), 15 FAULT -> SOD on a rising edge of fault reset
 *   (bit 7), only once the fault cause is gone. Bit 7 means fault reset in FAULT alone: in any
 *   other state the controlword's other bits are the command.
 */
#ifndef PENDULUM_CIA402_H
#define PENDULUM_CIA402_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum cia402_state {
    CIA402_NOT_READY = 0,
    CIA402_SWITCH_ON_DISABLED = 1,
    CIA402_READY_TO_SWITCH_ON = 2,
    CIA402_SWITCHED_ON = 3,
    CIA402_OPERATION_ENABLED = 4,
    CIA402_QUICK_STOP_ACTIVE = 5,
    CIA402_FAULT_REACTION = 6,
    CIA402_FAULT = 7,
    CIA402_UNKNOWN = 8,  /* a statusword that matches no state */
};
const char *cia402_state_name(enum cia402_state s);

/* Statusword bits. */
#define CIA402_SW_READY 0x0001u
#define CIA402_SW_SWITCHED_ON 0x0002u
#define CIA402_SW_OP_ENABLED 0x0004u
#define CIA402_SW_FAULT 0x0008u
#define CIA402_SW_VOLTAGE 0x0010u
#define CIA402_SW_QUICK_STOP 0x0020u  /* low while a quick stop is active */
#define CIA402_SW_SOD 0x0040u
#define CIA402_SW_WARNING 0x0080u
#define CIA402_SW_REMOTE 0x0200u
#define CIA402_SW_TARGET_REACHED 0x0400u
#define CIA402_SW_LIMIT 0x0800u       /* internal limit active (torque limited) */

/** The state a statusword shows, by the standard masks (0x4F for NOT_READY, SOD, FAULT and
 *  FAULT_REACTION, 0x6F for the others); CIA402_UNKNOWN when none matches. */
enum cia402_state cia402_state_from_statusword(uint16_t sw);
/** The state's bits (under its mask) of a statusword, with nothing else set. */
uint16_t cia402_statusword_bits(enum cia402_state s);

/* Controlword commands. */
enum cia402_cmd {
    CIA402_CMD_NONE = 0,        /* matches no command (e.g. 0x0001): no transition */
    CIA402_CMD_SHUTDOWN,        /* 0x0006: mask 0x87 */
    CIA402_CMD_SWITCH_ON,       /* 0x0007: mask 0x8F (also "disable operation") */
    CIA402_CMD_ENABLE_OPERATION,/* 0x000F: mask 0x8F */
    CIA402_CMD_DISABLE_VOLTAGE, /* 0x0000: mask 0x82 */
    CIA402_CMD_QUICK_STOP,      /* 0x0002: mask 0x86 */
    CIA402_CMD_FAULT_RESET,     /* 0x0080: bit 7 (acted on at its rising edge) */
};
const char *cia402_cmd_name(enum cia402_cmd c);
#define CIA402_CW_SHUTDOWN 0x0006u
#define CIA402_CW_SWITCH_ON 0x0007u
#define CIA402_CW_ENABLE_OPERATION 0x000Fu
#define CIA402_CW_DISABLE_VOLTAGE 0x0000u
#define CIA402_CW_QUICK_STOP 0x0002u
#define CIA402_CW_FAULT_RESET 0x0080u
/** The controlword of a command (CIA402_CMD_NONE gives 0x0000, which is disable voltage). */
uint16_t cia402_controlword(enum cia402_cmd c);
/** The command a controlword carries by the standard masks; bit 7 set is FAULT_RESET. */
enum cia402_cmd cia402_cmd_from_controlword(uint16_t cw);

/* ---- the drive's side ---- */
struct cia402_drive {
    enum cia402_state state;
    uint16_t last_cw;     /* for the fault reset edge */
    int fault_active;     /* the fault's cause is present: a reset does not clear it */
    uint16_t error_code;  /* 0x603F: the last fault's code, 0 after a successful reset */
    int transition;       /* number of the last transition taken, -1 none */
};
/** Power-on: NOT_READY (transition 0). */
void cia402_drive_init(struct cia402_drive *d);
/** The automatic transitions: 1 (NOT_READY -> SOD) and 14 (FAULT_REACTION -> FAULT, the
 *  reaction here being immediate: torque off). @return 1 when a transition was taken. */
int cia402_drive_step(struct cia402_drive *d);
/** A controlword received. @return 1 when a transition was taken. */
int cia402_drive_controlword(struct cia402_drive *d, uint16_t cw);
/** A fault with code @p code arose (transition 13 unless already in fault). The cause stays
 *  until cia402_drive_fault_clear. */
void cia402_drive_fault(struct cia402_drive *d, uint16_t code);
/** The fault's cause is gone: a fault reset may now leave FAULT. */
void cia402_drive_fault_clear(struct cia402_drive *d);
/** A quick stop the drive itself decides (e.g. its RPDO watchdog): transition 11 from
 *  OP_ENABLED; from SWITCHED_ON or READY, to SOD as on a quick stop command. */
int cia402_drive_quick_stop(struct cia402_drive *d);
/** The statusword: the state's bits, voltage enabled from READY on, remote always. */
uint16_t cia402_drive_statusword(const struct cia402_drive *d);
/** 1 when the drive applies torque (OPERATION_ENABLED only). */
int cia402_drive_torque_enabled(const struct cia402_drive *d);

/* ---- the master's side ---- */
/**
 * The controlword that moves a drive in @p state one transition towards OPERATION_ENABLED and
 * then keeps it there. A fault reset needs a rising edge: from FAULT, @p last_cw with bit 7
 * set gives 0x0000 first and 0x0080 the period after. From QUICK_STOP_ACTIVE it goes through
 * SOD (disable voltage), as a quick stop ends in a fresh enable, not a resumed one.
 */
uint16_t cia402_master_next(enum cia402_state state, uint16_t last_cw);

#ifdef __cplusplus
}
#endif

#endif
