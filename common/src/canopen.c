/* CANopen frames of the drive link: see pendulum/canopen.h. */
#include "pendulum/canopen.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "pendulum/canopen_config.h"

const uint32_t co_rpdo1_map[CO_RPDO1_NMAP] = {
    CO_MAP(CO_OD_CONTROLWORD, 0, 16),
    CO_MAP(CO_OD_TARGET_TORQUE, 0, 16),
    CO_MAP(CO_OD_SAMPLE_SEQ, 0, 32),
};
const uint32_t co_tpdo1_map[CO_TPDO1_NMAP] = {
    CO_MAP(CO_OD_STATUSWORD, 0, 16),
    CO_MAP(CO_OD_TORQUE_ACTUAL, 0, 16),
    CO_MAP(CO_OD_ERROR_CODE, 0, 16),
    CO_MAP(CO_OD_MODES_DISPLAY, 0, 8),
    CO_MAP(CO_OD_SAMPLE_SEQ_ECHO, 0, 8),
};

const char *co_status_name(enum co_status s)
{
    switch (s) {
    case CO_OK: return "ok";
    case CO_ERR_ID: return "wrong identifier";
    case CO_ERR_LEN: return "wrong length";
    case CO_ERR_VALUE: return "undefined value";
    case CO_ERR_NODE: return "wrong node";
    }
    return "?";
}

static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static void put32(uint8_t *p, uint32_t v)
{
    put16(p, (uint16_t)v);
    put16(p + 2, (uint16_t)(v >> 16));
}
static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get32(const uint8_t *p) { return get16(p) | ((uint32_t)get16(p + 2) << 16); }

static void frame(struct co_frame *f, uint32_t id, uint8_t len)
{
    memset(f, 0, sizeof *f);
    f->id = id;
    f->len = len;
}

/* The node of a frame with function code @p fc, or 0 when the identifier is not one of them. */
static int node_of(const struct co_frame *f, uint32_t fc)
{
    if (f->id <= fc || f->id > fc + CO_NODE_MAX)
        return 0;
    return (int)(f->id - fc);
}

void co_nmt_encode(struct co_frame *f, enum co_nmt_cmd cmd, int node)
{
    frame(f, CO_ID_NMT, 2);
    f->data[0] = (uint8_t)cmd;
    f->data[1] = (uint8_t)node;
}

enum co_status co_nmt_decode(const struct co_frame *f, enum co_nmt_cmd *cmd, int *node)
{
    if (f->id != CO_ID_NMT)
        return CO_ERR_ID;
    if (f->len != 2)
        return CO_ERR_LEN;
    switch (f->data[0]) {
    case CO_NMT_START: case CO_NMT_STOP: case CO_NMT_PRE_OPERATIONAL:
    case CO_NMT_RESET_NODE: case CO_NMT_RESET_COMM:
        break;
    default:
        return CO_ERR_VALUE;
    }
    if (f->data[1] > CO_NODE_MAX)
        return CO_ERR_NODE;
    *cmd = (enum co_nmt_cmd)f->data[0];
    *node = f->data[1];
    return CO_OK;
}

void co_sync_encode(struct co_frame *f, uint8_t counter)
{
    frame(f, CO_ID_SYNC, counter ? 1 : 0);
    f->data[0] = counter;
}

enum co_status co_sync_decode(const struct co_frame *f, uint8_t *counter)
{
    if (f->id != CO_ID_SYNC)
        return CO_ERR_ID;
    if (f->len == 0) {
        *counter = 0;
        return CO_OK;
    }
    if (f->len != 1)
        return CO_ERR_LEN;
    if (f->data[0] == 0 || f->data[0] > CO_SYNC_OVERFLOW)
        return CO_ERR_VALUE;
    *counter = f->data[0];
    return CO_OK;
}

uint8_t co_sync_next(uint8_t counter)
{
    return counter >= CO_SYNC_OVERFLOW ? 1 : (uint8_t)(counter + 1);
}

