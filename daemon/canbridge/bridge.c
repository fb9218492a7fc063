/* The CAN bridge's logic: see bridge.h. */
#include "bridge.h"

#include <linux/can/error.h>
#include <stdarg.h>
#include <stdio.h>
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
    c->torque_tolerance = 10;
    c->torque_lag = 0.005;
    c->tpdo_periods = 2;
    c->readback_period = 1.0;
    c->intrusion_warn = 0;
    c->auto_reset = 0;
    co_scale_default(&c->scale);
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
    if (c->readback_period > 0 && c->readback_period < 10 * c->sdo_timeout) {
        *key = "bridge.readback_period";
        return "shorter than ten SDO timeouts: the read-back would crowd the bus";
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
    case BRIDGE_HALTED: return "HALTED";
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
    case BRIDGE_FAULT_DRIVE: return "DRIVE";
    case BRIDGE_FAULT_NMT: return "NMT";
    case BRIDGE_FAULT_REBOOT: return "REBOOT";
    case BRIDGE_FAULT_TPDO_MISSING: return "TPDO_MISSING";
    case BRIDGE_FAULT_MISMATCH: return "MISMATCH";
    case BRIDGE_FAULT_INTRUSION: return "INTRUSION";
    case BRIDGE_FAULT_CONFIG: return "CONFIG";
    case BRIDGE_FAULT_WATCHDOG: return "WATCHDOG";
    }
    return "?";
}

int bridge_fault_latches(enum bridge_fault f)
{
    switch (f) {
    case BRIDGE_FAULT_EMCY:
    case BRIDGE_FAULT_DRIVE:
    case BRIDGE_FAULT_NMT:
    case BRIDGE_FAULT_REBOOT:
    case BRIDGE_FAULT_MISMATCH:
    case BRIDGE_FAULT_INTRUSION:
    case BRIDGE_FAULT_CONFIG:
        return 1;
    case BRIDGE_FAULT_OK:
    case BRIDGE_FAULT_BOOT:
    case BRIDGE_FAULT_BUS_OFF:
    case BRIDGE_FAULT_DOWN:
    case BRIDGE_FAULT_HEARTBEAT:
    case BRIDGE_FAULT_SDO:
    case BRIDGE_FAULT_WATCHDOG:
    case BRIDGE_FAULT_TPDO_MISSING:
        break;
    }
    return 0;
}

static void queue(struct bridge *b, const struct co_frame *f)
{
    if (b->ntx >= BRIDGE_TX_MAX) {
        b->tx_dropped++;
        return;
    }
    b->tx[b->ntx++] = *f;
}

static void add_sdo(struct bridge_sdo_step *list, int *n, uint16_t index, uint8_t sub,
                    uint8_t size, uint32_t v)
{
    list[(*n)++] = (struct bridge_sdo_step){index, sub, size, v};
}

/* The configuration written at boot: each PDO disabled, mapped, typed synchronous, enabled
 * (CiA 301's order for changing a mapping), then the mode, the limits and the times. The
 * safety objects among them are read back after it, and again in RUN. */
static void build_sdo_lists(struct bridge *b)
{
    const struct bridge_config *c = &b->c;
    const uint32_t rpdo = co_cob_id(CO_FC_RPDO1, c->node), tpdo = co_cob_id(CO_FC_TPDO1, c->node);
    struct bridge_sdo_step *w = b->sdo;
    int *n = &b->n_sdo;
    *n = 0;
    add_sdo(w, n, CO_OD_RPDO1_COMM, 1, 4, 0x80000000u | rpdo);
    add_sdo(w, n, CO_OD_RPDO1_MAP, 0, 1, 0);
    for (int i = 0; i < CO_RPDO1_NMAP; i++)
        add_sdo(w, n, CO_OD_RPDO1_MAP, (uint8_t)(i + 1), 4, co_rpdo1_map[i]);
    add_sdo(w, n, CO_OD_RPDO1_MAP, 0, 1, CO_RPDO1_NMAP);
    add_sdo(w, n, CO_OD_RPDO1_COMM, 2, 1, 1);
    add_sdo(w, n, CO_OD_RPDO1_COMM, 1, 4, rpdo);
    add_sdo(w, n, CO_OD_TPDO1_COMM, 1, 4, 0x80000000u | tpdo);
    add_sdo(w, n, CO_OD_TPDO1_MAP, 0, 1, 0);
    for (int i = 0; i < CO_TPDO1_NMAP; i++)
        add_sdo(w, n, CO_OD_TPDO1_MAP, (uint8_t)(i + 1), 4, co_tpdo1_map[i]);
    add_sdo(w, n, CO_OD_TPDO1_MAP, 0, 1, CO_TPDO1_NMAP);
    add_sdo(w, n, CO_OD_TPDO1_COMM, 2, 1, 1);
    add_sdo(w, n, CO_OD_TPDO1_COMM, 1, 4, tpdo);
    const int first_safety = *n;
    add_sdo(w, n, CO_OD_MODES_OF_OPERATION, 0, 1, CO_MODE_CST);
    add_sdo(w, n, CO_OD_MAX_TORQUE, 0, 2, (uint32_t)c->scale.max_permille);
    /* A master that goes (NMT stop or pre-operational by anyone) must leave no torque on. */
    add_sdo(w, n, CO_OD_ABORT_CONNECTION, 0, 2, CO_ABORT_QUICK_STOP);
    add_sdo(w, n, CO_OD_PRODUCER_HB_TIME, 0, 2, (uint32_t)c->drive_hb_ms);
    add_sdo(w, n, CO_OD_WATCHDOG_TIME, 0, 2, (uint32_t)c->drive_watchdog_ms);
    if (c->drive_consumer_ms > 0)
        add_sdo(w, n, CO_OD_CONSUMER_HB_TIME, 1, 4,
                ((uint32_t)c->master_node << 16) | (uint32_t)c->drive_consumer_ms);
    b->n_rb = 0;
    for (int i = first_safety; i < *n; i++)
        b->rb[b->n_rb++] = w[i];
}

