/* The CAN bridge's logic: see bridge.h. */
#include "bridge.h"

#include <linux/can/error.h>
#include <string.h>

#define NS_PER_S 1000000000.0

static int64_t ns(double s) { return (int64_t)(s * NS_PER_S); }

void bridge_config_default(struct bridge_config *c)
{
    memset(c, 0, sizeof *c);
    c->node = 1;
    c->master_node = 127;
    c->master_hb_ms = 100;
    c->drive_hb_ms = 100;
    c->hb_timeout = 0.35;
    c->drive_watchdog_ms = 20;
    c->drive_consumer_ms = 0;
    c->period = 0.005;
    c->zero_after = 0.05;
    c->quick_stop_after = 0.2;
    c->sdo_timeout = 0.1;
    c->sdo_retries = 3;
    c->boot_retry = 1.0;
    c->bus_off_hold = 0.2;
    c->lockstep = 0;
    c->scale.rated_torque = 0.5;
    c->scale.force_per_torque = 100.0;
    c->scale.max_permille = 900;
}

const char *bridge_config_check(const struct bridge_config *c, const char **key)
{
    const char *why = co_scale_check(&c->scale);
    if (why) {
        *key = "drive.rated_torque";
        return why;
    }
    if (c->master_node == c->node) {
        *key = "can.master_node";
        return "the bridge's node id is the drive's";
    }
    if (c->zero_after > c->quick_stop_after) {
        *key = "bridge.zero_after";
        return "zero torque must come before the quick stop (zero_after <= quick_stop_after)";
    }
    if (c->hb_timeout * 1e3 <= c->drive_hb_ms) {
        *key = "drive.heartbeat_timeout";
        return "must be longer than the drive's heartbeat period";
    }
    if (c->drive_consumer_ms > 0 && c->master_node == 0) {
        *key = "drive.consumer_ms";
        return "the drive cannot watch a master that sends no heartbeat (can.master_node = 0)";
    }
    if (c->drive_consumer_ms > 0 && c->drive_consumer_ms <= c->master_hb_ms) {
        *key = "drive.consumer_ms";
        return "must be longer than the bridge's heartbeat period";
    }
    if (c->drive_watchdog_ms > 0 && c->drive_watchdog_ms * 1e-3 < 2 * c->period) {
        *key = "drive.watchdog_ms";
        return "shorter than two periods: one late SYNC would stop the drive";
    }
    return NULL;
}

const char *bridge_phase_name(enum bridge_phase p)
{
    switch (p) {
    case BRIDGE_LINK_DOWN: return "LINK_DOWN";
    case BRIDGE_SDO: return "SDO";
    case BRIDGE_ENABLE: return "ENABLE";
    case BRIDGE_RUN: return "RUN";
    }
    return "?";
}

const char *bridge_fault_name(enum bridge_fault f)
{
    switch (f) {
    case BRIDGE_FAULT_OK: return "OK";
    case BRIDGE_FAULT_BOOT: return "BOOT";
    case BRIDGE_FAULT_BUS_OFF: return "BUS_OFF";
    case BRIDGE_FAULT_DOWN: return "DOWN";
    case BRIDGE_FAULT_HEARTBEAT: return "HEARTBEAT";
    case BRIDGE_FAULT_EMCY: return "EMCY";
    case BRIDGE_FAULT_SDO: return "SDO";
    }
    return "?";
}

static void queue(struct bridge *b, const struct co_frame *f)
{
    if (b->ntx >= BRIDGE_TX_MAX) {
        b->tx_dropped++;
        return;
    }
    b->tx[b->ntx++] = *f;
}

static void add_sdo(struct bridge *b, uint16_t index, uint8_t sub, uint8_t size, uint32_t v)
{
    b->sdo[b->n_sdo++] = (struct bridge_sdo_step){index, sub, size, v};
}

/* The configuration written at boot: each PDO disabled, mapped, typed synchronous, enabled
 * (CiA 301's order for changing a mapping), then the mode and the times. */