const char *co_nmt_state_name(enum co_nmt_state s)
{
    switch (s) {
    case CO_STATE_BOOTUP: return "BOOTUP";
    case CO_STATE_STOPPED: return "STOPPED";
    case CO_STATE_OPERATIONAL: return "OPERATIONAL";
    case CO_STATE_PRE_OPERATIONAL: return "PRE_OPERATIONAL";
    }
    return "?";
}

void co_heartbeat_encode(struct co_frame *f, int node, enum co_nmt_state state)
{
    frame(f, co_cob_id(CO_FC_HEARTBEAT, node), 1);
    f->data[0] = (uint8_t)state;
}

enum co_status co_heartbeat_decode(const struct co_frame *f, int *node,
                                   enum co_nmt_state *state)
{
    int n = node_of(f, CO_FC_HEARTBEAT);
    if (!n)
        return CO_ERR_ID;
    if (f->len != 1)
        return CO_ERR_LEN;
    /* Bit 7 is the node guarding toggle bit; heartbeats send it as 0. */
    switch (f->data[0]) {
    case CO_STATE_BOOTUP: case CO_STATE_STOPPED: case CO_STATE_OPERATIONAL:
    case CO_STATE_PRE_OPERATIONAL:
        break;
    default:
        return CO_ERR_VALUE;
    }
    *node = n;
    *state = (enum co_nmt_state)f->data[0];
    return CO_OK;
}

void co_emcy_encode(struct co_frame *f, int node, const struct co_emcy *e)
{
    frame(f, co_cob_id(CO_FC_EMCY, node), 8);
    put16(f->data, e->code);
    f->data[2] = e->reg;
    memcpy(f->data + 3, e->vendor, 5);
}

enum co_status co_emcy_decode(const struct co_frame *f, int *node, struct co_emcy *e)
{
    int n = node_of(f, CO_FC_EMCY);
    if (!n)
        return CO_ERR_ID;
    if (f->len != 8)
        return CO_ERR_LEN;
    *node = n;
    e->code = get16(f->data);
    e->reg = f->data[2];
    memcpy(e->vendor, f->data + 3, 5);
    return CO_OK;
}

/* SDO command specifiers (byte 0, bits 7..5). */
#define SDO_CCS_DOWNLOAD 1u
#define SDO_CCS_UPLOAD 2u
#define SDO_SCS_UPLOAD 2u
#define SDO_SCS_DOWNLOAD 3u
#define SDO_ABORT 4u
#define SDO_E 0x02u  /* expedited */
#define SDO_S 0x01u  /* size indicated */

static int is_request(enum co_sdo_kind k)
{
    return k == CO_SDO_DOWNLOAD_REQ || k == CO_SDO_UPLOAD_REQ;
}

enum co_status co_sdo_encode(struct co_frame *f, int node, const struct co_sdo *s)
{
    uint8_t cmd;
    switch (s->kind) {
    case CO_SDO_DOWNLOAD_REQ:
    case CO_SDO_UPLOAD_RESP:
        if (s->size < 1 || s->size > 4)
            return CO_ERR_VALUE;
        cmd = (uint8_t)(((s->kind == CO_SDO_DOWNLOAD_REQ ? SDO_CCS_DOWNLOAD : SDO_SCS_UPLOAD) << 5)
                        | ((4u - s->size) << 2) | SDO_E | SDO_S);
        break;
    case CO_SDO_DOWNLOAD_RESP: cmd = SDO_SCS_DOWNLOAD << 5; break;
    case CO_SDO_UPLOAD_REQ: cmd = SDO_CCS_UPLOAD << 5; break;
    case CO_SDO_ABORT: cmd = SDO_ABORT << 5; break;
    default: return CO_ERR_VALUE;
    }
    /* Aborts are encoded as the server's (the drive refusing a request); both decode. */
    frame(f, co_cob_id(is_request(s->kind) ? CO_FC_SDO_RX : CO_FC_SDO_TX, node), 8);
    f->data[0] = cmd;
    put16(f->data + 1, s->index);
    f->data[3] = s->sub;
    uint32_t v = s->value;
    if (s->kind == CO_SDO_DOWNLOAD_REQ || s->kind == CO_SDO_UPLOAD_RESP)
        v &= s->size == 4 ? 0xFFFFFFFFu : ((1u << (8 * s->size)) - 1u);
    if (s->kind == CO_SDO_DOWNLOAD_REQ || s->kind == CO_SDO_UPLOAD_RESP || s->kind == CO_SDO_ABORT)
        put32(f->data + 4, v);
    return CO_OK;
}

