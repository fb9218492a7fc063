/* The emulated CiA 402 drive: see drive_can.h. */
#include "drive_can.h"

#include <math.h>
#include <string.h>

#define MS_NS 1000000LL

void dcan_config_default(struct dcan_config *c)
{
    c->node = 1;
    c->hb_ms = 100;
    c->watchdog_ms = 20;
    c->current_lag = 0.0005;
    co_scale_default(&c->scale);
}

static void queue(struct dcan *d, const struct co_frame *f)
{
    if (d->ntx >= DCAN_TX_MAX) {
        d->tx_dropped++;
        return;
    }
    d->tx[d->ntx++] = *f;
}

static void power_on(struct dcan *d, int64_t now)
{
    const struct dcan_config *c = &d->c;
    cia402_drive_init(&d->sm);
    cia402_drive_step(&d->sm);
    d->mode = 0;
    d->hb_ms = (uint16_t)c->hb_ms;
    d->watchdog_ms = (uint16_t)c->watchdog_ms;
    d->max_torque = (uint16_t)c->scale.max_permille;
    d->consumer = 0;
    d->abort_option = CO_ABORT_QUICK_STOP;
    d->sync_overflow = CO_SYNC_OVERFLOW;
    d->cycle_us = 0;
    d->limited = 0;
    d->rpdo_new = 0;
    d->rpdo_cob = co_cob_id(CO_FC_RPDO1, c->node);
    d->tpdo_cob = co_cob_id(CO_FC_TPDO1, c->node);
    d->rpdo_type = d->tpdo_type = 1;
    d->rmap[0] = CO_RPDO1_NMAP;
    memcpy(d->rmap + 1, co_rpdo1_map, sizeof co_rpdo1_map);
    d->tmap[0] = CO_TPDO1_NMAP;
    memcpy(d->tmap + 1, co_tpdo1_map, sizeof co_tpdo1_map);
    memset(&d->rpdo, 0, sizeof d->rpdo);
    d->rpdo_seen = 0;
    d->target = 0;
    d->torque = 0.0;
    co_watchdog_init(&d->rpdo_wd, (int64_t)d->watchdog_ms * MS_NS);
    co_watchdog_init(&d->hb_wd, 0);
    struct co_frame f;
    co_heartbeat_encode(&f, c->node, CO_STATE_BOOTUP);
    queue(d, &f);
    d->nmt = CO_STATE_PRE_OPERATIONAL;
    d->next_hb_ns = now + (int64_t)d->hb_ms * MS_NS;
}

void dcan_init(struct dcan *d, const struct dcan_config *c, int64_t now_ns)
{
    memset(d, 0, sizeof *d);
    d->c = *c;
    d->last_trip_ns = -1;
    power_on(d, now_ns);
}

static void emcy(struct dcan *d, uint16_t code)
{
    struct co_emcy e = {code, code ? 0x11 : 0x00, {0}};  /* generic + communication error */
    struct co_frame f;
    co_emcy_encode(&f, d->c.node, &e);
    queue(d, &f);
    d->emcys++;
}

/* The drive stops itself: quick stop, zero torque at once, EMCY. */
static void trip(struct dcan *d, uint16_t code, int64_t now)
{
    cia402_drive_quick_stop(&d->sm);
    d->target = 0;
    d->sm.error_code = code;
    d->last_trip_ns = now;
    emcy(d, code);
}

/* ---- the object dictionary (daemon/can/pendulum-drive.eds lists the same objects) ---- */

enum od_access { OD_RO, OD_RW };

struct od_entry {
    uint16_t index;
    uint8_t sub;
    uint8_t size;      /* bytes of its data type */
    uint8_t access;
};

/* Every object the drive has, each sub-index its own row: an SDO transfer to anything else is
 * refused with the standard abort code (no object, no sub-index, wrong length, read only).
 * tests/can/test_can_guest.py uploads every object of the EDS and compares. */