static void build_sdo_list(struct bridge *b)
{
    const struct bridge_config *c = &b->c;
    const uint32_t rpdo = co_cob_id(CO_FC_RPDO1, c->node), tpdo = co_cob_id(CO_FC_TPDO1, c->node);
    b->n_sdo = 0;
    add_sdo(b, CO_OD_RPDO1_COMM, 1, 4, 0x80000000u | rpdo);
    add_sdo(b, CO_OD_RPDO1_MAP, 0, 1, 0);
    for (int i = 0; i < CO_RPDO1_NMAP; i++)
        add_sdo(b, CO_OD_RPDO1_MAP, (uint8_t)(i + 1), 4, co_rpdo1_map[i]);
    add_sdo(b, CO_OD_RPDO1_MAP, 0, 1, CO_RPDO1_NMAP);
    add_sdo(b, CO_OD_RPDO1_COMM, 2, 1, 1);
    add_sdo(b, CO_OD_RPDO1_COMM, 1, 4, rpdo);
    add_sdo(b, CO_OD_TPDO1_COMM, 1, 4, 0x80000000u | tpdo);
    add_sdo(b, CO_OD_TPDO1_MAP, 0, 1, 0);
    for (int i = 0; i < CO_TPDO1_NMAP; i++)
        add_sdo(b, CO_OD_TPDO1_MAP, (uint8_t)(i + 1), 4, co_tpdo1_map[i]);
    add_sdo(b, CO_OD_TPDO1_MAP, 0, 1, CO_TPDO1_NMAP);
    add_sdo(b, CO_OD_TPDO1_COMM, 2, 1, 1);
    add_sdo(b, CO_OD_TPDO1_COMM, 1, 4, tpdo);
    add_sdo(b, CO_OD_MODES_OF_OPERATION, 0, 1, CO_MODE_CST);
    add_sdo(b, CO_OD_MAX_TORQUE, 0, 2, (uint32_t)c->scale.max_permille);
    add_sdo(b, CO_OD_PRODUCER_HB_TIME, 0, 2, (uint32_t)c->drive_hb_ms);
    add_sdo(b, CO_OD_WATCHDOG_TIME, 0, 2, (uint32_t)c->drive_watchdog_ms);
    if (c->drive_consumer_ms > 0)
        add_sdo(b, CO_OD_CONSUMER_HB_TIME, 1, 4,
                ((uint32_t)c->master_node << 16) | (uint32_t)c->drive_consumer_ms);
}

static void set_fault(struct bridge *b, enum bridge_fault f)
{
    if (b->fault != f)
        b->changed = 1;
    b->fault = f;
    /* What the drive is to apply from now on is zero, whether or not a frame can say so. */
    if (f != BRIDGE_FAULT_OK && f != BRIDGE_FAULT_BOOT)
        b->torque_target = 0;
}

static void send_sdo(struct bridge *b, int64_t now)
{
    const struct bridge_sdo_step *s = &b->sdo[b->sdo_step];
    struct co_sdo r = {CO_SDO_DOWNLOAD_REQ, s->index, s->sub, s->size, s->value};
    struct co_frame f;
    co_sdo_encode(&f, b->c.node, &r);
    queue(b, &f);
    b->sdo_tries++;
    b->sdo_deadline_ns = now + ns(b->c.sdo_timeout);
}

/* Boot from the start at @p at: NMT pre-operational, then the SDO list. */
static void start_boot(struct bridge *b, int64_t at)
{
    b->phase = BRIDGE_SDO;
    b->boot_at_ns = at;
    b->changed = 1;
}

static void boot_now(struct bridge *b, int64_t now)
{
    struct co_frame f;
    co_nmt_encode(&f, CO_NMT_PRE_OPERATIONAL, b->c.node);
    queue(b, &f);
    b->boot_at_ns = -1;
    b->sdo_step = 0;
    b->sdo_tries = 0;
    send_sdo(b, now);
}

static void enter_enable(struct bridge *b)
{
    b->phase = BRIDGE_ENABLE;
    b->seen_disabled = 0;
    b->changed = 1;
}

/* A fault that leaves the node configured: re-enable it through a disabled state. */
static void fault_reenable(struct bridge *b, enum bridge_fault f)
{
    set_fault(b, f);
    if (b->phase == BRIDGE_RUN || b->phase == BRIDGE_ENABLE)
        enter_enable(b);
}