/* A fault of the link alone: the torque is zero from now on, whether or not a frame can say
 * so. A drive HALTED for a fault of its own keeps that one. */
static void set_fault(struct bridge *b, enum bridge_fault f)
{
    if (b->phase == BRIDGE_HALTED || (bridge_fault_latches(b->fault) && f != BRIDGE_FAULT_OK))
        return;
    if (b->fault != f) {
        b->changed = 1;
        b->reason[0] = '\0';  /* a new fault: its words, if any, come after */
    }
    b->fault = f;
    if (f != BRIDGE_FAULT_OK && f != BRIDGE_FAULT_BOOT)
        b->torque_target = 0;
}

__attribute__((format(printf, 2, 3)))
static void say(struct bridge *b, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(b->reason, sizeof b->reason, fmt, ap);
    va_end(ap);
}

static void forget_cycles(struct bridge *b)
{
    b->pending = 0;
    b->cycles_valid = 0;
    b->operational_seen = 0;
    b->stopped_itself = 0;
}

/* The oldest SYNC not yet answered, or NULL. */
static const struct bridge_cycle *oldest_pending(const struct bridge *b)
{
    if (b->pending <= 0)
        return NULL;
    return &b->cycles[(b->cycle_head - (unsigned)b->pending) % BRIDGE_CYCLES];
}

/* RPDO (controlword, torque, sample) then SYNC, remembered for the TPDO that must answer. */
static void send_cycle(struct bridge *b, uint16_t cw, int16_t torque, int64_t now)
{
    const uint32_t sample = b->sample_seq < 0 ? 0xFFFFFFFFu : (uint32_t)b->sample_seq;
    struct co_rpdo1 p = {cw, torque, sample};
    struct co_frame f;
    co_rpdo1_encode(&f, b->c.node, &p);
    queue(b, &f);
    b->sync_counter = co_sync_next(b->sync_counter);
    co_sync_encode(&f, b->sync_counter);
    queue(b, &f);
    b->syncs++;
    b->cycles[b->cycle_head++ % BRIDGE_CYCLES] =
        (struct bridge_cycle){cw, torque, (uint8_t)sample, now, now};
    if (b->cycles_valid < BRIDGE_CYCLES)
        b->cycles_valid++;
    if (b->pending < BRIDGE_CYCLES)
        b->pending++;  /* else the oldest is forgotten: long past its TPDO's time */
}

/* The drive's safe state: its power stage disabled at a SYNC of ours, then NMT stopped, so that
 * no PDO of anybody's is processed. Tried even on a bus-off controller: a frame it cannot send
 * is lost, one it can is the torque cut. */
static void safe_state(struct bridge *b, int64_t now)
{
    send_cycle(b, CIA402_CW_DISABLE_VOLTAGE, 0, now);
    struct co_frame f;
    co_nmt_encode(&f, CO_NMT_STOP, b->c.node);
    queue(b, &f);
    b->controlword = CIA402_CW_DISABLE_VOLTAGE;
    b->torque_target = 0;
}

/* HALTED, the node seen operational again (another node started it): the safe state again, at
 * most once a period however fast the other node is. */
static void restop(struct bridge *b, int64_t now)
{
    if (now < b->restop_ns)
        return;
    b->restop_ns = now + ns(b->c.period);
    b->restops++;
    safe_state(b, now);
}

/* A fault of the drive or of its bus: the drive to its safe state at once, HALTED until a
 * reset. The first cause is the one reported; later ones are only counted. */
__attribute__((format(printf, 4, 5)))
static void halt(struct bridge *b, enum bridge_fault f, int64_t now, const char *fmt, ...)
{
    if (b->phase == BRIDGE_HALTED)
        return;
    b->fault = f;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(b->reason, sizeof b->reason, fmt, ap);
    va_end(ap);
    b->phase = BRIDGE_HALTED;
    b->halted_ns = now;
    b->restop_ns = now + ns(b->c.period);
    b->rb_step = -1;
    b->changed = 1;
    b->cmd_new = 0;
    forget_cycles(b);
    safe_state(b, now);
    b->pending = 1;  /* the SYNC of the safe state: its TPDO is no news */
}

