#include "pendulum/bus_config.h"

#include "pendulum/commander.h"

int bus_cfg_commander_fail(const struct cfg *c, const char *commander, int64_t *id,
                           struct cfg_error *e)
{
    *id = 0;
    if (commander[0] && cmdr_parse_id(commander, id) != 0) {
        return cfg_fail(c, "bus", "commander", e,
                        "'%s' is not a source id (1 to 16 hex digits, not 0)", commander);
    }
    return 0;
}

int bus_cfg_key_fail(const struct cfg *c, const char *key_file, struct auth_key *k,
                     struct cfg_error *e)
{
    char msg[512];
    if (auth_key_load(k, key_file, msg, sizeof msg) != 0) {
        return cfg_fail(c, "auth", "key_file", e, "%s", msg);
    }
    return 0;
}
