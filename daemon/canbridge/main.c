/*
 * pendulum-canbridge: the controller's side of the drive link. PENDULUM_FORCE in (LCM), the
 * CANopen master of one CiA 402 drive on a SocketCAN interface, PENDULUM_DRIVE out.
 *
 * One thread under SCHED_FIFO polls the LCM socket (its own bounded reader, lcm_rx.h; liblcm
 * only publishes), the CAN socket and its own deadlines; the
 * logic lives in bridge.c, fed with what this file reads and sending what it queues. The
 * interface may be absent or down at start and go and come at any time: the bridge reports
 * BUS_DOWN, looks for it every 100 ms, and boots the drive again once it is back.
 */
#include <lcm/lcm.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "bridge.h"
#include "pendulum/can_socket.h"
#include "pendulum/commander.h"
#include "pendulum/lcm_rx.h"
#include "pendulum/msg_guard.h"
#include "pendulum/opcmd.h"
#include "pendulum/opts.h"
#include "pendulum/os.h"
#include "pendulum/sender.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_force_cmd_t.h"
#include "pendulum_operator_cmd_t.h"
#include "settings.h"

#define LINK_POLL_NS 100000000LL
#define RX_BURST 32
#define STACK_PREFAULT (64 * 1024)
/* A drain reads the LCM socket until it is empty; this guards the CAN side against a flood. */
#define DRAIN_LIMIT_NS 1000000

static volatile sig_atomic_t stop_signal;

struct canbridge {
    const struct canbridge_settings *s;
    struct bridge b;
    lcm_t *lcm;                /* publishing only */
    struct lcm_rx rx;          /* PENDULUM_FORCE */
    struct can_socket can;     /* closed while the link is down */
    int warned_no_can;
    int64_t next_link_check_ns, next_pub_ns, next_wd_ns, wd_period_ns;
    int64_t seq, forces_bad;
    /* One commander: the controller followed, the others' and the forged commands counted and
     * ignored (sender.h). */
    struct sender_guard commander;
    /* Operator commands (a FAULT_RESET): who may give one. */
    struct opcmd_guard operators;
    /* Who this bridge is on PENDULUM_DRIVE: a random id and its start. */
    int64_t source_id, source_start;
    enum bridge_phase last_phase;
    enum bridge_fault last_fault;
};

static void usage(FILE *f)
{
    fprintf(f,
            "usage: pendulum-canbridge [--config FILE] [--set section.key=value]...\n"
            "                          [--check-config] [--help]\n"
            "\n"
            "The CANopen master of the CiA 402 drive (cyclic synchronous torque): each\n"
            "PENDULUM_FORCE becomes an RPDO and a SYNC on the CAN interface; the drive's\n"
            "state is published on PENDULUM_DRIVE.\n"
            "\n"
            "  -c, --config FILE     read settings from an INI file (daemon/canbridge/pendulum-canbridge.ini)\n"
            "  -s, --set S.K=V       override one setting (repeatable; applied after the file)\n"
            "      --check-config    validate, print the effective settings, exit 0 or 78\n"
            "  -h, --help            this text and every setting\n"
            "\n"
            "Exit status: 0 stopped by SIGTERM/SIGINT (quick stop sent), 1 start-up failure,\n"
            "64 bad command line, 78 invalid configuration (file:line and reason on stderr).\n"
            "\nSettings ([section] key: meaning, default, range):\n");
    canbridge_settings_help(f);
}