static void send_sdo(struct bridge *b, const struct bridge_sdo_step *s, int upload, int64_t now)
{
    struct co_sdo r = {upload ? CO_SDO_UPLOAD_REQ : CO_SDO_DOWNLOAD_REQ, s->index, s->sub,
                       upload ? 0 : s->size, upload ? 0 : s->value};
    struct co_frame f;
    co_sdo_encode(&f, b->c.node, &r);
    queue(b, &f);
    b->sdo_deadline_ns = now + ns(b->c.sdo_timeout);
}

/* Boot from the start at @p at: NMT pre-operational, then the SDO list, then its read-back. */
static void start_boot(struct bridge *b, int64_t at)
{
    b->phase = BRIDGE_SDO;
    b->state = CIA402_UNKNOWN;  /* what the drive says from now on is a new story */
    b->boot_at_ns = at;
    b->rb_step = -1;
    b->changed = 1;
    forget_cycles(b);
}

static void boot_now(struct bridge *b, int64_t now)
{
    struct co_frame f;
    co_nmt_encode(&f, CO_NMT_PRE_OPERATIONAL, b->c.node);
    queue(b, &f);
    b->boot_at_ns = -1;
    b->sdo_step = 0;
    b->sdo_tries = 1;
    send_sdo(b, &b->sdo[0], 0, now);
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
    if (b->phase == BRIDGE_HALTED)
        return;
    set_fault(b, f);
    if (b->phase == BRIDGE_RUN || b->phase == BRIDGE_ENABLE)
        enter_enable(b);
}

void bridge_init(struct bridge *b, const struct bridge_config *c, int64_t now_ns)
{
    memset(b, 0, sizeof *b);
    b->c = *c;
    build_sdo_lists(b);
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
    b->rb_step = -1;
    co_watchdog_init(&b->hb, ns(c->hb_timeout));
    b->next_cycle_ns = now_ns;
    b->next_master_hb_ns = now_ns;
    b->rb_next_ns = now_ns;
    b->changed = 1;
}

void bridge_link(struct bridge *b, int up, int64_t now_ns)
{
    const int latched = bridge_fault_latches(b->fault);
    if (!up && b->phase != BRIDGE_LINK_DOWN) {
        b->phase = BRIDGE_LINK_DOWN;
        b->bus = BRIDGE_BUS_DOWN;
        if (!latched)
            set_fault(b, BRIDGE_FAULT_DOWN);
        co_watchdog_disarm(&b->hb);
        forget_cycles(b);
        b->rb_step = -1;
        b->changed = 1;
    } else if (up && b->phase == BRIDGE_LINK_DOWN) {
        b->bus = BRIDGE_BUS_ACTIVE;
        b->bus_off_ns = -1;
        if (latched) {
            /* What the drive did meanwhile is unknown, and the reset is still owed. */
            const enum bridge_fault f = b->fault;
            char why[BRIDGE_REASON_MAX];
            memcpy(why, b->reason, sizeof why);
            b->phase = BRIDGE_SDO;
            halt(b, f, now_ns, "%s", why);
            return;
        }
        /* What the drive did while the link was gone is unknown: configure it again. */
        set_fault(b, BRIDGE_FAULT_BOOT);
        start_boot(b, now_ns);
    }
}

/* ---- SDO: the boot's writes and the read-backs ---- */

static void readback_start(struct bridge *b, int64_t now)
{
    b->rb_step = 0;
    b->rb_tries = 1;
    send_sdo(b, &b->rb[0], 1, now);
}

/* The boot's last write is answered, or its read-back is done: NMT start, then enable. */
static void boot_done(struct bridge *b, int64_t now)
{
    struct co_frame f;
    co_nmt_encode(&f, CO_NMT_START, b->c.node);
    queue(b, &f);
    b->rb_step = -1;
    b->rb_next_ns = now + ns(b->c.readback_period);
    forget_cycles(b);
    enter_enable(b);
    b->next_cycle_ns = now;
}

static uint32_t masked(uint32_t v, uint8_t size)
{
    return size >= 4 ? v : v & ((1u << (8 * size)) - 1u);
}

