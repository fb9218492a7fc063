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
    c->scale.rated_torque = 0.5;
    c->scale.force_per_torque = 100.0;
    c->scale.max_permille = 900;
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

/* ---- SDO server ---- */

static int map_ok(uint32_t v, const uint32_t *ours, int n, int sub)
{
    return sub >= 1 && sub <= n && v == ours[sub - 1];
}

/* @return 0 written, else the abort code. */
static uint32_t sdo_write(struct dcan *d, const struct co_sdo *s)
{
    const uint32_t v = s->value;
    switch (s->index) {
    case CO_OD_MODES_OF_OPERATION:
        if (s->sub) return CO_SDO_ABORT_NO_OBJECT;
        if (v != CO_MODE_CST && v != 0) return CO_SDO_ABORT_RANGE;  /* CST only (0: none) */
        d->mode = (int8_t)v;
        return 0;
    case CO_OD_PRODUCER_HB_TIME: d->hb_ms = (uint16_t)v; return 0;
    case CO_OD_WATCHDOG_TIME:
        d->watchdog_ms = (uint16_t)v;
        co_watchdog_init(&d->rpdo_wd, (int64_t)d->watchdog_ms * MS_NS);
        return 0;
    case CO_OD_MAX_TORQUE:
        if (v < 1 || v > 32767) return CO_SDO_ABORT_RANGE;
        d->max_torque = (uint16_t)v;
        return 0;
    case CO_OD_CONSUMER_HB_TIME:
        if (s->sub != 1) return CO_SDO_ABORT_NO_OBJECT;
        d->consumer = v;
        co_watchdog_init(&d->hb_wd, (int64_t)(v & 0xFFFF) * MS_NS);
        return 0;
    case CO_OD_RPDO1_COMM:
    case CO_OD_TPDO1_COMM: {
        const int r = s->index == CO_OD_RPDO1_COMM;
        const uint32_t id = r ? co_cob_id(CO_FC_RPDO1, d->c.node) : co_cob_id(CO_FC_TPDO1, d->c.node);
        if (s->sub == 1) {
            if ((v & 0x7FFFFFFFu) != id) return CO_SDO_ABORT_RANGE;  /* the predefined id only */
            *(r ? &d->rpdo_cob : &d->tpdo_cob) = v;
            return 0;
        }
        if (s->sub == 2) {
            if (v != 1) return CO_SDO_ABORT_RANGE;  /* synchronous, every SYNC */
            *(r ? &d->rpdo_type : &d->tpdo_type) = (uint8_t)v;
            return 0;
        }
        return CO_SDO_ABORT_NO_OBJECT;
    }
    case CO_OD_RPDO1_MAP:
    case CO_OD_TPDO1_MAP: {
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
    case CO_OD_CONTROLWORD:
        cia402_drive_controlword(&d->sm, (uint16_t)v);
        return 0;
    case CO_OD_TARGET_TORQUE: d->rpdo.target_torque = (int16_t)v; return 0;
    case CO_OD_STATUSWORD: case CO_OD_TORQUE_ACTUAL: case CO_OD_ERROR_CODE:
    case CO_OD_MODES_DISPLAY: case CO_OD_ERROR_REGISTER: case CO_OD_SAMPLE_SEQ_ECHO:
    case 0x1000: case 0x1018: case 0x6502:
        return CO_SDO_ABORT_READONLY;
    default:
        return CO_SDO_ABORT_NO_OBJECT;
    }
}

/* @return 0 with *v and *size, else the abort code. */
static uint32_t sdo_read(const struct dcan *d, const struct co_sdo *s, uint32_t *v, uint8_t *size)
{
    const int sub = s->sub;
    *size = 4;
    switch (s->index) {
    case 0x1000: *v = 0x00020192u; return 0;
    case CO_OD_ERROR_REGISTER: *size = 1; *v = d->sm.error_code ? 0x11 : 0; return 0;
    case CO_OD_PRODUCER_HB_TIME: *size = 2; *v = d->hb_ms; return 0;
    case CO_OD_CONSUMER_HB_TIME:
        if (sub == 0) { *size = 1; *v = 1; return 0; }
        if (sub == 1) { *v = d->consumer; return 0; }
        return CO_SDO_ABORT_NO_OBJECT;
    case CO_OD_RPDO1_COMM: case CO_OD_TPDO1_COMM: {
        const int r = s->index == CO_OD_RPDO1_COMM;
        if (sub == 0) { *size = 1; *v = 2; return 0; }
        if (sub == 1) { *v = r ? d->rpdo_cob : d->tpdo_cob; return 0; }
        if (sub == 2) { *size = 1; *v = r ? d->rpdo_type : d->tpdo_type; return 0; }
        return CO_SDO_ABORT_NO_OBJECT;
    }
    case CO_OD_RPDO1_MAP: case CO_OD_TPDO1_MAP: {
        const int r = s->index == CO_OD_RPDO1_MAP;
        const int n = r ? CO_RPDO1_NMAP : CO_TPDO1_NMAP;
        if (sub > n) return CO_SDO_ABORT_NO_OBJECT;
        if (sub == 0) *size = 1;
        *v = (r ? d->rmap : d->tmap)[sub];
        return 0;
    }
    case CO_OD_WATCHDOG_TIME: *size = 2; *v = d->watchdog_ms; return 0;
    case CO_OD_SAMPLE_SEQ: *v = d->rpdo.sample_seq; return 0;
    case CO_OD_SAMPLE_SEQ_ECHO: *size = 1; *v = (uint8_t)d->applied_seq; return 0;
    case CO_OD_ERROR_CODE: *size = 2; *v = d->sm.error_code; return 0;
    case CO_OD_CONTROLWORD: *size = 2; *v = d->sm.last_cw; return 0;
    case CO_OD_STATUSWORD: *size = 2; *v = cia402_drive_statusword(&d->sm); return 0;
    case CO_OD_MODES_OF_OPERATION: case CO_OD_MODES_DISPLAY:
        *size = 1; *v = (uint8_t)d->mode; return 0;
    case CO_OD_TARGET_TORQUE: *size = 2; *v = (uint16_t)d->target; return 0;
    case CO_OD_MAX_TORQUE: *size = 2; *v = d->max_torque; return 0;
    case 0x6076: *v = (uint32_t)lround(d->c.scale.rated_torque * 1e3); return 0;
    case CO_OD_TORQUE_ACTUAL: *size = 2; *v = (uint16_t)(int16_t)lround(d->torque); return 0;
    case 0x6502: *v = 1u << 9; return 0;  /* cyclic synchronous torque */
    default: return CO_SDO_ABORT_NO_OBJECT;
    }
}

static void on_sdo(struct dcan *d, const struct co_sdo *s)
{
    struct co_sdo r = {CO_SDO_ABORT, s->index, s->sub, 0, 0};
    if (s->kind == CO_SDO_DOWNLOAD_REQ) {
        r.value = sdo_write(d, s);
        if (!r.value) r.kind = CO_SDO_DOWNLOAD_RESP;
    } else if (s->kind == CO_SDO_UPLOAD_REQ) {
        uint32_t v;
        uint8_t size;
        r.value = sdo_read(d, s, &v, &size);
        if (!r.value) {
            r.kind = CO_SDO_UPLOAD_RESP;
            r.size = size;
            r.value = v;
        }
    } else {
        return;  /* aborts and responses are not for a server */
    }
    struct co_frame f;
    co_sdo_encode(&f, d->c.node, &r);
    queue(d, &f);
}

/* ---- process data ---- */

static int pdo_valid(uint32_t cob) { return !(cob & 0x80000000u); }

static void on_sync(struct dcan *d)
{
    if (d->rpdo_seen) {
        cia402_drive_controlword(&d->sm, d->rpdo.controlword);
        d->applied_seq = d->rpdo.sample_seq;
    }
    cia402_drive_step(&d->sm);
    int16_t t = 0;
    if (cia402_drive_torque_enabled(&d->sm) && d->mode == CO_MODE_CST) {
        t = d->rpdo.target_torque;
        if (t > (int)d->max_torque) t = (int16_t)d->max_torque;
        if (t < -(int)d->max_torque) t = (int16_t)-d->max_torque;
    }
    d->target = t;
    d->syncs++;
    if (pdo_valid(d->tpdo_cob) && d->tmap[0]) {
        struct co_tpdo1 p = {cia402_drive_statusword(&d->sm), (int16_t)lround(d->torque),
                             d->sm.error_code, d->mode, (uint8_t)d->applied_seq};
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
        if (n != 0 && n != node) return 0;
        switch (cmd) {
        case CO_NMT_START: d->nmt = CO_STATE_OPERATIONAL; break;
        case CO_NMT_STOP: d->nmt = CO_STATE_STOPPED; break;
        case CO_NMT_PRE_OPERATIONAL: d->nmt = CO_STATE_PRE_OPERATIONAL; break;
        case CO_NMT_RESET_NODE: case CO_NMT_RESET_COMM: power_on(d, now_ns); break;
        }
        if (d->nmt != CO_STATE_OPERATIONAL) {
            /* No process data outside OPERATIONAL: the drive holds nothing. */
            d->target = 0;
            co_watchdog_disarm(&d->rpdo_wd);
        }
        return 0;
    }
    if (f->id == CO_ID_SYNC) {
        uint8_t c;
        if (co_sync_decode(f, &c) != CO_OK) { d->frames_bad++; return 0; }
        d->sync_counter = c;
        if (d->nmt != CO_STATE_OPERATIONAL) return 0;
        on_sync(d);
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
        if (co_watchdog_feed(&d->rpdo_wd, now_ns) && d->sm.error_code == CO_EMCY_RPDO_TIMEOUT) {
            d->sm.error_code = 0;
            emcy(d, CO_EMCY_NO_ERROR);  /* the error is gone: "error reset" */
        }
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