/* @return 1 when the interface exists and is up with a bound socket, else 0. */
static int open_can(struct canbridge *cb)
{
    /* What this master hears: the drive's frames, and every identifier only a master sends
     * (another node's use of them is an intrusion, bridge.h). Nothing else reaches the socket,
     * however much of it the bus carries. */
    const int node = cb->s->b.node, master = cb->s->b.master_node;
    const struct cansock_filter filters[] = {
        {CO_ID_NMT, 0}, {CO_ID_SYNC, 0}, {co_cob_id(CO_FC_EMCY, node), 0},
        {co_cob_id(CO_FC_TPDO1, node), 0}, {co_cob_id(CO_FC_RPDO1, node), 0},
        {co_cob_id(CO_FC_SDO_TX, node), 0}, {co_cob_id(CO_FC_SDO_RX, node), 0},
        {co_cob_id(CO_FC_HEARTBEAT, node), 0}, {co_cob_id(CO_FC_HEARTBEAT, master), 0},
    };
    const int nfilters = (int)(sizeof filters / sizeof filters[0]) - (master > 0 ? 0 : 1);
    char msg[160];
    const int r = cansock_open(&cb->can, cb->s->interface, filters, nfilters, 1, msg, sizeof msg);
    if (r == CANSOCK_NO_CAN) {
        if (!cb->warned_no_can)
            fprintf(stderr, "pendulum-canbridge: %s; retrying\n", msg);
        cb->warned_no_can = 1;
        return 0;
    }
    if (r == CANSOCK_FAILED)
        fprintf(stderr, "pendulum-canbridge: %s\n", msg);
    if (r != 0)
        return 0;
    if (!cansock_link_up(&cb->can)) {
        cansock_close(&cb->can);
        return 0;
    }
    cb->warned_no_can = 0;
    return 1;
}

static void link_lost(struct canbridge *cb, int64_t now)
{
    cansock_close(&cb->can);
    bridge_link(&cb->b, 0, now);
}

static void check_link(struct canbridge *cb, int64_t now)
{
    if (now < cb->next_link_check_ns)
        return;
    cb->next_link_check_ns = now + LINK_POLL_NS;
    if (cansock_fd(&cb->can) < 0) {
        if (open_can(cb))
            bridge_link(&cb->b, 1, now);
    } else if (!cansock_link_up(&cb->can)) {
        link_lost(cb, now);
    }
}

static void flush_tx(struct canbridge *cb, int64_t now)
{
    for (int i = 0; i < cb->b.ntx; i++) {
        const int r = cansock_write(&cb->can, &cb->b.tx[i]);
        if (r == 0) {
            cb->b.frames_tx++;
        } else {
            cb->b.tx_dropped++;  /* the queue is full (a bus-off controller), or no socket */
            if (r == -2)
                link_lost(cb, now);
        }
    }
    cb->b.ntx = 0;
}

static void read_can(struct canbridge *cb, int64_t now)
{
    for (int i = 0; i < RX_BURST && cansock_fd(&cb->can) >= 0; i++) {
        struct co_frame f;
        uint32_t err_class;
        uint8_t err_data[8];
        switch (cansock_read(&cb->can, &f, &err_class, err_data)) {
        case CANSOCK_NONE:
            return;
        case CANSOCK_GONE:
            link_lost(cb, now);
            return;
        case CANSOCK_BAD:
            cb->b.frames_bad++;
            break;
        case CANSOCK_ERROR:
            bridge_error_frame(&cb->b, err_class, err_data, now);
            break;
        case CANSOCK_FRAME:
            bridge_frame(&cb->b, &f, now);
            break;
        }
    }
}

static void on_force(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct canbridge *cb = user;
    pendulum_force_cmd_t m;
    (void)channel;
    if (pendulum_force_cmd_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0) {
        cb->forces_bad++;
        return;
    }
    const int64_t now = os_mono_ns();
    if (sender_check(&cb->commander, rbuf->data, rbuf->data_size, &SENDER_STAMP(m), now) !=
        SENDER_OURS) {
        /* Not even a SYNC: another source's command does not reach the CAN bus at all. The
         * count goes out with the next periodic PENDULUM_DRIVE. */
        return;
    }
    bridge_command(&cb->b, m.force, m.enable, m.sample_seq, now);
}

/* PENDULUM_OPERATOR: the operator's FAULT_RESET clears a drive HALTED for a fault of its own or
 * of its bus (bridge.h); the other commands are the daemon's. */
static void on_operator(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    struct canbridge *cb = user;
    pendulum_operator_cmd_t m;
    (void)channel;
    if (pendulum_operator_cmd_t_decode(rbuf->data, 0, (int)rbuf->data_size, &m) < 0)
        return;
    if (m.command != PENDULUM_OPERATOR_CMD_T_CMD_FAULT_RESET)
        return;
    const enum opcmd_verdict v = opcmd_check(&cb->operators, rbuf->data, rbuf->data_size,
                                             m.source_id, m.source_start, m.seq, m.utime,
                                             os_wall_us());
    if (v != OPCMD_OK)
        return;  /* counted (opcmd.h), published with the status; no line per message */
    const enum bridge_fault was = cb->b.fault;
    char why[BRIDGE_REASON_MAX];
    memcpy(why, cb->b.reason, sizeof why);
    if (bridge_reset(&cb->b, os_mono_ns()))
        fprintf(stderr, "pendulum-canbridge: fault reset by the operator (it was %s: %s): "
                "booting the drive again\n", bridge_fault_name(was), why);
}