/* An answer to a read-back: the value written, or a fault. */
static void on_readback(struct bridge *b, const struct co_sdo *s, int64_t now)
{
    const struct bridge_sdo_step *want = &b->rb[b->rb_step];
    const int booting = b->phase == BRIDGE_SDO;
    if (s->kind == CO_SDO_ABORT || masked(s->value, want->size) != masked(want->value, want->size)) {
        if (booting) {
            /* The drive did not take the configuration: boot again later. */
            set_fault(b, BRIDGE_FAULT_SDO);
            say(b, "0x%04X:%u reads back 0x%X after the boot wrote 0x%X", want->index,
                want->sub, s->kind == CO_SDO_ABORT ? 0 : s->value, want->value);
            start_boot(b, now + ns(b->c.boot_retry));
        } else if (s->kind == CO_SDO_ABORT) {
            halt(b, BRIDGE_FAULT_CONFIG, now, "the drive refuses to read 0x%04X:%u (abort 0x%08X)",
                 want->index, want->sub, s->value);
        } else {
            halt(b, BRIDGE_FAULT_CONFIG, now, "0x%04X:%u reads 0x%X, configured 0x%X",
                 want->index, want->sub, masked(s->value, want->size), want->value);
        }
        return;
    }
    if (s->kind != CO_SDO_UPLOAD_RESP)
        return;
    if (++b->rb_step < b->n_rb) {
        b->rb_tries = 1;
        send_sdo(b, &b->rb[b->rb_step], 1, now);
        return;
    }
    b->readbacks++;
    if (booting) {
        boot_done(b, now);
    } else {
        b->rb_step = -1;
        b->rb_next_ns = now + ns(b->c.readback_period);
    }
}

static void on_sdo(struct bridge *b, const struct co_sdo *s, int64_t now)
{
    if (b->rb_step >= 0 && b->rb_step < b->n_rb) {
        const struct bridge_sdo_step *want = &b->rb[b->rb_step];
        if (s->index == want->index && s->sub == want->sub &&
            (s->kind == CO_SDO_UPLOAD_RESP || s->kind == CO_SDO_ABORT))
            on_readback(b, s, now);
        return;  /* an answer to another node's request, or a late one of ours */
    }
    if (b->phase != BRIDGE_SDO || b->boot_at_ns >= 0 || b->sdo_step >= b->n_sdo)
        return;
    const struct bridge_sdo_step *want = &b->sdo[b->sdo_step];
    if (s->index != want->index || s->sub != want->sub)
        return;  /* a late answer to an earlier try */
    if (s->kind == CO_SDO_ABORT) {
        set_fault(b, BRIDGE_FAULT_SDO);
        say(b, "the drive refused 0x%04X:%u = 0x%X (abort 0x%08X)", want->index, want->sub,
            want->value, s->value);
        start_boot(b, now + ns(b->c.boot_retry));
        return;
    }
    if (s->kind != CO_SDO_DOWNLOAD_RESP)
        return;
    b->sdo_step++;
    b->sdo_tries = 1;
    if (b->sdo_step < b->n_sdo) {
        send_sdo(b, &b->sdo[b->sdo_step], 0, now);
        return;
    }
    if (b->n_rb > 0)
        readback_start(b, now);
    else
        boot_done(b, now);
}

/* ---- what the drive applied: the TPDO against the SYNC it answers ---- */

/* A fault whose cause the bridge can still see: the drive stays disabled meanwhile. */
static int cause_present(const struct bridge *b)
{
    return b->bus == BRIDGE_BUS_OFF || b->hb.expired;
}

/* Whether a drive in @p from can show @p to after controlword @p cw: stay (a transition may
 * take a while), take the one @p cw commands, or fault. */
static int state_follows(enum cia402_state from, uint16_t cw, enum cia402_state to)
{
    if (from == CIA402_UNKNOWN || to == from || to == CIA402_FAULT ||
        to == CIA402_FAULT_REACTION)
        return 1;
    /* A quick stop ends in switch on disabled by itself (option codes 1 to 4). */
    if (from == CIA402_QUICK_STOP_ACTIVE && to == CIA402_SWITCH_ON_DISABLED)
        return 1;
    struct cia402_drive d;
    cia402_drive_init(&d);
    d.state = from;
    cia402_drive_controlword(&d, cw);
    cia402_drive_step(&d);
    return d.state == to;
}


/* @return 1 when the TPDO agrees with the SYNC @p c it answers, else 0 (the drive halted). */
static int in_fault(enum cia402_state s)
{
    return s == CIA402_FAULT || s == CIA402_FAULT_REACTION;
}

/* The targets the drive can be following when it answers cycle @p k (its index since the
 * start) at @p now: the current loop takes up to torque_lag to follow a target, and a drive
 * that answered late by some time applied what it had that much longer ago. So: every target
 * sent from (the SYNC's time - its lateness - torque_lag) to the SYNC's own, and the one in
 * force then; a burst of TPDOs shares the earliest start. @return 0 when the cycles remembered
 * do not reach back so far (not judged). */
static int torque_window(struct bridge *b, unsigned k, int64_t now, int *lo, int *hi)
{
    const struct bridge_cycle *c = &b->cycles[k % BRIDGE_CYCLES];
    int64_t from = c->sent_ns - (now - c->sent_ns) - ns(b->c.torque_lag);
    /* TPDOs in a burst: the drive caught up without its current loop running in between. */
    if (now - b->tpdo_ns < ns(b->c.period) / 2 && b->window_from_ns < from)
        from = b->window_from_ns;
    b->tpdo_ns = now;
    b->window_from_ns = from;
    *lo = *hi = c->torque;
    const unsigned newest = b->cycle_head - 1u;
    const unsigned back = newest - k;  /* cycles sent after k */
    for (unsigned j = 1;; j++) {
        if (back + j >= (unsigned)b->cycles_valid)
            return 0;
        const struct bridge_cycle *e = &b->cycles[(k - j) % BRIDGE_CYCLES];
        if (e->torque < *lo)
            *lo = e->torque;
        if (e->torque > *hi)
            *hi = e->torque;
        if (e->sent_ns <= from)
            return 1;  /* the target in force when the window begins */
    }
}

