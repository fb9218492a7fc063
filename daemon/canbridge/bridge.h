/*
 * The CAN bridge's logic, the CANopen master of one CiA 402 drive in cyclic synchronous torque
 * mode, without sockets or clocks: main.c feeds it events with the monotonic time (frames
 * received, error frames, force commands, operator resets, the link's flags, timer ticks) and
 * sends the frames it queues in tx[], in order. tests/can/test_bridge.cc runs it against a drive
 * model, tests/can/test_link.cc against the drive emulator.
 *
 * Phases: LINK_DOWN (no usable interface) -> SDO (NMT pre-operational, the PDO mapping, CST
 * mode 10, the torque limit, the abort connection reaction, the heartbeat and watchdog times
 * written by expedited SDO, each answered before the next, then each safety object read back)
 * -> ENABLE (NMT start; every period an RPDO with the controlword cia402_master_next gives and
 * zero torque, then SYNC) -> RUN (OPERATION_ENABLED: the commanded torque). HALTED: the drive
 * taken to its safe state after a fault that needs the operator.
 *
 * The bridge is the only master of its node: it knows at every SYNC what the drive applied.
 * - Each TPDO answers the oldest SYNC not yet answered, and must agree with what the bridge sent
 *   for it: the sample echo, a state the controlword it sent can lead to, mode 10, and (in RUN,
 *   enabled) the torque actual among the targets the drive could be following: those sent
 *   from torque_lag (the current loop's) before its SYNC, plus as long again as its TPDO was
 *   late (a drive that stalled applies an older one; TPDOs that come in a burst, a stalled
 *   drive catching up, share the window of the first), within torque_tolerance; and no
 *   statusword bit 11. A SYNC still without its TPDO
 *   tpdo_periods (2) after it went (time the bridge itself was stalled not counted), a TPDO that
 *   answers no SYNC, a heartbeat that says the node is not operational, a
 *   boot-up while enabled, a drive FAULT, an EMCY with an error, and a safety object that reads
 *   back other than written (after boot, and again every readback_period) are faults.
 * - Intrusion: a frame with an identifier only this master sends (NMT, SYNC, RPDO1, an SDO
 *   download to the node, a heartbeat with the master's node id) that it did not send itself:
 *   a fault, or with intrusion_warn a warning. An SDO upload by another node (a service tool
 *   reading): a warning.
 *
 * Faults of the drive or of its bus (the drive's FAULT, a drive EMCY, a mismatch, an intrusion,
 * a configuration changed, the node stopped or rebooted) take the drive to its safe state at
 * once: an RPDO with disable voltage and its SYNC, then NMT stop, so that no PDO is processed.
 * The bridge then stays HALTED until bridge_reset() (the operator's FAULT_RESET), or with
 * auto_reset for boot_retry, and boots the drive again. Faults of the link alone (bus-off, the
 * interface down, no heartbeat, TPDOs missing, the drive's own watchdog or heartbeat consumer
 * tripping: the master went quiet) cut the torque at once, the drive disabled from the next
 * SYNC, and recover by themselves through a disabled drive (counted in `recoveries`).
 *
 * Cycles: each force command sends RPDO then SYNC; commands that arrive together (a drain
 * after a stall) send one cycle, the newest (bridge_command_end). Without commands the bridge's
 * own timer sends them every period from 1.5 periods after the last one (so that a command late
 * by less than half a period still gets its own SYNC): the commanded torque up to zero_after,
 * then zero torque, then from quick_stop_after the quick stop controlword. Commands that come
 * back re-enable the drive. In lockstep the timer sends cycles only until the first command.
 */
#ifndef PENDULUM_CANBRIDGE_BRIDGE_H
#define PENDULUM_CANBRIDGE_BRIDGE_H

#include <stdint.h>

#include "pendulum/canopen.h"
#include "pendulum/cia402.h"

#define BRIDGE_TX_MAX 12
#define BRIDGE_SDO_MAX 24
#define BRIDGE_READBACK_MAX 8
#define BRIDGE_CYCLES 32           /* SYNCs remembered (a power of two): 160 ms at 5 ms */
#define BRIDGE_REASON_MAX 96