enum co_status co_sdo_decode(const struct co_frame *f, int *node, struct co_sdo *s)
{
    int n = node_of(f, CO_FC_SDO_RX);
    int request = n != 0;
    if (!n)
        n = node_of(f, CO_FC_SDO_TX);
    if (!n)
        return CO_ERR_ID;
    if (f->len != 8)
        return CO_ERR_LEN;
    memset(s, 0, sizeof *s);
    uint8_t cmd = f->data[0];
    unsigned cs = cmd >> 5;
    s->index = get16(f->data + 1);
    s->sub = f->data[3];
    uint32_t v = get32(f->data + 4);
    if (cs == SDO_ABORT) {
        s->kind = CO_SDO_ABORT;
        s->value = v;
    } else if (request && cs == SDO_CCS_DOWNLOAD) {
        if ((cmd & (SDO_E | SDO_S)) != (SDO_E | SDO_S))
            return CO_ERR_VALUE;  /* segmented, or expedited without size */
        s->kind = CO_SDO_DOWNLOAD_REQ;
        s->size = (uint8_t)(4 - ((cmd >> 2) & 3));
    } else if (request && cs == SDO_CCS_UPLOAD) {
        s->kind = CO_SDO_UPLOAD_REQ;
    } else if (!request && cs == SDO_SCS_DOWNLOAD) {
        s->kind = CO_SDO_DOWNLOAD_RESP;
    } else if (!request && cs == SDO_SCS_UPLOAD) {
        if ((cmd & (SDO_E | SDO_S)) != (SDO_E | SDO_S))
            return CO_ERR_VALUE;
        s->kind = CO_SDO_UPLOAD_RESP;
        s->size = (uint8_t)(4 - ((cmd >> 2) & 3));
    } else {
        return CO_ERR_VALUE;
    }
    if (s->size)
        s->value = s->size == 4 ? v : v & ((1u << (8 * s->size)) - 1u);
    *node = n;
    return CO_OK;
}

void co_rpdo1_encode(struct co_frame *f, int node, const struct co_rpdo1 *p)
{
    frame(f, co_cob_id(CO_FC_RPDO1, node), 8);
    put16(f->data, p->controlword);
    put16(f->data + 2, (uint16_t)p->target_torque);
    put32(f->data + 4, p->sample_seq);
}

enum co_status co_rpdo1_decode(const struct co_frame *f, int node, struct co_rpdo1 *p)
{
    if (f->id != co_cob_id(CO_FC_RPDO1, node))
        return CO_ERR_ID;
    if (f->len != 8)
        return CO_ERR_LEN;
    p->controlword = get16(f->data);
    p->target_torque = (int16_t)get16(f->data + 2);
    p->sample_seq = get32(f->data + 4);
    return CO_OK;
}

void co_tpdo1_encode(struct co_frame *f, int node, const struct co_tpdo1 *p)
{
    frame(f, co_cob_id(CO_FC_TPDO1, node), 8);
    put16(f->data, p->statusword);
    put16(f->data + 2, (uint16_t)p->torque_actual);
    put16(f->data + 4, p->error_code);
    f->data[6] = (uint8_t)p->mode_display;
    f->data[7] = p->sample_seq8;
}