static int tpdo_agrees(struct bridge *b, const struct co_tpdo1 *p, const struct bridge_cycle *c,
                       unsigned k, enum cia402_state was, enum cia402_state s, int64_t now)
{
    /* A drive found in FAULT at its boot (after a reset) is reset by the enable sequence; one
     * that falls into FAULT afterwards has a fault of its own. */
    if (in_fault(s) && was != CIA402_UNKNOWN && !in_fault(was)) {
        halt(b, BRIDGE_FAULT_DRIVE, now, "the drive reports FAULT (error code 0x%04X)",
             p->error_code);
        return 0;
    }
    if (p->sample_seq8 != c->sample8) {
        halt(b, BRIDGE_FAULT_MISMATCH, now,
             "the drive applied sample ..%02X at a SYNC whose RPDO named ..%02X: another RPDO",
             p->sample_seq8, c->sample8);
        return 0;
    }
    if (p->mode_display != CO_MODE_CST) {
        halt(b, BRIDGE_FAULT_MISMATCH, now, "mode of operation display %d, not %d (CST)",
             p->mode_display, CO_MODE_CST);
        return 0;
    }
    /* The drive's own quick stop when the master went quiet (its watchdog's EMCY came first):
     * to QUICK_STOP_ACTIVE, or from SWITCHED_ON or READY to SWITCH_ON_DISABLED, is explained;
     * any other change the controlword did not command is not. */
    const int own_stop = b->stopped_itself && (s == CIA402_QUICK_STOP_ACTIVE ||
                                               s == CIA402_SWITCH_ON_DISABLED);
    if (!state_follows(was, c->controlword, s) && !own_stop) {
        halt(b, BRIDGE_FAULT_MISMATCH, now, "the statusword went from %s to %s on controlword 0x%04X",
             cia402_state_name(was), cia402_state_name(s), c->controlword);
        return 0;
    }
    int lo, hi;
    if (b->phase == BRIDGE_RUN && s == CIA402_OPERATION_ENABLED &&
        torque_window(b, k, now, &lo, &hi) &&
        (p->torque_actual < lo - b->c.torque_tolerance || p->torque_actual > hi + b->c.torque_tolerance)) {
        halt(b, BRIDGE_FAULT_MISMATCH, now,
             "torque actual %d per mille, the targets it could follow were %d to %d",
             p->torque_actual, lo, hi);
        return 0;
    }
    if ((p->statusword & CIA402_SW_LIMIT) && c->torque >= -b->c.scale.max_permille &&
        c->torque <= b->c.scale.max_permille) {
        halt(b, BRIDGE_FAULT_MISMATCH, now,
             "the drive clips %d per mille (statusword bit 11): its limit is not the %d set",
             c->torque, b->c.scale.max_permille);
        return 0;
    }
    return 1;
}

/* It answers the oldest waiting SYNC whose RPDO named the sample it echoes: those before that
 * one went unanswered (lost, or missed by a drive that stalled). None such: another RPDO was
 * applied (the echo check says so). @return the cycle it answers; pending then counts it. */
static unsigned answered_cycle(struct bridge *b, uint8_t sample8)
{
    int age = b->pending;
    while (age > 1 && b->cycles[(b->cycle_head - (unsigned)age) % BRIDGE_CYCLES].sample8 !=
                          sample8)
        age--;
    if (age > 1 || b->cycles[(b->cycle_head - 1u) % BRIDGE_CYCLES].sample8 == sample8)
        b->pending = age;
    else
        b->pending = 1;  /* no match: the oldest is judged, and the echo disagrees */
    return b->cycle_head - (unsigned)b->pending;
}

/* A TPDO that agrees with what was sent moves the phase: RUN back to ENABLE when the drive
 * is no longer enabled (the bridge's own quick stop), ENABLE to RUN once it is again. */
static void follow_agreed_state(struct bridge *b, enum cia402_state s)
{
    const int enabled = s == CIA402_OPERATION_ENABLED;
    if (b->phase == BRIDGE_RUN && !enabled) {
        /* The quick stop the bridge itself sent when commands stopped. */
        enter_enable(b);
        b->seen_disabled = 1;
    } else if (b->phase == BRIDGE_ENABLE) {
        if (!enabled) {
            b->seen_disabled = 1;
        } else if (b->seen_disabled && !cause_present(b)) {
            if (b->fault != BRIDGE_FAULT_OK && b->fault != BRIDGE_FAULT_BOOT) {
                b->recoveries++;
                b->last_reset = BRIDGE_RESET_LINK;
            }
            set_fault(b, BRIDGE_FAULT_OK);
            b->phase = BRIDGE_RUN;
            b->stopped_itself = 0;
            b->changed = 1;
        }
    }
}