void bridge_init(struct bridge *b, const struct bridge_config *c, int64_t now_ns)
{
    memset(b, 0, sizeof *b);
    b->c = *c;
    build_sdo_list(b);
    b->phase = BRIDGE_LINK_DOWN;
    b->bus = BRIDGE_BUS_DOWN;
    b->fault = BRIDGE_FAULT_DOWN;
    b->state = CIA402_UNKNOWN;
    b->nmt = CO_STATE_BOOTUP;
    b->last_hb_ns = -1;
    b->cmd_ns = -1;
    b->sample_seq = -1;
    b->bus_off_ns = -1;
    b->boot_at_ns = -1;
    co_watchdog_init(&b->hb, ns(c->hb_timeout));
    b->next_cycle_ns = now_ns;
    b->next_master_hb_ns = now_ns;
    b->changed = 1;
}

void bridge_link(struct bridge *b, int up, int64_t now_ns)
{
    if (!up && b->phase != BRIDGE_LINK_DOWN) {
        b->phase = BRIDGE_LINK_DOWN;
        b->bus = BRIDGE_BUS_DOWN;
        set_fault(b, BRIDGE_FAULT_DOWN);
        co_watchdog_disarm(&b->hb);
        b->changed = 1;
    } else if (up && b->phase == BRIDGE_LINK_DOWN) {
        /* What the drive did while the link was gone is unknown: configure it again. */
        b->bus = BRIDGE_BUS_ACTIVE;
        b->bus_off_ns = -1;
        set_fault(b, BRIDGE_FAULT_BOOT);
        start_boot(b, now_ns);
    }
}

static void on_sdo(struct bridge *b, const struct co_sdo *s, int64_t now)
{
    if (b->phase != BRIDGE_SDO || b->boot_at_ns >= 0 || b->sdo_step >= b->n_sdo)
        return;
    const struct bridge_sdo_step *want = &b->sdo[b->sdo_step];
    if (s->index != want->index || s->sub != want->sub)
        return;  /* a late answer to an earlier try */
    if (s->kind == CO_SDO_ABORT) {
        set_fault(b, BRIDGE_FAULT_SDO);
        start_boot(b, now + ns(b->c.boot_retry));
        return;
    }
    if (s->kind != CO_SDO_DOWNLOAD_RESP)
        return;
    b->sdo_step++;
    b->sdo_tries = 0;
    if (b->sdo_step < b->n_sdo) {
        send_sdo(b, now);
        return;
    }
    struct co_frame f;
    co_nmt_encode(&f, CO_NMT_START, b->c.node);
    queue(b, &f);
    enter_enable(b);
    b->next_cycle_ns = now;
}

/* A fault whose cause the bridge can still see: the drive stays disabled meanwhile. */
static int cause_present(const struct bridge *b)
{
    return b->bus == BRIDGE_BUS_OFF || b->hb.expired;
}

static void on_tpdo(struct bridge *b, const struct co_tpdo1 *p)
{
    b->statusword = p->statusword;
    b->torque_actual = p->torque_actual;
    b->error_code = p->error_code;
    b->op_mode = p->mode_display;
    enum cia402_state s = cia402_state_from_statusword(p->statusword);
    if (s != b->state)
        b->changed = 1;
    b->state = s;
    if (b->phase == BRIDGE_RUN && s != CIA402_OPERATION_ENABLED) {
        /* The drive left by itself (its watchdog, a fault, a lost master heartbeat). */
        enter_enable(b);
        b->seen_disabled = 1;
    } else if (b->phase == BRIDGE_ENABLE) {
        if (s != CIA402_OPERATION_ENABLED) {
            b->seen_disabled = 1;
        } else if (b->seen_disabled && !cause_present(b)) {
            if (b->fault != BRIDGE_FAULT_OK && b->fault != BRIDGE_FAULT_BOOT)
                b->recoveries++;
            set_fault(b, BRIDGE_FAULT_OK);
            b->phase = BRIDGE_RUN;
            b->changed = 1;
        }
    }
}

static void on_heartbeat(struct bridge *b, enum co_nmt_state st, int64_t now)
{
    int lost = co_watchdog_feed(&b->hb, now);
    b->last_hb_ns = now;
    enum co_nmt_state was = b->nmt;
    b->nmt = st;
    if (st == CO_STATE_BOOTUP && b->phase != BRIDGE_LINK_DOWN) {
        /* The drive (re)started: it has forgotten its configuration. */
        if (b->phase != BRIDGE_SDO || b->boot_at_ns < 0)
            start_boot(b, now);
        if (b->fault == BRIDGE_FAULT_OK)
            set_fault(b, BRIDGE_FAULT_BOOT);
        return;
    }
    if (lost && b->fault == BRIDGE_FAULT_HEARTBEAT && b->phase != BRIDGE_SDO) {
        /* Back; not operational means it restarted and needs the boot again. The fault stays
         * until the drive is enabled again. */
        if (st != CO_STATE_OPERATIONAL)
            start_boot(b, now);
        else
            enter_enable(b);
    }
    if (was != st)
        b->changed = 1;
}