static const struct od_entry od[] = {
    {CO_OD_DEVICE_TYPE, 0, 4, OD_RO},
    {CO_OD_ERROR_REGISTER, 0, 1, OD_RO},
    {CO_OD_SYNC_COB_ID, 0, 4, OD_RW},
    {CO_OD_CYCLE_PERIOD, 0, 4, OD_RW},
    {CO_OD_EMCY_COB_ID, 0, 4, OD_RO},
    {CO_OD_CONSUMER_HB_TIME, 0, 1, OD_RO},
    {CO_OD_CONSUMER_HB_TIME, 1, 4, OD_RW},
    {CO_OD_PRODUCER_HB_TIME, 0, 2, OD_RW},
    {CO_OD_IDENTITY, 0, 1, OD_RO},
    {CO_OD_IDENTITY, 1, 4, OD_RO},
    {CO_OD_IDENTITY, 2, 4, OD_RO},
    {CO_OD_IDENTITY, 3, 4, OD_RO},
    {CO_OD_IDENTITY, 4, 4, OD_RO},
    {CO_OD_SYNC_OVERFLOW, 0, 1, OD_RW},
    {CO_OD_RPDO1_COMM, 0, 1, OD_RO},
    {CO_OD_RPDO1_COMM, 1, 4, OD_RW},
    {CO_OD_RPDO1_COMM, 2, 1, OD_RW},
    {CO_OD_RPDO1_MAP, 0, 1, OD_RW},
    {CO_OD_RPDO1_MAP, 1, 4, OD_RW},
    {CO_OD_RPDO1_MAP, 2, 4, OD_RW},
    {CO_OD_RPDO1_MAP, 3, 4, OD_RW},
    {CO_OD_TPDO1_COMM, 0, 1, OD_RO},
    {CO_OD_TPDO1_COMM, 1, 4, OD_RW},
    {CO_OD_TPDO1_COMM, 2, 1, OD_RW},
    {CO_OD_TPDO1_MAP, 0, 1, OD_RW},
    {CO_OD_TPDO1_MAP, 1, 4, OD_RW},
    {CO_OD_TPDO1_MAP, 2, 4, OD_RW},
    {CO_OD_TPDO1_MAP, 3, 4, OD_RW},
    {CO_OD_TPDO1_MAP, 4, 4, OD_RW},
    {CO_OD_TPDO1_MAP, 5, 4, OD_RW},
    {CO_OD_SAMPLE_SEQ, 0, 4, OD_RW},
    {CO_OD_SAMPLE_SEQ_ECHO, 0, 1, OD_RO},
    {CO_OD_WATCHDOG_TIME, 0, 2, OD_RW},
    {CO_OD_ERROR_CODE, 0, 2, OD_RO},
    {CO_OD_ABORT_CONNECTION, 0, 2, OD_RW},
    {CO_OD_CONTROLWORD, 0, 2, OD_RW},
    {CO_OD_STATUSWORD, 0, 2, OD_RO},
    {CO_OD_MODES_OF_OPERATION, 0, 1, OD_RW},
    {CO_OD_MODES_DISPLAY, 0, 1, OD_RO},
    {CO_OD_TARGET_TORQUE, 0, 2, OD_RW},
    {CO_OD_MAX_TORQUE, 0, 2, OD_RW},
    {CO_OD_RATED_TORQUE, 0, 4, OD_RO},
    {CO_OD_TORQUE_ACTUAL, 0, 2, OD_RO},
    {CO_OD_DRIVE_MODES, 0, 4, OD_RO},
};
#define OD_LEN (sizeof od / sizeof od[0])

/* The identity object 0x1018: vendor (none registered), product (CiA 402), revision, serial. */
#define IDENTITY_PRODUCT 0x00000402u
#define IDENTITY_REVISION 1u
#define DEVICE_TYPE 0x00020192u   /* CiA 402 drive, servo */

/* @return the row of index:sub, or NULL with the abort code in @p abort. */
static const struct od_entry *od_find(uint16_t index, uint8_t sub, uint32_t *abort)
{
    int index_seen = 0;
    for (size_t i = 0; i < OD_LEN; i++) {
        if (od[i].index != index) {
            continue;
        }
        index_seen = 1;
        if (od[i].sub == sub) {
            return &od[i];
        }
    }
    *abort = index_seen ? CO_SDO_ABORT_SUB : CO_SDO_ABORT_NO_OBJECT;
    return NULL;
}

size_t dcan_object_count(void) { return OD_LEN; }

int dcan_object(size_t i, uint16_t *index, uint8_t *sub, uint8_t *size, int *writable)
{
    if (i >= OD_LEN) {
        return -1;
    }
    *index = od[i].index;
    *sub = od[i].sub;
    *size = od[i].size;
    *writable = od[i].access == OD_RW;
    return 0;
}