static void on_tpdo(struct bridge *b, const struct co_tpdo1 *p, int64_t now)
{
    const enum cia402_state was = b->state;
    const enum cia402_state s = cia402_state_from_statusword(p->statusword);
    b->statusword = p->statusword;
    b->torque_actual = p->torque_actual;
    b->error_code = p->error_code;
    b->op_mode = p->mode_display;
    if (s != b->state)
        b->changed = 1;
    b->state = s;
    if (b->phase == BRIDGE_HALTED) {
        if (b->pending > 0)
            b->pending--;  /* the answer to the safe state's SYNC */
        else
            restop(b, now);  /* the node answers SYNCs: somebody started it again */
        return;
    }
    if (b->phase != BRIDGE_ENABLE && b->phase != BRIDGE_RUN)
        return;
    if (b->pending == 0) {
        b->tpdo_extra++;
        halt(b, BRIDGE_FAULT_MISMATCH, now, "a TPDO that answers no SYNC of the bridge's: "
             "another node poses as the drive");
        return;
    }
    const unsigned k = answered_cycle(b, p->sample_seq8);
    const struct bridge_cycle c = *oldest_pending(b);
    b->pending--;
    b->operational_seen = 1;
    if (!tpdo_agrees(b, p, &c, k, was, s, now)) {
        b->mismatches++;
        return;
    }
    follow_agreed_state(b, s);
}

static const char *nmt_name(enum co_nmt_state st)
{
    return co_nmt_state_name(st);
}