/* "CAUSE: words" of the link's fault into @p reason, cut to what the message's second string
 * may hold (msg_layouts); empty while there is none. */
static void fault_reason(const struct bridge *b, char *reason, size_t size)
{
    if (b->fault == BRIDGE_FAULT_OK)
        reason[0] = '\0';
    else
        snprintf(reason, size, "%s%s%s", bridge_fault_name(b->fault),
                 b->reason[0] ? ": " : "", b->reason);
    const int cut = msg_layouts[MSG_DRIVE_STATUS].string_max[1];
    if (cut < (int)size)
        reason[cut] = '\0';
}

/* What the drive reports and the bridge makes of it: its state, its torque, the link's phase
 * and fault. */
static void drive_state(const struct canbridge *cb, pendulum_drive_status_t *m)
{
    const struct bridge *b = &cb->b;
    const enum cia402_state st = bridge_reported_state(b);
    m->statusword = (int16_t)b->statusword;
    m->controlword = (int16_t)b->controlword;
    m->state = (int8_t)st;
    m->state_name = (char *)cia402_state_name(st);
    m->op_mode = b->op_mode;
    m->torque_target = b->torque_target;
    m->torque_actual = b->torque_actual;
    m->force_actual = bridge_force_actual(b);
    m->error_code = (int16_t)b->error_code;
    m->heartbeat_age_us = b->last_hb_ns < 0 ? -1 : (os_mono_ns() - b->last_hb_ns) / 1000;
    m->bus_state = (int8_t)b->bus;
    m->link_fault = (int8_t)b->fault;
    m->emcy_code = (int16_t)b->emcy_code;
    m->sample_seq = b->sample_seq;
    m->phase = (int8_t)b->phase;
    m->reset_required = (int8_t)bridge_fault_latches(b->fault);
    m->last_reset = (int8_t)b->last_reset;
    m->warning = (int8_t)b->warning;
}

/* The counters: the CAN bus's, the commands' (one commander, authentication), the link's. */
static void drive_counters(const struct canbridge *cb, pendulum_drive_status_t *m)
{
    const struct bridge *b = &cb->b;
    m->frames_rx = b->frames_rx;
    m->frames_tx = b->frames_tx;
    m->frames_bad = b->frames_bad + cb->forces_bad + lcm_rx_counters(&cb->rx)->oversized;
    m->error_frames = b->error_frames;
    m->emcy_count = b->emcy_count;
    m->recoveries = b->recoveries;
    m->commander_id = cb->commander.follow.id;
    m->commands_foreign = cb->commander.follow.foreign;
    m->commands_forged = cb->commander.forged;
    m->commands_replayed = cb->commander.follow.replayed;
    m->resets = b->resets;
    m->warnings = b->warnings;
    m->intrusions = b->intrusions;
    m->sdo_reads_foreign = b->sdo_reads_foreign;
    m->tpdo_missing = b->tpdo_missing;
    m->tpdo_extra = b->tpdo_extra;
    m->mismatches = b->mismatches;
    m->readbacks = b->readbacks;
    m->restops = b->restops;
    m->operator_forged = cb->operators.forged;
    m->operator_replayed = cb->operators.replayed;
}

static void publish(struct canbridge *cb)
{
    pendulum_drive_status_t m;
    memset(&m, 0, sizeof m);
    char reason[BRIDGE_REASON_MAX + 32];
    fault_reason(&cb->b, reason, sizeof reason);
    m.fault_reason = reason;
    m.utime = os_wall_us();
    m.seq = cb->seq++;
    drive_state(cb, &m);
    drive_counters(cb, &m);
    m.source_id = cb->source_id;
    m.source_start = cb->source_start;
    uint8_t buf[800];
    int len = pendulum_drive_status_t_encode(buf, 0, sizeof buf, &m);
    if (len > 0) {
        auth_sign(&cb->s->key, buf, (size_t)len);
        lcm_publish(cb->lcm, "PENDULUM_DRIVE", buf, (unsigned)len);
    }
}