static int map_ok(uint32_t v, const uint32_t *ours, int n, int sub)
{
    return sub >= 1 && sub <= n && v == ours[sub - 1];
}

/* A value of @p size bytes as the signed type it is. */
static int32_t sext(uint32_t v, uint8_t size)
{
    return size == 1 ? (int8_t)v : size == 2 ? (int16_t)v : (int32_t)v;
}

/* 0x1400:xx or 0x1800:xx: the predefined COB-ID only, synchronous on every SYNC. */
static uint32_t od_write_pdo_comm(struct dcan *d, const struct co_sdo *s)
{
    const uint32_t v = s->value;
    const int r = s->index == CO_OD_RPDO1_COMM;
    const uint32_t id = r ? co_cob_id(CO_FC_RPDO1, d->c.node) : co_cob_id(CO_FC_TPDO1, d->c.node);
    if (s->sub == 1) {
        if ((v & 0x7FFFFFFFu) != id) return CO_SDO_ABORT_RANGE;  /* the predefined id only */
        *(r ? &d->rpdo_cob : &d->tpdo_cob) = v;
        return 0;
    }
    if (v != 1) return CO_SDO_ABORT_RANGE;  /* synchronous, every SYNC */
    *(r ? &d->rpdo_type : &d->tpdo_type) = (uint8_t)v;
    return 0;
}

/* 0x1600:xx or 0x1A00:xx: the link's own mapping only, written as CiA 301 has it. */
static uint32_t od_write_pdo_map(struct dcan *d, const struct co_sdo *s)
{
    const uint32_t v = s->value;
    const int r = s->index == CO_OD_RPDO1_MAP;
    uint32_t *m = r ? d->rmap : d->tmap;
    const uint32_t *ours = r ? co_rpdo1_map : co_tpdo1_map;
    const int n = r ? CO_RPDO1_NMAP : CO_TPDO1_NMAP;
    if (s->sub == 0) {
        if (v != 0 && v != (uint32_t)n) return CO_SDO_ABORT_RANGE;
        m[0] = v;
        return 0;
    }
    if (m[0] != 0) return CO_SDO_ABORT_STATE;  /* CiA 301: clear the count first */
    if (!map_ok(v, ours, n, s->sub)) return CO_SDO_ABORT_RANGE;
    m[s->sub] = v;
    return 0;
}

/* The communication objects the master configures: SYNC, heartbeats, overflow, watchdog. */
static uint32_t od_write_comm(struct dcan *d, const struct co_sdo *s)
{
    const uint32_t v = s->value;
    switch (s->index) {
    case CO_OD_PRODUCER_HB_TIME: d->hb_ms = (uint16_t)v; return 0;
    case CO_OD_WATCHDOG_TIME:
        d->watchdog_ms = (uint16_t)v;
        co_watchdog_init(&d->rpdo_wd, (int64_t)d->watchdog_ms * MS_NS);
        return 0;
    case CO_OD_CONSUMER_HB_TIME:
        d->consumer = v;
        co_watchdog_init(&d->hb_wd, (int64_t)(v & 0xFFFF) * MS_NS);
        return 0;
    case CO_OD_SYNC_COB_ID:
        if (v != CO_ID_SYNC) return CO_SDO_ABORT_RANGE;  /* a consumer of the standard SYNC */
        return 0;
    case CO_OD_CYCLE_PERIOD: d->cycle_us = v; return 0;
    case CO_OD_SYNC_OVERFLOW:
        if (v == 1 || v > CO_SYNC_OVERFLOW) return CO_SDO_ABORT_RANGE;
        d->sync_overflow = (uint8_t)v;
        return 0;
    default:
        return CO_SDO_ABORT_READONLY;  /* not reached: od_write passes only these */
    }
}

/* A write of a row that exists, is writable and has the right length.
 * @return 0 written, else the abort code. */