static void on_heartbeat(struct bridge *b, enum co_nmt_state st, int64_t now)
{
    int lost = co_watchdog_feed(&b->hb, now);
    b->last_hb_ns = now;
    enum co_nmt_state was = b->nmt;
    b->nmt = st;
    if (was != st)
        b->changed = 1;
    const int enabled = b->phase == BRIDGE_RUN || (b->phase == BRIDGE_ENABLE && b->operational_seen);
    if (b->phase == BRIDGE_HALTED) {
        if (st == CO_STATE_OPERATIONAL)
            restop(b, now);  /* started again by somebody: stopped again */
        return;
    }
    if (st == CO_STATE_BOOTUP && enabled) {
        b->boots_enabled++;
        halt(b, BRIDGE_FAULT_REBOOT, now, "the drive booted while enabled (a power loss, or a "
             "reset by another node)");
        return;
    }
    if (st == CO_STATE_BOOTUP && b->phase != BRIDGE_LINK_DOWN) {
        /* The drive (re)started before it was enabled: it has forgotten its configuration. */
        if (b->phase != BRIDGE_SDO || b->boot_at_ns < 0)
            start_boot(b, now);
        if (b->fault == BRIDGE_FAULT_OK)
            set_fault(b, BRIDGE_FAULT_BOOT);
        return;
    }
    if (enabled && st != CO_STATE_OPERATIONAL) {
        halt(b, BRIDGE_FAULT_NMT, now, "the drive's heartbeat says %s, not OPERATIONAL",
             nmt_name(st));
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
}

/* EMCY codes of the communication class (0x81xx, 0x82xx): the drive's own watchdog or heartbeat
 * consumer stopped it because the master went quiet, a fault of the link. */
static int emcy_of_the_link(uint16_t code)
{
    return (code & 0xFF00u) == 0x8100u || (code & 0xFF00u) == 0x8200u;
}

static void on_emcy(struct bridge *b, const struct co_emcy *e, int64_t now)
{
    b->emcy_count++;
    b->emcy_code = e->code;
    b->changed = 1;
    if (e->code == CO_EMCY_NO_ERROR || e->reg == 0 || b->phase == BRIDGE_HALTED)
        return;
    if (emcy_of_the_link(e->code)) {
        b->stopped_itself = 1;
        fault_reenable(b, BRIDGE_FAULT_WATCHDOG);
        say(b, "the drive stopped itself: EMCY 0x%04X (the master went quiet)", e->code);
    } else {
        halt(b, BRIDGE_FAULT_EMCY, now, "EMCY 0x%04X from the drive (error register 0x%02X)",
             e->code, e->reg);
    }
}

/* ---- other nodes ---- */

__attribute__((format(printf, 3, 4)))
static void intrusion(struct bridge *b, int64_t now, const char *fmt, ...)
{
    b->intrusions++;
    b->changed = 1;
    if (b->c.intrusion_warn) {
        b->warnings++;
        b->warning = BRIDGE_WARN_INTRUSION;
        return;
    }
    char why[BRIDGE_REASON_MAX];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(why, sizeof why, fmt, ap);
    va_end(ap);
    halt(b, BRIDGE_FAULT_INTRUSION, now, "%s", why);
}

/* A frame with an identifier only this master sends, which this socket never hears from
 * itself. @return 1 when it was one. */
static int foreign_master_frame(struct bridge *b, const struct co_frame *f, int64_t now)
{
    const int node = b->c.node;
    int n;
    if (f->id == CO_ID_NMT) {
        enum co_nmt_cmd cmd;
        if (co_nmt_decode(f, &cmd, &n) == CO_OK && (n == 0 || n == node))
            intrusion(b, now, "an NMT command 0x%02X for node %d from another node", cmd, n);
        return 1;
    }
    if (f->id == CO_ID_SYNC) {
        intrusion(b, now, "a SYNC from another node");
        return 1;
    }
    if (f->id == co_cob_id(CO_FC_RPDO1, node)) {
        intrusion(b, now, "an RPDO for node %d from another node", node);
        return 1;
    }
    if (f->id == co_cob_id(CO_FC_SDO_RX, node)) {
        struct co_sdo s;
        if (co_sdo_decode(f, &n, &s) == CO_OK && s.kind == CO_SDO_UPLOAD_REQ) {
            /* A service tool reading: a warning. */
            b->sdo_reads_foreign++;
            b->warnings++;
            b->warning = BRIDGE_WARN_SDO_READ;
            b->changed = 1;
        } else {
            intrusion(b, now, "an SDO write of 0x%04X:%u from another node", (unsigned)s.index,
                      (unsigned)s.sub);
        }
        return 1;
    }
    if (b->c.master_node > 0 && f->id == co_cob_id(CO_FC_HEARTBEAT, b->c.master_node)) {
        intrusion(b, now, "a heartbeat with the bridge's own node id %d", b->c.master_node);
        return 1;
    }
    return 0;
}

/* Bus-off is over. What the SYNCs sent before it got is unknown (the bus lost the frames of
 * a bus-off controller, and bus_off_hold has long passed): none is waited for any more. */
static void bus_back(struct bridge *b)
{
    b->bus = BRIDGE_BUS_ACTIVE;
    b->pending = 0;
    b->changed = 1;
}

void bridge_frame(struct bridge *b, const struct co_frame *f, int64_t now_ns)
{
    const int node = b->c.node;
    int n;
    if (b->phase == BRIDGE_LINK_DOWN)
        return;
    if (foreign_master_frame(b, f, now_ns))
        return;
    if (f->id == co_cob_id(CO_FC_TPDO1, node)) {
        struct co_tpdo1 p;
        if (co_tpdo1_decode(f, node, &p) != CO_OK)
            goto bad;
        on_tpdo(b, &p, now_ns);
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
        on_emcy(b, &e, now_ns);
    } else {
        return;  /* another node's traffic: not the drive's */
    }
    b->frames_rx++;
    /* A frame from the drive on a controller that went bus-off: the bus works again. */
    if (b->bus == BRIDGE_BUS_OFF && now_ns - b->bus_off_ns >= ns(b->c.bus_off_hold))
        bus_back(b);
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
    if ((err_class & CAN_ERR_RESTARTED) && b->bus == BRIDGE_BUS_OFF)
        bus_back(b);
    else if (err_class & CAN_ERR_RESTARTED)
        b->bus = BRIDGE_BUS_ACTIVE;
    if (err_class & CAN_ERR_BUSOFF) {
        b->bus = BRIDGE_BUS_OFF;
        b->bus_off_ns = now_ns;
        fault_reenable(b, BRIDGE_FAULT_BUS_OFF);
    }
    if (b->bus != was)
        b->changed = 1;
}

/* ---- cycles ---- */

static void cycle(struct bridge *b, int64_t now)
{
    if (b->phase != BRIDGE_ENABLE && b->phase != BRIDGE_RUN)
        return;
    if (b->bus == BRIDGE_BUS_OFF)
        return;  /* a bus-off controller sends nothing */
    /* A command stamped a moment after @p now (its drain began before it was read) is fresh. */
    const int64_t age = b->cmd_ns < 0 ? -1 : now > b->cmd_ns ? now - b->cmd_ns : 0;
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
    send_cycle(b, cw, torque, now);
}

/* Whether a SYNC's TPDO is waited for on the wall clock now: not in lockstep (the drive answers
 * at the plant's pace), not while bus-off, not once the fault is said. */
static int watching_tpdos(const struct bridge *b)
{
    return !b->c.lockstep && (b->phase == BRIDGE_ENABLE || b->phase == BRIDGE_RUN) &&
           b->bus != BRIDGE_BUS_OFF && b->fault != BRIDGE_FAULT_TPDO_MISSING;
}

/* A SYNC left without its TPDO for two periods is a fault. Time this bridge itself did not run
 * (a stall of the host, of which the drive's own delay is part) is not the drive's: the SYNCs
 * waiting then get their two periods afresh. */
static void check_tpdos(struct bridge *b, int64_t now)
{
    const int64_t period = ns(b->c.period);
    if (b->last_tick_ns > 0 && now - b->last_tick_ns > 2 * period) {
        for (int i = 0; i < b->pending; i++)
            b->cycles[(b->cycle_head - (unsigned)(i + 1)) % BRIDGE_CYCLES].wait_ns = now;
    }
    b->last_tick_ns = now;
    const struct bridge_cycle *c = oldest_pending(b);
    if (!c || !watching_tpdos(b))
        return;
    if (now - c->wait_ns > b->c.tpdo_periods * period) {
        /* The drive did not answer: whatever it applies now is not known to be ours. Cut the
         * torque (a disabled drive from the next SYNC), and enable it again once it answers.
         * A drive stopped by another node says so in its heartbeat (NMT, which halts it). */
        b->tpdo_missing++;
        fault_reenable(b, BRIDGE_FAULT_TPDO_MISSING);
        say(b, "a SYNC %.1f ms without its TPDO (%d waiting)", (double)(now - c->wait_ns) * 1e-6,
            b->pending);
        b->changed = 1;
    }
}

void bridge_command(struct bridge *b, double force, int enable, int64_t sample_seq,
                    int64_t now_ns)
{
    int sat = 0;
    b->cmd_permille = enable ? co_force_to_permille(&b->c.scale, force, &sat) : 0;
    b->saturated += sat;
    b->cmd_ns = now_ns;
    b->cmd_new = 1;
    /* No sample yet: all ones, which a lockstep simulator never awaits early on. */
    b->sample_seq = sample_seq < 0 ? -1 : (int64_t)(uint32_t)sample_seq;
}

void bridge_command_end(struct bridge *b, int64_t now_ns)
{
    if (!b->cmd_new)
        return;
    b->cmd_new = 0;
    cycle(b, now_ns);
    b->next_cycle_ns = now_ns + ns(1.5 * b->c.period);
}

int bridge_reset(struct bridge *b, int64_t now_ns)
{
    if (!bridge_fault_latches(b->fault))
        return 0;
    b->resets++;
    b->last_reset = BRIDGE_RESET_OPERATOR;
    b->fault = BRIDGE_FAULT_BOOT;
    b->reason[0] = '\0';
    b->changed = 1;
    if (b->phase != BRIDGE_LINK_DOWN)
        start_boot(b, now_ns);
    return 1;
}

/* The SDO channel's timers: the boot's start, a read-back due, an unanswered request. */
static void tick_sdo(struct bridge *b, int64_t now)
{
    if (b->phase == BRIDGE_SDO && b->boot_at_ns >= 0) {
        if (now >= b->boot_at_ns)
            boot_now(b, now);
        return;
    }
    const int reading = b->rb_step >= 0;
    const int running = b->phase == BRIDGE_RUN || b->phase == BRIDGE_ENABLE;
    if (b->phase == BRIDGE_RUN && !reading && b->c.readback_period > 0 && now >= b->rb_next_ns) {
        readback_start(b, now);
        return;
    }
    if (!(b->phase == BRIDGE_SDO || (running && reading)) || now < b->sdo_deadline_ns)
        return;
    int *tries = reading ? &b->rb_tries : &b->sdo_tries;
    const struct bridge_sdo_step *s = reading ? &b->rb[b->rb_step] : &b->sdo[b->sdo_step];
    if (*tries < b->c.sdo_retries) {
        (*tries)++;
        send_sdo(b, s, reading, now);
    } else if (b->phase == BRIDGE_SDO) {
        set_fault(b, BRIDGE_FAULT_SDO);
        say(b, "no answer from the drive to SDO 0x%04X:%u", s->index, s->sub);
        start_boot(b, now + ns(b->c.boot_retry));
    } else {
        halt(b, BRIDGE_FAULT_CONFIG, now, "no answer to the read-back of 0x%04X:%u", s->index,
             s->sub);
    }
}

int64_t bridge_tick(struct bridge *b, int64_t now)
{
    const int64_t period = ns(b->c.period);
    check_tpdos(b, now);
    tick_sdo(b, now);
    if (b->phase == BRIDGE_HALTED && b->c.auto_reset && now - b->halted_ns >= ns(b->c.boot_retry)) {
        bridge_reset(b, now);
        b->last_reset = BRIDGE_RESET_AUTO;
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
    if (b->phase == BRIDGE_SDO || b->rb_step >= 0) {
        int64_t t = b->boot_at_ns >= 0 ? b->boot_at_ns : b->sdo_deadline_ns;
        if (t < next)
            next = t;
    }
    if (b->phase == BRIDGE_RUN && b->c.readback_period > 0 && b->rb_step < 0 && b->rb_next_ns < next)
        next = b->rb_next_ns;
    if (b->phase == BRIDGE_HALTED && b->c.auto_reset) {
        const int64_t t = b->halted_ns + ns(b->c.boot_retry);
        if (t < next)
            next = t;
    }
    const struct bridge_cycle *c = oldest_pending(b);
    if (c && watching_tpdos(b)) {
        const int64_t t = c->wait_ns + b->c.tpdo_periods * period + 1;
        if (t < next)
            next = t;
    }
    /* Never a deadline in the past: the caller would spin at its real-time priority and starve
     * the drive it waits for. */
    return next > now ? next : now + period / 10;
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