struct bridge_config {
    int node;                  /* the drive's node id, 1..127 */
    int master_node;           /* the bridge's own node id for its heartbeat, 0: none */
    int master_hb_ms;          /* the bridge's heartbeat period, ms */
    int drive_hb_ms;           /* written to the drive's 0x1017, ms (> 0) */
    double hb_timeout;         /* no drive heartbeat for this long is a fault, s */
    int drive_watchdog_ms;     /* written to the drive's 0x2003 (RPDO timeout), ms, 0: off */
    int drive_consumer_ms;     /* written to the drive's 0x1016:01 for master_node, 0: none */
    double period;             /* control period: the own timer's SYNC period, s */
    double zero_after;         /* command age after which the torque is zero, s */
    double quick_stop_after;   /* command age after which the drive is quick-stopped, s */
    double sdo_timeout;        /* an SDO unanswered this long is sent again, s */
    int sdo_retries;           /* sends of one SDO before the boot fails */
    double boot_retry;         /* wait after a failed boot before the next, s; with
                                  auto_reset, also the wait before a reset */
    double bus_off_hold;       /* bus-off clears on a drive frame this long after it, s */
    int lockstep;              /* 1: SYNC only on commands once the first has come */
    int torque_tolerance;      /* per mille: torque actual off its window by more is a fault */
    double torque_lag;         /* s the current loop may take to follow a target */
    int tpdo_periods;          /* a SYNC this many periods without its TPDO is a fault (>= 2) */
    double readback_period;    /* s between read-backs of the safety objects in RUN, 0: never */
    int intrusion_warn;        /* 1: another master's frames are a warning, not a fault */
    int auto_reset;            /* 1: a fault of the drive is reset without the operator */
    struct co_scale scale;
};

/** Defaults: node 1, master 127 at 100 ms, drive heartbeat 100 ms (timeout 0.35 s), watchdog
 *  20 ms, 5 ms period, zero after 50 ms, quick stop after 200 ms, 0.5 N m rated, 100 N/(N m),
 *  900 per mille (45 N), tolerance 10 per mille, read back every 1 s, intrusion a fault,
 *  no automatic reset. */
void bridge_config_default(struct bridge_config *c);
/** @return NULL when usable, else a static string naming the offending key and why. */
const char *bridge_config_check(const struct bridge_config *c, const char **key);

enum bridge_phase {
    BRIDGE_LINK_DOWN,
    BRIDGE_SDO,
    BRIDGE_ENABLE,
    BRIDGE_RUN,
    BRIDGE_HALTED,             /* the drive disabled and stopped: waiting for a reset */
};
const char *bridge_phase_name(enum bridge_phase p);

/* Values of drive_status_t.BUS_*, LINK_*, WARN_* and RESET_* (checked by the test against the
 * generated type). */
enum bridge_bus { BRIDGE_BUS_ACTIVE, BRIDGE_BUS_WARNING, BRIDGE_BUS_PASSIVE, BRIDGE_BUS_OFF,
                  BRIDGE_BUS_DOWN };
enum bridge_fault {
    BRIDGE_FAULT_OK,
    BRIDGE_FAULT_BOOT,
    BRIDGE_FAULT_BUS_OFF,
    BRIDGE_FAULT_DOWN,
    BRIDGE_FAULT_HEARTBEAT,
    BRIDGE_FAULT_EMCY,         /* an EMCY with an error from the drive */
    BRIDGE_FAULT_SDO,
    BRIDGE_FAULT_DRIVE,        /* the drive's statusword says FAULT */
    BRIDGE_FAULT_NMT,          /* the drive's heartbeat says it is not operational */
    BRIDGE_FAULT_REBOOT,       /* the drive booted while enabled */
    BRIDGE_FAULT_TPDO_MISSING, /* a SYNC two periods without its TPDO (the link's) */
    BRIDGE_FAULT_MISMATCH,     /* a TPDO disagrees with what was sent, or answers no SYNC */
    BRIDGE_FAULT_INTRUSION,    /* another node commands the drive */
    BRIDGE_FAULT_CONFIG,       /* a safety object reads back other than written */
    BRIDGE_FAULT_WATCHDOG,     /* the drive's own watchdog stopped it: the master went quiet */
};
const char *bridge_fault_name(enum bridge_fault f);
/** 1 for the faults that HALT the drive until a reset (the drive's and the bus's), 0 for those
 *  of the link alone, which recover by themselves. */
int bridge_fault_latches(enum bridge_fault f);

enum bridge_warning { BRIDGE_WARN_NONE, BRIDGE_WARN_SDO_READ, BRIDGE_WARN_INTRUSION };
enum bridge_reset { BRIDGE_RESET_NONE, BRIDGE_RESET_OPERATOR, BRIDGE_RESET_AUTO,
                    BRIDGE_RESET_LINK };

struct bridge_sdo_step {
    uint16_t index;
    uint8_t sub, size;
    uint32_t value;
};

/* One SYNC sent: what its TPDO must agree with, and when it went. */
struct bridge_cycle {
    uint16_t controlword;
    int16_t torque;
    uint8_t sample8;
    int64_t sent_ns;
    int64_t wait_ns;           /* its TPDO's deadline counts from here (a stall moves it) */
};

struct bridge {
    struct bridge_config c;
    enum bridge_phase phase;
    enum bridge_bus bus;
    enum bridge_fault fault;
    char reason[BRIDGE_REASON_MAX];  /* the fault's cause in words ("" with FAULT_OK) */
    int changed;               /* something worth publishing at once happened */

