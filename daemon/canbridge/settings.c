#include "settings.h"

#include <stddef.h>
#include <stdint.h>

#include "pendulum/bus_config.h"
#include "pendulum/canopen_config.h"
#include <string.h>

#define S struct canbridge_settings

static const char *const intrusion_names[] = {"fault", "warn", NULL};

/* The bridge's rows (b.*) have no default text: bridge_config_default() fills them before
 * cfg_init(), so that each default lives in one place (bridge.c), which the unit tests use. */
static const struct cfg_key keys[] = {
    CFG_S(S, interface, "can", "interface", "vcan0", "SocketCAN interface of the drive"),
    CFG_I(S, b.node, "can", "node", NULL, 1, 127, "", "the drive's CANopen node id"),
    CFG_I(S, b.master_node, "can", "master_node", NULL, 0, 127, "",
          "the bridge's node id for its own heartbeat (0: send none)"),
    CFG_I(S, b.master_hb_ms, "can", "heartbeat_ms", NULL, 10, 10000, "ms",
          "period of the bridge's heartbeat"),

    CO_SCALE_CFG_KEYS(S, b.scale, "drive",
                      "torque limit written to 0x6072; commands beyond it are clipped"),
    CFG_I(S, b.drive_hb_ms, "drive", "heartbeat_ms", NULL, 10, 10000, "ms",
          "heartbeat period written to the drive's 0x1017"),
    CFG_D(S, b.hb_timeout, "drive", "heartbeat_timeout", NULL, 0.02, 60, "s",
          "no heartbeat from the drive for this long is a fault"),
    CFG_I(S, b.drive_watchdog_ms, "drive", "watchdog_ms", NULL, 0, 10000, "ms",
          "the drive's RPDO timeout written to 0x2003 (0: off)"),
    CFG_I(S, b.drive_consumer_ms, "drive", "consumer_ms", NULL, 0, 60000, "ms",
          "the drive watches the bridge's heartbeat with this timeout (0x1016:01; 0: not)"),

    CFG_D(S, b.period, "bridge", "period", NULL, 1e-4, 1.0, "s",
          "control period: SYNC from the bridge's own timer when commands stop"),
    CFG_D(S, b.zero_after, "bridge", "zero_after", NULL, 0, 60, "s",
          "a command older than this: zero torque"),
    CFG_D(S, b.quick_stop_after, "bridge", "quick_stop_after", NULL, 0, 60, "s",
          "a command older than this: quick stop"),
    CFG_D(S, b.sdo_timeout, "bridge", "sdo_timeout", NULL, 0.001, 10, "s",
          "an unanswered SDO is sent again after this"),
    CFG_I(S, b.sdo_retries, "bridge", "sdo_retries", NULL, 1, 100, "", "sends of one SDO"),
    CFG_D(S, b.boot_retry, "bridge", "boot_retry", NULL, 0.01, 600, "s",
          "wait after a failed boot before the next"),
    CFG_D(S, b.bus_off_hold, "bridge", "bus_off_hold", NULL, 0, 60, "s",
          "after bus-off, frames from the drive count as recovery only after this"),
    CFG_B(S, b.lockstep, "bridge", "lockstep", NULL,
          "SYNC only on commands once the first has come (the simulator steps on each SYNC)"),
    CFG_I(S, b.torque_tolerance, "bridge", "torque_tolerance", NULL, 0, 32767, "per mille",
          "torque actual outside the targets of the two SYNCs before it by more: a fault"),
    CFG_D(S, b.torque_lag, "bridge", "torque_lag", NULL, 0, 1, "s",
          "the drive's current loop follows a target within this: the torque actual may be any "
          "target sent this long before a SYNC"),
    CFG_I(S, b.tpdo_periods, "bridge", "tpdo_periods", NULL, 2, 1000, "periods",
          "a SYNC this long without its TPDO: a fault of the link (the torque cut until the "
          "drive answers again)"),
    CFG_D(S, b.readback_period, "bridge", "readback_period", NULL, 0, 3600, "s",
          "the drive's safety objects (mode, torque limit, abort reaction, heartbeat, watchdog) "
          "read back by SDO this often while running (0: only after boot)"),
    CFG_E(S, b.intrusion_warn, "bridge", "intrusion", NULL, intrusion_names,
          "another node's NMT, SYNC, RPDO or SDO write to the drive: fault (the drive halted "
          "until a reset) or warn (counted and reported)"),
    CFG_B(S, b.auto_reset, "bridge", "auto_reset", NULL,
          "a fault of the drive or of its bus is reset without the operator after "
          "bridge.boot_retry (off: only an operator FAULT_RESET clears it)"),
    CFG_D(S, publish_period, "bridge", "publish_period", "0.02", 0.001, 10, "s",
          "PENDULUM_DRIVE at least this often (and on every change)"),
    CFG_I(S, priority, "bridge", "priority", "45", 0, 99, "",
          "SCHED_FIFO priority (0: normal scheduling); below the daemon's loop"),
    CFG_B(S, lock_memory, "bridge", "lock_memory", "true", "mlockall at start"),

    BUS_CFG_LCM_URL(S),
    BUS_CFG_FOLLOW_KEYS(S),
    BUS_CFG_AUTH_KEY(S, "force commands, operator commands and PENDULUM_DRIVE"),
    BUS_CFG_REPLAY_WINDOW(S),
};

const struct cfg_key *canbridge_settings_table(size_t *n)
{
    *n = sizeof keys / sizeof keys[0];
    return keys;
}

void canbridge_settings_defaults(struct canbridge_settings *s)
{
    memset(s, 0, sizeof *s);
    bridge_config_default(&s->b);
}

int canbridge_settings_load(struct canbridge_settings *s, struct cfg *c, const char *config_path,
                            char *const *sets, int nsets, struct cfg_error *e)
{
    canbridge_settings_defaults(s);
    if (cfg_init(c, keys, sizeof keys / sizeof keys[0], s, e) != 0)
        return -1;
    if (config_path && cfg_load_file(c, config_path, e) != 0)
        return -1;
    for (int i = 0; i < nsets; i++)
        if (cfg_set(c, sets[i], e) != 0)
            return -1;
    if (!s->interface[0])
        return cfg_fail(c, "can", "interface", e, "must name an interface");
    const char *key = NULL;
    const char *why = bridge_config_check(&s->b, &key);
    if (why) {
        char sec[32];
        const char *dot = strchr(key, '.');
        size_t n = (size_t)(dot - key);
        memcpy(sec, key, n);
        sec[n] = 0;
        return cfg_fail(c, sec, dot + 1, e, "%s", why);
    }
    if (bus_cfg_commander_fail(c, s->commander, &s->commander_id, e) != 0)
        return -1;
    return bus_cfg_key_fail(c, s->key_file, &s->key, e);
}

void canbridge_settings_help(FILE *f)
{
    static struct canbridge_settings s;
    static struct cfg c;
    struct cfg_error e;
    canbridge_settings_defaults(&s);
    if (cfg_init(&c, keys, sizeof keys / sizeof keys[0], &s, &e) == 0)
        cfg_print_help(f, &c);
}