static void on_emcy(struct bridge *b, const struct co_emcy *e)
{
    b->emcy_count++;
    b->emcy_code = e->code;
    b->changed = 1;
    if (e->code != CO_EMCY_NO_ERROR && e->reg != 0)
        fault_reenable(b, BRIDGE_FAULT_EMCY);
}

void bridge_frame(struct bridge *b, const struct co_frame *f, int64_t now_ns)
{
    const int node = b->c.node;
    int n;
    if (b->phase == BRIDGE_LINK_DOWN)
        return;
    if (f->id == co_cob_id(CO_FC_TPDO1, node)) {
        struct co_tpdo1 p;
        if (co_tpdo1_decode(f, node, &p) != CO_OK)
            goto bad;
        on_tpdo(b, &p);
    } else if (f->id == co_cob_id(CO_FC_HEARTBEAT, node)) {
        enum co_nmt_state st;
        if (co_heartbeat_decode(f, &n, &st) != CO_OK)
            goto bad;
        on_heartbeat(b, st, now_ns);
    } else if (f->id == co_cob_id(CO_FC_SDO_TX, node)) {
        struct co_sdo s;
        if (co_sdo_decode(f, &n, &s) != CO_OK)
            goto bad;
        on_sdo(b, &s, now_ns);
    } else if (f->id == co_cob_id(CO_FC_EMCY, node)) {
        struct co_emcy e;
        if (co_emcy_decode(f, &n, &e) != CO_OK)
            goto bad;
        on_emcy(b, &e);
    } else {
        return;  /* another node's traffic, or our own frames: not the drive's */
    }
    b->frames_rx++;
    /* A frame from the drive on a controller that went bus-off: the bus works again. */
    if (b->bus == BRIDGE_BUS_OFF && now_ns - b->bus_off_ns >= ns(b->c.bus_off_hold)) {
        b->bus = BRIDGE_BUS_ACTIVE;
        b->changed = 1;
    }
    return;
bad:
    b->frames_bad++;
}

void bridge_error_frame(struct bridge *b, uint32_t err_class, const uint8_t data[8],
                        int64_t now_ns)
{
    enum bridge_bus was = b->bus;
    b->error_frames++;
    b->frames_bad++;
    if (b->phase == BRIDGE_LINK_DOWN)
        return;
    if (err_class & CAN_ERR_CRTL) {
        const uint8_t d = data[1];
        if (d & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE))
            b->bus = BRIDGE_BUS_PASSIVE;
        else if (d & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING))
            b->bus = BRIDGE_BUS_WARNING;
        else if (d == CAN_ERR_CRTL_ACTIVE && b->bus != BRIDGE_BUS_OFF)
            b->bus = BRIDGE_BUS_ACTIVE;
    }
    if (err_class & CAN_ERR_RESTARTED)
        b->bus = BRIDGE_BUS_ACTIVE;
    if (err_class & CAN_ERR_BUSOFF) {
        b->bus = BRIDGE_BUS_OFF;
        b->bus_off_ns = now_ns;
        fault_reenable(b, BRIDGE_FAULT_BUS_OFF);
    }
    if (b->bus != was)
        b->changed = 1;
}