    /* boot: the writes, then the read-backs */
    struct bridge_sdo_step sdo[BRIDGE_SDO_MAX];
    int n_sdo, sdo_step, sdo_tries;
    int64_t sdo_deadline_ns;
    int64_t boot_at_ns;        /* SDO phase: when to (re)start; -1 started */
    int seen_disabled;         /* ENABLE: the drive was seen out of OPERATION_ENABLED */
    int64_t bus_off_ns;        /* when bus-off was seen, -1 none */

    /* the safety objects read back (after boot, and in RUN every readback_period) */
    struct bridge_sdo_step rb[BRIDGE_READBACK_MAX];
    int n_rb, rb_step, rb_tries;  /* rb_step -1: no read-back under way */
    int64_t rb_deadline_ns, rb_next_ns;

    /* the drive as its frames say */
    uint16_t statusword;
    enum cia402_state state;
    int16_t torque_actual;
    uint16_t error_code;
    int8_t op_mode;
    uint16_t emcy_code;
    enum co_nmt_state nmt;
    int64_t last_hb_ns;        /* -1 none yet */
    struct co_watchdog hb;
    int operational_seen;      /* a TPDO came since NMT start: heartbeats must say so */
    int stopped_itself;        /* the drive's own watchdog stopped it (its EMCY): until it is
                                  enabled again, a quick stop or a disabled state is no news */

    /* the SYNCs sent and not yet answered */
    struct bridge_cycle cycles[BRIDGE_CYCLES];
    unsigned cycle_head;       /* cycles sent since the node was started */
    int pending;               /* of them, not answered yet */
    int64_t last_tick_ns;      /* bridge_tick's last call: a longer gap is a stall of ours */
    int cycles_valid;          /* of cycles[], those of this node's start (at most all) */
    int64_t tpdo_ns;           /* the last TPDO's arrival, and the start of the targets it */
    int64_t window_from_ns;    /*   could have been following */

    /* what the bridge sends */
    uint16_t controlword;
    int16_t torque_target;
    int16_t cmd_permille;      /* the last command's torque */
    int64_t cmd_ns;            /* the last command's arrival, -1 none yet */
    int cmd_new;               /* a command came that has not had its cycle yet */
    int64_t sample_seq;        /* -1 none */
    uint8_t sync_counter;
    int64_t next_cycle_ns;
    int64_t next_master_hb_ns;
    int64_t halted_ns;         /* when HALTED began */
    int64_t restop_ns;         /* HALTED: the safe state may be sent again from then */

    /* counters */
    int64_t frames_rx, frames_tx, frames_bad, error_frames, emcy_count, recoveries;
    int64_t syncs, saturated, tx_dropped;
    int64_t intrusions;        /* frames only this master may send, from another node */
    int64_t sdo_reads_foreign; /* SDO uploads by another node */
    int64_t tpdo_missing, tpdo_extra, mismatches, readbacks, boots_enabled;
    int64_t warnings, resets, restops;
    enum bridge_warning warning;      /* the last warning */
    enum bridge_reset last_reset;     /* how the last fault ended */

    struct co_frame tx[BRIDGE_TX_MAX];
    int ntx;
};

void bridge_init(struct bridge *b, const struct bridge_config *c, int64_t now_ns);
/** The interface is usable (up and bound) or not, as main.c finds it. */
void bridge_link(struct bridge *b, int up, int64_t now_ns);
/** A data frame from the bus (another node's: the socket does not hear its own). */
void bridge_frame(struct bridge *b, const struct co_frame *f, int64_t now_ns);
/** An error frame (CAN_ERR_FLAG): @p err_class the identifier's CAN_ERR_* bits, @p data its
 *  8 data bytes. */
void bridge_error_frame(struct bridge *b, uint32_t err_class, const uint8_t data[8],
                        int64_t now_ns);
/** A PENDULUM_FORCE command. Its cycle (RPDO and SYNC) is queued by bridge_command_end, once
 *  for every command that came in one drain: the newest. */
void bridge_command(struct bridge *b, double force, int enable, int64_t sample_seq,
                    int64_t now_ns);
/** The end of a drain of commands: the newest one's cycle, if one came. */
void bridge_command_end(struct bridge *b, int64_t now_ns);
/** The operator's FAULT_RESET: a HALTED bridge boots the drive again. @return 1 when there
 *  was a fault to reset, 0 otherwise. */
int bridge_reset(struct bridge *b, int64_t now_ns);
/** Timers: the own SYNC, SDO timeouts and read-backs, boot retries, the heartbeats. Call it at
 *  least every period; @return the time of the next deadline, ns. */
int64_t bridge_tick(struct bridge *b, int64_t now_ns);
/** The state as published: STATE_FAULT while a fault other than BOOT is present. */
enum cia402_state bridge_reported_state(const struct bridge *b);
/** Cart force of the drive's torque actual, N. */
double bridge_force_actual(const struct bridge *b);

#endif