static uint32_t od_write(struct dcan *d, const struct co_sdo *s)
{
    const uint32_t v = s->value;
    switch (s->index) {
    case CO_OD_MODES_OF_OPERATION:
        if (v != CO_MODE_CST && v != 0) return CO_SDO_ABORT_RANGE;  /* CST only (0: none) */
        d->mode = (int8_t)v;
        return 0;
    case CO_OD_MAX_TORQUE:
        if (v < 1 || v > 32767) return CO_SDO_ABORT_RANGE;
        d->max_torque = (uint16_t)v;
        return 0;
    case CO_OD_ABORT_CONNECTION: {
        const int32_t o = sext(v, 2);
        if (o < CO_ABORT_NONE || o > CO_ABORT_QUICK_STOP) return CO_SDO_ABORT_RANGE;
        d->abort_option = (int16_t)o;
        return 0;
    }
    case CO_OD_PRODUCER_HB_TIME: case CO_OD_WATCHDOG_TIME: case CO_OD_CONSUMER_HB_TIME:
    case CO_OD_SYNC_COB_ID: case CO_OD_CYCLE_PERIOD: case CO_OD_SYNC_OVERFLOW:
        return od_write_comm(d, s);
    case CO_OD_RPDO1_COMM: case CO_OD_TPDO1_COMM: return od_write_pdo_comm(d, s);
    case CO_OD_RPDO1_MAP: case CO_OD_TPDO1_MAP: return od_write_pdo_map(d, s);
    case CO_OD_CONTROLWORD:
        cia402_drive_controlword(&d->sm, (uint16_t)v);
        return 0;
    case CO_OD_TARGET_TORQUE: d->rpdo.target_torque = (int16_t)v; return 0;
    case CO_OD_SAMPLE_SEQ: d->rpdo.sample_seq = v; return 0;
    default:
        return CO_SDO_ABORT_READONLY;  /* not reached: the table says which rows are writable */
    }
}

static uint16_t statusword(const struct dcan *d)
{
    return (uint16_t)(cia402_drive_statusword(&d->sm) | (d->limited ? CIA402_SW_LIMIT : 0));
}

/* The value of a row that exists (the size is the row's). */
static uint32_t od_read(const struct dcan *d, const struct co_sdo *s)
{
    const int sub = s->sub;
    switch (s->index) {
    case CO_OD_DEVICE_TYPE: return DEVICE_TYPE;
    case CO_OD_ERROR_REGISTER: return d->sm.error_code ? 0x11 : 0;
    case CO_OD_SYNC_COB_ID: return CO_ID_SYNC;
    case CO_OD_CYCLE_PERIOD: return d->cycle_us;
    case CO_OD_EMCY_COB_ID: return co_cob_id(CO_FC_EMCY, d->c.node);
    case CO_OD_PRODUCER_HB_TIME: return d->hb_ms;
    case CO_OD_CONSUMER_HB_TIME: return sub == 0 ? 1 : d->consumer;
    case CO_OD_IDENTITY: {
        static const uint32_t id[] = {4, 0, IDENTITY_PRODUCT, IDENTITY_REVISION, 0};
        return id[sub];
    }
    case CO_OD_SYNC_OVERFLOW: return d->sync_overflow;
    case CO_OD_RPDO1_COMM: case CO_OD_TPDO1_COMM: {
        const int r = s->index == CO_OD_RPDO1_COMM;
        return sub == 0 ? 2 : sub == 1 ? (r ? d->rpdo_cob : d->tpdo_cob)
                                       : (r ? d->rpdo_type : d->tpdo_type);
    }
    case CO_OD_RPDO1_MAP: return d->rmap[sub];
    case CO_OD_TPDO1_MAP: return d->tmap[sub];
    case CO_OD_WATCHDOG_TIME: return d->watchdog_ms;
    case CO_OD_SAMPLE_SEQ: return d->rpdo.sample_seq;
    case CO_OD_SAMPLE_SEQ_ECHO: return (uint8_t)d->applied_seq;
    case CO_OD_ERROR_CODE: return d->sm.error_code;
    case CO_OD_ABORT_CONNECTION: return (uint16_t)d->abort_option;
    case CO_OD_CONTROLWORD: return d->sm.last_cw;
    case CO_OD_STATUSWORD: return statusword(d);
    case CO_OD_MODES_OF_OPERATION: case CO_OD_MODES_DISPLAY: return (uint8_t)d->mode;
    case CO_OD_TARGET_TORQUE: return (uint16_t)d->target;
    case CO_OD_MAX_TORQUE: return d->max_torque;
    case CO_OD_RATED_TORQUE: return (uint32_t)lround(d->c.scale.rated_torque * 1e3);
    case CO_OD_TORQUE_ACTUAL: return (uint16_t)(int16_t)lround(d->torque);
    case CO_OD_DRIVE_MODES: return 1u << 9;  /* cyclic synchronous torque */
    default: return 0;  /* not reached: every row has its case */
    }
}

