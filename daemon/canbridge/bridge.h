/*
 * The CAN bridge's logic, the CANopen master of one CiA 402 drive in cyclic synchronous torque
 * mode, without sockets or clocks: main.c feeds it events with the monotonic time (frames
 * received, error frames, force commands, the link's flags, timer ticks) and sends the frames
 * it queues in tx[], in order. tests/canbridge/test_bridge.cc runs it against a drive model.
 *
 * Phases: LINK_DOWN (no usable interface) -> SDO (NMT pre-operational, the PDO mapping, CST
 * mode 10, the heartbeat and watchdog times written by expedited SDO, each answered before the
 * next) -> ENABLE (NMT start; every period an RPDO with the controlword cia402_master_next
 * gives and zero torque, then SYNC) -> RUN (OPERATION_ENABLED: the commanded torque).
 * A fault (bus-off, the interface down, no heartbeat, an EMCY with an error, the drive leaving
 * OPERATION_ENABLED) sets link_fault and goes back to ENABLE (or SDO, or LINK_DOWN); ENABLE
 * after a fault first sees the drive out of OPERATION_ENABLED (disable voltage) so that the
 * force is cut at the drive too, and RUN again is counted in `recoveries`.
 *
 * Cycles: each force command sends RPDO then SYNC at once; without commands the bridge's own
 * timer sends them every period from 1.5 periods after the last one (so that a command late by
 * less than half a period still gets its own SYNC): the commanded torque up to zero_after,
 * then zero torque, then from quick_stop_after the quick stop controlword. Commands that come
 * back re-enable the drive. In lockstep the timer sends cycles only until the first command.
 */
#ifndef PENDULUM_CANBRIDGE_BRIDGE_H
#define PENDULUM_CANBRIDGE_BRIDGE_H

#include <stdint.h>

#include "pendulum/canopen.h"
#include "pendulum/cia402.h"

#define BRIDGE_TX_MAX 8
#define BRIDGE_SDO_MAX 24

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
    double boot_retry;         /* wait after a failed boot before the next, s */
    double bus_off_hold;       /* bus-off clears on a drive frame this long after it, s */
    int lockstep;              /* 1: SYNC only on commands once the first has come */
    struct co_scale scale;
};

/** Defaults: node 1, master 127 at 100 ms, drive heartbeat 100 ms (timeout 0.35 s), watchdog
 *  20 ms, 5 ms period, zero after 50 ms, quick stop after 200 ms, 0.5 N m rated, 100 N/(N m),
 *  900 per mille (45 N). */
void bridge_config_default(struct bridge_config *c);
/** @return NULL when usable, else a static string naming the offending key and why. */
const char *bridge_config_check(const struct bridge_config *c, const char **key);

enum bridge_phase {
    BRIDGE_LINK_DOWN,
    BRIDGE_SDO,
    BRIDGE_ENABLE,
    BRIDGE_RUN,
};
const char *bridge_phase_name(enum bridge_phase p);

/* Values of drive_status_t.BUS_* and LINK_* (checked by the test against the generated type). */
enum bridge_bus { BRIDGE_BUS_ACTIVE, BRIDGE_BUS_WARNING, BRIDGE_BUS_PASSIVE, BRIDGE_BUS_OFF,
                  BRIDGE_BUS_DOWN };
enum bridge_fault { BRIDGE_FAULT_OK, BRIDGE_FAULT_BOOT, BRIDGE_FAULT_BUS_OFF, BRIDGE_FAULT_DOWN,
                    BRIDGE_FAULT_HEARTBEAT, BRIDGE_FAULT_EMCY, BRIDGE_FAULT_SDO };
const char *bridge_fault_name(enum bridge_fault f);

struct bridge_sdo_step {
    uint16_t index;
    uint8_t sub, size;
    uint32_t value;
};

struct bridge {
    struct bridge_config c;
    enum bridge_phase phase;
    enum bridge_bus bus;
    enum bridge_fault fault;
    int changed;               /* something worth publishing at once happened */

    /* boot */
    struct bridge_sdo_step sdo[BRIDGE_SDO_MAX];
    int n_sdo, sdo_step, sdo_tries;
    int64_t sdo_deadline_ns;
    int64_t boot_at_ns;        /* SDO phase: when to (re)start; -1 started */
    int seen_disabled;         /* ENABLE: the drive was seen out of OPERATION_ENABLED */
    int64_t bus_off_ns;        /* when bus-off was seen, -1 none */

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

    /* what the bridge sends */
    uint16_t controlword;
    int16_t torque_target;
    int16_t cmd_permille;      /* the last command's torque */
    int64_t cmd_ns;            /* the last command's arrival, -1 none yet */
    int64_t sample_seq;        /* -1 none */
    uint8_t sync_counter;
    int64_t next_cycle_ns;
    int64_t next_master_hb_ns;

    /* counters */
    int64_t frames_rx, frames_tx, frames_bad, error_frames, emcy_count, recoveries;
    int64_t syncs, saturated, tx_dropped;

    struct co_frame tx[BRIDGE_TX_MAX];
    int ntx;
};

void bridge_init(struct bridge *b, const struct bridge_config *c, int64_t now_ns);
/** The interface is usable (up and bound) or not, as main.c finds it. */
void bridge_link(struct bridge *b, int up, int64_t now_ns);
/** A data frame from the bus. */
void bridge_frame(struct bridge *b, const struct co_frame *f, int64_t now_ns);
/** An error frame (CAN_ERR_FLAG): @p err_class the identifier's CAN_ERR_* bits, @p data its
 *  8 data bytes. */
void bridge_error_frame(struct bridge *b, uint32_t err_class, const uint8_t data[8],
                        int64_t now_ns);
/** A PENDULUM_FORCE command: RPDO and SYNC are queued at once. */
void bridge_command(struct bridge *b, double force, int enable, int64_t sample_seq,
                    int64_t now_ns);
/** Timers: the own SYNC, SDO timeouts, boot retries, the heartbeats. Call it at least every
 *  period; @return the time of the next deadline, ns. */
int64_t bridge_tick(struct bridge *b, int64_t now_ns);
/** The state as published: STATE_FAULT while a fault other than BOOT is present. */
enum cia402_state bridge_reported_state(const struct bridge *b);
/** Cart force of the drive's torque actual, N. */
double bridge_force_actual(const struct bridge *b);

#endif