static void notify_status(struct canbridge *cb)
{
    const struct bridge *b = &cb->b;
    if (b->phase == cb->last_phase && b->fault == cb->last_fault)
        return;
    /* The journal's account of each fault and how it ended (a reset prints its own line). */
    if (b->fault != cb->last_fault && b->fault != BRIDGE_FAULT_OK && b->fault != BRIDGE_FAULT_BOOT)
        fprintf(stderr, "pendulum-canbridge: fault %s%s%s%s\n", bridge_fault_name(b->fault),
                b->reason[0] ? ": " : "", b->reason,
                b->phase == BRIDGE_HALTED
                    ? (b->c.auto_reset ? "; the drive halted (disabled, NMT stopped) until the "
                                         "automatic reset"
                                       : "; the drive halted (disabled, NMT stopped) until an "
                                         "operator FAULT_RESET")
                    : "");
    else if (b->fault == BRIDGE_FAULT_OK && cb->last_fault != BRIDGE_FAULT_OK &&
             cb->last_fault != BRIDGE_FAULT_BOOT && (int)cb->last_fault >= 0)
        fprintf(stderr, "pendulum-canbridge: the drive is enabled again after %s (%s)\n",
                bridge_fault_name(cb->last_fault),
                b->last_reset == BRIDGE_RESET_OPERATOR ? "reset by the operator"
                : b->last_reset == BRIDGE_RESET_AUTO   ? "reset automatically"
                                                       : "the link recovered by itself");
    cb->last_phase = b->phase;
    cb->last_fault = b->fault;
    char msg[128];
    snprintf(msg, sizeof msg, "STATUS=%s %s, link %s", cb->s->interface,
             bridge_phase_name(b->phase), bridge_fault_name(b->fault));
    os_notify(msg);
}

static void side_work(struct canbridge *cb, int64_t now)
{
    if (cb->b.changed || now >= cb->next_pub_ns) {
        publish(cb);
        cb->b.changed = 0;
        cb->next_pub_ns = now + (int64_t)(cb->s->publish_period * 1e9);
    }
    notify_status(cb);
    if (cb->wd_period_ns > 0 && now >= cb->next_wd_ns) {
        os_notify("WATCHDOG=1");
        cb->next_wd_ns = now + cb->wd_period_ns;
    }
}

static int64_t min64(int64_t a, int64_t b) { return a < b ? a : b; }

static void run(struct canbridge *cb)
{
    const int lcm_fd = lcm_rx_fd(&cb->rx);
    while (!stop_signal) {
        int64_t now = os_mono_ns();
        check_link(cb, now);
        int64_t next = bridge_tick(&cb->b, now);
        flush_tx(cb, now);
        side_work(cb, now);
        next = min64(next, cb->next_link_check_ns);
        next = min64(next, cb->next_pub_ns);
        if (cb->wd_period_ns > 0)
            next = min64(next, cb->next_wd_ns);

        const int can_fd = cansock_fd(&cb->can);
        struct pollfd p[2] = {{lcm_fd, POLLIN, 0}, {can_fd, POLLIN, 0}};
        int64_t wait = next - os_mono_ns();
        struct timespec ts = {0, 0};
        if (wait > 0) {
            ts.tv_sec = wait / 1000000000;
            ts.tv_nsec = wait % 1000000000;
        }
        int n = ppoll(p, can_fd >= 0 ? 2 : 1, &ts, NULL);
        if (n <= 0)
            continue;
        now = os_mono_ns();
        if (p[0].revents & POLLIN) {
            lcm_rx_drain(&cb->rx, now + DRAIN_LIMIT_NS);
            /* One cycle for the newest command of the drain. */
            bridge_command_end(&cb->b, os_mono_ns());
        }
        if (can_fd >= 0 && (p[1].revents & (POLLIN | POLLERR)))
            read_can(cb, now);
        flush_tx(cb, now);
    }
}

/* The last words on the bus: zero torque and a quick stop, so that the drive holds nothing. */
static void say_goodbye(struct canbridge *cb)
{
    if (cansock_fd(&cb->can) < 0)
        return;
    const int64_t now = os_mono_ns();
    cb->b.cmd_ns = now - (int64_t)(cb->s->b.quick_stop_after * 1e9) - 1;
    cb->b.next_cycle_ns = now;
    bridge_tick(&cb->b, now);
    flush_tx(cb, now);
}