static void on_sdo(struct dcan *d, const struct co_sdo *s)
{
    struct co_sdo r = {CO_SDO_ABORT, s->index, s->sub, 0, 0};
    if (s->kind != CO_SDO_DOWNLOAD_REQ && s->kind != CO_SDO_UPLOAD_REQ) {
        return;  /* aborts and responses are not for a server */
    }
    const struct od_entry *e = od_find(s->index, s->sub, &r.value);
    if (e && s->kind == CO_SDO_DOWNLOAD_REQ) {
        if (e->access != OD_RW) {
            r.value = CO_SDO_ABORT_READONLY;
        } else if (s->size != e->size) {
            r.value = CO_SDO_ABORT_LENGTH;
        } else {
            r.value = od_write(d, s);
            if (!r.value) {
                r.kind = CO_SDO_DOWNLOAD_RESP;
            }
        }
    } else if (e) {
        r.kind = CO_SDO_UPLOAD_RESP;
        r.size = e->size;
        r.value = od_read(d, s);
    }
    struct co_frame f;
    co_sdo_encode(&f, d->c.node, &r);
    queue(d, &f);
}

/* ---- NMT ---- */

/* The master's connection ended while the power stage may be on (NMT stop or
 * pre-operational): the reaction 0x6007 configures, as CiA 402 has it. */
static void abort_connection(struct dcan *d)
{
    switch (d->abort_option) {
    case CO_ABORT_NONE:
        return;  /* the drive holds what it has: a configuration the master must not allow */
    case CO_ABORT_FAULT:
        cia402_drive_fault(&d->sm, CO_EMCY_COMMUNICATION);
        cia402_drive_step(&d->sm);
        cia402_drive_fault_clear(&d->sm);  /* the cause is past: a fault reset clears it */
        emcy(d, CO_EMCY_COMMUNICATION);
        break;
    case CO_ABORT_DISABLE_VOLTAGE:
        cia402_drive_controlword(&d->sm, CIA402_CW_DISABLE_VOLTAGE);
        break;
    case CO_ABORT_QUICK_STOP:
        /* In torque mode the quick stop is zero torque at once; then, as quick stop option
         * code 2 has it, switch on disabled. */
        cia402_drive_quick_stop(&d->sm);
        cia402_drive_controlword(&d->sm, CIA402_CW_DISABLE_VOLTAGE);
        break;
    }
    d->target = 0;
}

static void on_nmt(struct dcan *d, enum co_nmt_cmd cmd, int64_t now_ns)
{
    const int was_operational = d->nmt == CO_STATE_OPERATIONAL;
    switch (cmd) {
    case CO_NMT_START: d->nmt = CO_STATE_OPERATIONAL; break;
    case CO_NMT_STOP: d->nmt = CO_STATE_STOPPED; break;
    case CO_NMT_PRE_OPERATIONAL: d->nmt = CO_STATE_PRE_OPERATIONAL; break;
    case CO_NMT_RESET_NODE: case CO_NMT_RESET_COMM: power_on(d, now_ns); return;
    }
    if (d->nmt == CO_STATE_OPERATIONAL) {
        return;
    }
    /* No process data outside OPERATIONAL: nothing is applied from now on. */
    if (was_operational && cia402_drive_torque_enabled(&d->sm)) {
        abort_connection(d);
    }
    co_watchdog_disarm(&d->rpdo_wd);
    d->rpdo_new = 0;
}

/* ---- process data ---- */

static int pdo_valid(uint32_t cob) { return !(cob & 0x80000000u); }

/* The RPDO received before this SYNC is applied at it (the last one received, if none came
 * since: its mapped objects hold their values); only a new one feeds the RPDO watchdog. */
