/*
 * The CiA 402 drive that pendulum-sim --drive can emulates: a CANopen slave in cyclic
 * synchronous torque mode (daemon/can/pendulum-drive.eds is its object dictionary), between
 * the CAN bus and the plant's cart force.
 *
 * The logic (dcan_frame, dcan_tick, dcan_step) is pure: frames and times in, frames queued in
 * tx[] out, so the unit tests run it against the bridge's logic without sockets; drive_link.h
 * puts it on a SocketCAN socket for the simulator's loop.
 *
 * It behaves as a real drive does, obeying whoever speaks to it (telling friend from foe is the
 * master's business, not the drive's):
 * - NMT start, stop, pre-operational, reset. Stop or pre-operational while the power stage is
 *   on is the end of the master's connection: the reaction 0x6007 configures (default 3: quick
 *   stop, then switch on disabled; 0 holds the torque, as such a drive would).
 * - Expedited SDO on a dictionary of rows (one per sub-index, the objects of the EDS): a
 *   transfer to a missing object or sub-index, of the wrong length, or a write of a read-only
 *   object, is aborted with CiA 301's code; mapping writes are accepted only as the link maps.
 * - Heartbeat producer (0x1017) and consumer of the master's heartbeat (0x1016:01, 0: off).
 * - Operational: the RPDO last received is applied at each SYNC (controlword to the CiA 402
 *   machine, target torque clipped to 0x6072 while OPERATION_ENABLED in mode 10, statusword
 *   bit 11 while it is clipped, zero torque otherwise) and the SYNC is answered by the TPDO.
 * - The RPDO watchdog (0x2003, ms, on the caller's clock) is fed by each SYNC that applies a
 *   new RPDO, and armed by the first; it and the heartbeat consumer each quick-stop the drive,
 *   zero its torque and send an EMCY (0x8250, 0x8130).
 * - The torque follows its target through a first-order lag (the current loop), and the cart
 *   force is the torque actual times rated torque times force per torque.
 */
#ifndef PENDULUM_SIM_DRIVE_CAN_H
#define PENDULUM_SIM_DRIVE_CAN_H

#include <stddef.h>
#include <stdint.h>

#include "pendulum/canopen.h"
#include "pendulum/cia402.h"

#ifdef __cplusplus
extern "C" {
#endif

#define DCAN_TX_MAX 16

struct dcan_config {
    int node;               /* 1..127 */
    int hb_ms;              /* heartbeat period at power-on (0x1017), ms */
    int watchdog_ms;        /* RPDO timeout at power-on (0x2003), ms, 0: off */
    double current_lag;     /* time constant of the current loop, s (0: none) */
    struct co_scale scale;  /* rated torque, force per torque, torque limit at power-on */
};
void dcan_config_default(struct dcan_config *c);

struct dcan {
    struct dcan_config c;
    struct cia402_drive sm;
    enum co_nmt_state nmt;
    /* the dictionary's writable values */
    int8_t mode;
    uint16_t hb_ms, watchdog_ms, max_torque;
    uint32_t consumer;            /* 0x1016:01: node << 16 | ms */
    int16_t abort_option;         /* 0x6007: the reaction to the master's connection ending */
    uint8_t sync_overflow;        /* 0x1019 */
    uint32_t cycle_us;            /* 0x1006 (kept, not used: the SYNCs are the clock) */
    uint32_t rpdo_cob, tpdo_cob;  /* 0x1400:01, 0x1800:01 */
    uint8_t rpdo_type, tpdo_type;
    uint32_t rmap[CO_RPDO1_NMAP + 1], tmap[CO_TPDO1_NMAP + 1];  /* [0] the count */
    /* process data */
    struct co_rpdo1 rpdo;         /* the last received */
    int rpdo_seen;
    int rpdo_new;                 /* one came since the last SYNC: that SYNC feeds the watchdog */
    int limited;                  /* the last SYNC's target was clipped to 0x6072: bit 11 */
    int16_t target;               /* per mille, applied at the last SYNC */
    double torque;                /* per mille, after the current loop */
    uint32_t applied_seq;         /* sample_seq of the RPDO applied at the last SYNC */
    uint8_t sync_counter;
    int64_t syncs;                /* SYNCs acted on (operational) */
    struct co_watchdog rpdo_wd, hb_wd;
    int64_t next_hb_ns;
    int64_t watchdog_trips, hb_trips, emcys, frames_bad;
    int64_t last_trip_ns;         /* when a watchdog last fired, -1 never */
    struct co_frame tx[DCAN_TX_MAX];
    int ntx;
    int64_t tx_dropped;
};

/** Power-on at @p now_ns: bootup heartbeat queued, pre-operational, SWITCH_ON_DISABLED. */
void dcan_init(struct dcan *d, const struct dcan_config *c, int64_t now_ns);
/** A frame from the bus. @return 1 when it was a SYNC acted on (the torque target changed
 *  hands: the caller may step the plant), else 0. */
int dcan_frame(struct dcan *d, const struct co_frame *f, int64_t now_ns);
/** Heartbeat producer and the two watchdogs, on the caller's clock. */
void dcan_tick(struct dcan *d, int64_t now_ns);
/** Advances the current loop by @p dt seconds. @return the cart force, N. */
double dcan_step(struct dcan *d, double dt);
/** The cart force of the present torque, N. */
double dcan_force(const struct dcan *d);

/** The object dictionary, row by row (each sub-index a row): for the tests that hold it
 *  against the EDS. @return 0, or -1 past the last row. */
size_t dcan_object_count(void);
int dcan_object(size_t i, uint16_t *index, uint8_t *sub, uint8_t *size, int *writable);

#ifdef __cplusplus
}
#endif

#endif