enum co_status co_tpdo1_decode(const struct co_frame *f, int node, struct co_tpdo1 *p)
{
    if (f->id != co_cob_id(CO_FC_TPDO1, node))
        return CO_ERR_ID;
    if (f->len != 8)
        return CO_ERR_LEN;
    p->statusword = get16(f->data);
    p->torque_actual = (int16_t)get16(f->data + 2);
    p->error_code = get16(f->data + 4);
    p->mode_display = (int8_t)f->data[6];
    p->sample_seq8 = f->data[7];
    return CO_OK;
}

void co_scale_default(struct co_scale *s)
{
    s->rated_torque = 0.5;
    s->force_per_torque = 100.0;
    s->max_permille = 900;
}

/* The rows both programs' tables embed (canopen_config.h), over a struct co_scale alone. */
struct scale_alone {
    struct co_scale scale;
};
static const struct cfg_key scale_rows[] = {
    CO_SCALE_CFG_KEYS(struct scale_alone, scale, "drive", "torque limit"),
};

const char *co_scale_check(const struct co_scale *s)
{
    static _Thread_local char why[128];
    const size_t n = sizeof scale_rows / sizeof scale_rows[0];
    return cfg_check_ranges(scale_rows, n, s, why, sizeof why) ? why : NULL;
}

double co_permille_to_force(const struct co_scale *s, int permille)
{
    return permille * 1e-3 * s->rated_torque * s->force_per_torque;
}

int16_t co_force_to_permille(const struct co_scale *s, double force, int *saturated)
{
    int sat = 0;
    long v = 0;
    if (isnan(force)) {
        sat = 1;
    } else {
        double x = force * 1e3 / (s->rated_torque * s->force_per_torque);
        /* Compare before rounding: a huge force must not overflow lround. */
        if (x >= s->max_permille + 0.5) {
            v = s->max_permille;
            sat = 1;
        } else if (x <= -(s->max_permille + 0.5)) {
            v = -s->max_permille;
            sat = 1;
        } else {
            v = lround(x);
            if (v > s->max_permille || v < -s->max_permille) {
                v = v > 0 ? s->max_permille : -s->max_permille;
                sat = 1;
            }
        }
    }
    if (saturated)
        *saturated = sat;
    return (int16_t)v;
}

void co_watchdog_init(struct co_watchdog *w, int64_t timeout_ns)
{
    memset(w, 0, sizeof *w);
    w->timeout_ns = timeout_ns;
}

int co_watchdog_feed(struct co_watchdog *w, int64_t now_ns)
{
    int recovered = w->expired;
    w->last_ns = now_ns;
    w->armed = 1;
    w->expired = 0;
    return recovered;
}

int co_watchdog_check(struct co_watchdog *w, int64_t now_ns)
{
    if (w->timeout_ns <= 0 || !w->armed || w->expired)
        return 0;
    if (now_ns - w->last_ns <= w->timeout_ns)
        return 0;
    w->expired = 1;
    return 1;
}

void co_watchdog_disarm(struct co_watchdog *w)
{
    w->armed = 0;
    w->expired = 0;
}

const char *co_hold_name(enum co_hold h)
{
    switch (h) {
    case CO_HOLD_TRACK: return "TRACK";
    case CO_HOLD_ZERO: return "ZERO";
    case CO_HOLD_QUICK_STOP: return "QUICK_STOP";
    }
    return "?";
}

enum co_hold co_hold_phase(int64_t age_ns, int64_t zero_after_ns, int64_t quick_stop_after_ns)
{
    if (age_ns > quick_stop_after_ns)
        return CO_HOLD_QUICK_STOP;
    if (age_ns < 0 || age_ns > zero_after_ns)
        return CO_HOLD_ZERO;
    return CO_HOLD_TRACK;
}
