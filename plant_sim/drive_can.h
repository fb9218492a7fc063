/*
 * The CiA 402 drive that pendulum-sim --drive can emulates: a CANopen slave in cyclic
 * synchronous torque mode (daemon/can/pendulum-drive.eds is its object dictionary), between
 * the CAN bus and the plant's cart force.
 *
 * The logic (dcan_frame, dcan_tick, dcan_step) is pure: frames and times in, frames queued in
 * tx[] out, so the unit tests run it against the bridge's logic without sockets; drive_link.h
 * puts it on a SocketCAN socket for the simulator's loop.
 *
 * Behaviour: NMT (start, stop, pre-operational, reset), expedited SDO on the dictionary
 * (mapping writes accepted only as the link maps them), heartbeat producer (0x1017), consumer
 * of the master's heartbeat (0x1016:01, 0: off). Operational: the RPDO received before a SYNC
 * is applied at that SYNC (controlword to the CiA 402 machine, target torque clipped to 0x6072
 * while OPERATION_ENABLED in mode 10, zero otherwise) and answered by the TPDO. The RPDO
 * watchdog (0x2003, ms, on the caller's clock, armed by the first RPDO while operational) and the
 * heartbeat consumer each quick-stop the drive, zero its torque and send an EMCY (0x8250,
 * 0x8130). The torque follows its target through a first-order lag (the current loop), and
 * the cart force is the torque actual times rated torque times force per torque.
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
    uint32_t rpdo_cob, tpdo_cob;  /* 0x1400:01, 0x1800:01 */
    uint8_t rpdo_type, tpdo_type;
    uint32_t rmap[CO_RPDO1_NMAP + 1], tmap[CO_TPDO1_NMAP + 1];  /* [0] the count */
    /* process data */
    struct co_rpdo1 rpdo;         /* the last received */
    int rpdo_seen;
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

#ifdef __cplusplus
}
#endif

#endif