static void on_sync(struct dcan *d, int64_t now_ns)
{
    if (d->rpdo_new) {
        d->rpdo_new = 0;
        if (co_watchdog_feed(&d->rpdo_wd, now_ns) && d->sm.error_code == CO_EMCY_RPDO_TIMEOUT) {
            d->sm.error_code = 0;
            emcy(d, CO_EMCY_NO_ERROR);  /* the error is gone: "error reset" */
        }
    }
    if (d->rpdo_seen) {
        cia402_drive_controlword(&d->sm, d->rpdo.controlword);
        d->applied_seq = d->rpdo.sample_seq;
    }
    cia402_drive_step(&d->sm);
    int16_t t = 0;
    d->limited = 0;
    if (cia402_drive_torque_enabled(&d->sm) && d->mode == CO_MODE_CST) {
        t = d->rpdo.target_torque;
        if (t > (int)d->max_torque) t = (int16_t)d->max_torque;
        if (t < -(int)d->max_torque) t = (int16_t)-d->max_torque;
        d->limited = t != d->rpdo.target_torque;
    }
    d->target = t;
    d->syncs++;
    if (pdo_valid(d->tpdo_cob) && d->tmap[0]) {
        struct co_tpdo1 p = {statusword(d), (int16_t)lround(d->torque), d->sm.error_code,
                             d->mode, (uint8_t)d->applied_seq};
        struct co_frame f;
        co_tpdo1_encode(&f, d->c.node, &p);
        queue(d, &f);
    }
}

int dcan_frame(struct dcan *d, const struct co_frame *f, int64_t now_ns)
{
    const int node = d->c.node;
    int n;
    if (f->id == CO_ID_NMT) {
        enum co_nmt_cmd cmd;
        if (co_nmt_decode(f, &cmd, &n) != CO_OK) { d->frames_bad++; return 0; }
        if (n == 0 || n == node) on_nmt(d, cmd, now_ns);
        return 0;
    }
    if (f->id == CO_ID_SYNC) {
        uint8_t c;
        if (co_sync_decode(f, &c) != CO_OK) { d->frames_bad++; return 0; }
        d->sync_counter = c;
        if (d->nmt != CO_STATE_OPERATIONAL) return 0;
        on_sync(d, now_ns);
        return 1;
    }
    if (f->id == co_cob_id(CO_FC_SDO_RX, node)) {
        struct co_sdo s;
        if (d->nmt == CO_STATE_STOPPED) return 0;
        if (co_sdo_decode(f, &n, &s) != CO_OK) {
            struct co_sdo a = {CO_SDO_ABORT, (uint16_t)(f->data[1] | f->data[2] << 8), f->data[3],
                               0, CO_SDO_ABORT_CMD};
            struct co_frame o;
            co_sdo_encode(&o, node, &a);
            queue(d, &o);
            d->frames_bad++;
            return 0;
        }
        on_sdo(d, &s);
        return 0;
    }
    if (f->id == (d->rpdo_cob & 0x7FF) && pdo_valid(d->rpdo_cob)) {
        if (d->nmt != CO_STATE_OPERATIONAL) return 0;
        if (co_rpdo1_decode(f, node, &d->rpdo) != CO_OK) { d->frames_bad++; return 0; }
        d->rpdo_seen = 1;
        d->rpdo_new = 1;
        return 0;
    }
    const uint32_t master = d->consumer >> 16;
    if (master && f->id == co_cob_id(CO_FC_HEARTBEAT, (int)master)) {
        enum co_nmt_state st;
        if (co_heartbeat_decode(f, &n, &st) == CO_OK)
            co_watchdog_feed(&d->hb_wd, now_ns);
        return 0;
    }
    return 0;
}

void dcan_tick(struct dcan *d, int64_t now_ns)
{
    if (d->hb_ms && now_ns >= d->next_hb_ns) {
        struct co_frame f;
        co_heartbeat_encode(&f, d->c.node, d->nmt);
        queue(d, &f);
        d->next_hb_ns += (int64_t)d->hb_ms * MS_NS;
        if (d->next_hb_ns <= now_ns)
            d->next_hb_ns = now_ns + (int64_t)d->hb_ms * MS_NS;
    }
    if (co_watchdog_check(&d->rpdo_wd, now_ns)) {
        d->watchdog_trips++;
        trip(d, CO_EMCY_RPDO_TIMEOUT, now_ns);
    }
    if (co_watchdog_check(&d->hb_wd, now_ns)) {
        d->hb_trips++;
        trip(d, CO_EMCY_HEARTBEAT, now_ns);
    }
}

double dcan_step(struct dcan *d, double dt)
{
    const double target = cia402_drive_torque_enabled(&d->sm) ? d->target : 0.0;
    if (d->c.current_lag <= 0.0)
        d->torque = target;
    else
        d->torque += (target - d->torque) * (1.0 - exp(-dt / d->c.current_lag));
    return dcan_force(d);
}

double dcan_force(const struct dcan *d)
{
    return d->torque * 1e-3 * d->c.scale.rated_torque * d->c.scale.force_per_torque;
}