/* The bridge's start after its settings: real-time scheduling, locked memory, LCM, its
 * identity, the CAN link. @return 0, or 1 with the reason on stderr (nothing left open). */
static int canbridge_init(struct canbridge *cb, const struct canbridge_settings *s)
{
    char msg[256] = "";
    if (s->priority > 0) {
        if (os_set_realtime(s->priority, msg, sizeof msg) != 0)
            fprintf(stderr, "pendulum-canbridge: warning: %s; normal scheduling\n", msg);
        else if (msg[0])
            fprintf(stderr, "pendulum-canbridge: warning: %s\n", msg);
    }
    if (s->lock_memory && os_lock_memory(STACK_PREFAULT, msg, sizeof msg) != 0)
        fprintf(stderr, "pendulum-canbridge: warning: %s\n", msg);
    cb->s = s;
    cansock_init(&cb->can);
    cb->last_phase = (enum bridge_phase)-1;
    cb->last_fault = (enum bridge_fault)-1;
    if (cmdr_new_id(&cb->source_id) != 0) {
        fprintf(stderr, "pendulum-canbridge: getrandom: no source id\n");
        return 1;
    }
    cb->source_start = os_wall_us();
    cb->lcm = lcm_create(s->lcm_url[0] ? s->lcm_url : NULL);
    if (!cb->lcm) {
        fprintf(stderr, "pendulum-canbridge: cannot create LCM\n");
        return 1;
    }
    const char *why = lcm_rx_open(&cb->rx, s->lcm_url);
    if (why) {
        fprintf(stderr, "pendulum-canbridge: cannot receive PENDULUM_FORCE: %s\n", why);
        lcm_destroy(cb->lcm);
        return 1;
    }
    /* Size-bounded; on_force counts what does not decode (force_cmd_t has no string). */
    lcm_rx_subscribe_unchecked(&cb->rx, "PENDULUM_FORCE", MSG_FORCE_CMD, on_force, cb);
    lcm_rx_subscribe(&cb->rx, "PENDULUM_OPERATOR", MSG_OPERATOR_CMD, on_operator, cb);
    opcmd_guard_init(&cb->operators, &s->key, s->replay_window);
    const struct sender_policy commander = {.key = &s->key, .fixed_id = s->commander_id,
                                            .quiet_s = s->bus_quiet,
                                            .window_s = s->replay_window,
                                            .self_start_us = os_wall_us(),
                                            .follow_unsigned = 1};
    sender_guard_init(&cb->commander, &commander);
    const int64_t now = os_mono_ns();
    bridge_init(&cb->b, &s->b, now);
    cb->wd_period_ns = os_watchdog_ns() / 2;
    cb->next_wd_ns = now;
    check_link(cb, now);
    return 0;
}

static void canbridge_finalise(struct canbridge *cb)
{
    say_goodbye(cb);
    cansock_close(&cb->can);
    lcm_rx_close(&cb->rx);
    lcm_destroy(cb->lcm);
}

int main(int argc, char **argv)
{
    static struct opts o;
    const int rc = opts_parse(&o, "pendulum-canbridge", argc, argv, NULL, 0);
    if (rc)
        return rc;
    if (o.help) {
        usage(stdout);
        return 0;
    }
    if (o.summary) {
        fprintf(stderr, "pendulum-canbridge: --summary: this program writes none (see --help)\n");
        return OPTS_EXIT_USAGE;
    }
    static struct canbridge_settings settings;
    static struct cfg cfg;
    struct cfg_error err;
    if (canbridge_settings_load(&settings, &cfg, o.config, o.sets, o.nsets, &err) != 0) {
        cfg_error_print(stderr, "pendulum-canbridge", &err);
        return CFG_EXIT_CONFIG;
    }
    if (o.check_only) {
        cfg_write(stdout, &cfg);
        fprintf(stderr, "pendulum-canbridge: configuration is valid\n");
        return 0;
    }
    os_handle_stop_signals(&stop_signal);
    static struct canbridge cb;
    if (canbridge_init(&cb, &settings) != 0)
        return 1;
    os_notify("READY=1");
    run(&cb);
    os_notify("STOPPING=1");
    canbridge_finalise(&cb);
    return 0;
}