/* One cycle: RPDO (controlword, torque, sample) then SYNC. */
static void cycle(struct bridge *b, int64_t now)
{
    if (b->phase != BRIDGE_ENABLE && b->phase != BRIDGE_RUN)
        return;
    if (b->bus == BRIDGE_BUS_OFF)
        return;  /* a bus-off controller sends nothing */
    const int64_t age = b->cmd_ns < 0 ? -1 : now - b->cmd_ns;
    const enum co_hold h = co_hold_phase(age, ns(b->c.zero_after), ns(b->c.quick_stop_after));
    uint16_t cw;
    int16_t torque = 0;
    if (b->phase == BRIDGE_RUN) {
        if (h == CO_HOLD_QUICK_STOP) {
            cw = CIA402_CW_QUICK_STOP;
        } else {
            cw = CIA402_CW_ENABLE_OPERATION;
            if (h == CO_HOLD_TRACK)
                torque = b->cmd_permille;
        }
    } else if (!b->seen_disabled || cause_present(b)) {
        cw = CIA402_CW_DISABLE_VOLTAGE;
    } else if (h == CO_HOLD_QUICK_STOP) {
        cw = CIA402_CW_QUICK_STOP;  /* no commands: leave it stopped */
    } else {
        cw = cia402_master_next(b->state, b->controlword);
    }
    if (b->fault != BRIDGE_FAULT_OK)
        torque = 0;
    b->controlword = cw;
    if (torque != b->torque_target)
        b->changed = 1;
    b->torque_target = torque;
    /* No sample yet: all ones, which a lockstep simulator never awaits early on. */
    struct co_rpdo1 p = {cw, torque, b->sample_seq < 0 ? 0xFFFFFFFFu : (uint32_t)b->sample_seq};
    struct co_frame f;
    co_rpdo1_encode(&f, b->c.node, &p);
    queue(b, &f);
    b->sync_counter = co_sync_next(b->sync_counter);
    co_sync_encode(&f, b->sync_counter);
    queue(b, &f);
    b->syncs++;
}

void bridge_command(struct bridge *b, double force, int enable, int64_t sample_seq,
                    int64_t now_ns)
{
    int sat = 0;
    b->cmd_permille = enable ? co_force_to_permille(&b->c.scale, force, &sat) : 0;
    b->saturated += sat;
    b->cmd_ns = now_ns;
    b->sample_seq = sample_seq < 0 ? -1 : (int64_t)(uint32_t)sample_seq;
    cycle(b, now_ns);
    b->next_cycle_ns = now_ns + ns(1.5 * b->c.period);
}

int64_t bridge_tick(struct bridge *b, int64_t now)
{
    const int64_t period = ns(b->c.period);
    if (b->phase == BRIDGE_SDO) {
        if (b->boot_at_ns >= 0) {
            if (now >= b->boot_at_ns)
                boot_now(b, now);
        } else if (now >= b->sdo_deadline_ns) {
            if (b->sdo_tries >= b->c.sdo_retries) {
                set_fault(b, BRIDGE_FAULT_SDO);
                start_boot(b, now + ns(b->c.boot_retry));
            } else {
                send_sdo(b, now);
            }
        }
    }
    if (co_watchdog_check(&b->hb, now) && b->phase != BRIDGE_LINK_DOWN) {
        fault_reenable(b, BRIDGE_FAULT_HEARTBEAT);
        b->changed = 1;
    }
    if (now >= b->next_cycle_ns) {
        if (!(b->c.lockstep && b->cmd_ns >= 0))
            cycle(b, now);
        b->next_cycle_ns += period;
        if (b->next_cycle_ns <= now)
            b->next_cycle_ns = now + period;  /* missed slots are skipped, never burst */
    }
    if (b->c.master_node > 0 && now >= b->next_master_hb_ns) {
        if (b->phase != BRIDGE_LINK_DOWN && b->bus != BRIDGE_BUS_OFF) {
            struct co_frame f;
            co_heartbeat_encode(&f, b->c.master_node, CO_STATE_OPERATIONAL);
            queue(b, &f);
        }
        b->next_master_hb_ns = now + (int64_t)b->c.master_hb_ms * 1000000;
    }
    int64_t next = b->next_cycle_ns;
    if (b->c.master_node > 0 && b->next_master_hb_ns < next)
        next = b->next_master_hb_ns;
    if (b->phase == BRIDGE_SDO) {
        int64_t t = b->boot_at_ns >= 0 ? b->boot_at_ns : b->sdo_deadline_ns;
        if (t < next)
            next = t;
    }
    return next;
}

enum cia402_state bridge_reported_state(const struct bridge *b)
{
    if (b->fault != BRIDGE_FAULT_OK && b->fault != BRIDGE_FAULT_BOOT)
        return CIA402_FAULT;
    return b->state == CIA402_UNKNOWN ? CIA402_NOT_READY : b->state;
}

double bridge_force_actual(const struct bridge *b)
{
    return co_permille_to_force(&b->c.scale, b->torque_actual);
}
