// pendulumd's key table (daemon/src/settings.c), every key at and just beyond its bounds:
// generated from the table, so that a new key is covered by itself.
#include "config_boundaries.hpp"

#include <unistd.h>

extern "C" {
#include "settings.h"
}

TEST(DaemonConfig, EveryKeyAcceptsItsBoundsAndRefusesJustOutside)
{
    size_t n = 0;
    const cfg_key *keys = settings_table(&n);
    ASSERT_GT(n, 40u);
    static daemon_settings s;
    int types[CFG_ENUM + 1] = {0};
    config_boundaries::check_table(
        keys, n, &s,
        [&](cfg *c, cfg_error *e) {
            settings_defaults(&s);
            return cfg_init(c, keys, n, &s, e);
        },
        types);
    // Every type of key is in the table, so every branch of the generator ran.
    for (int t = 0; t <= CFG_ENUM; t++) {
        EXPECT_GT(types[t], 0) << "no key of type " << t;
    }
}

// The whole start (settings_load, cross-key checks included) takes the defaults and the example.
TEST(DaemonConfig, DefaultsPassTheStartChecks)
{
    static daemon_settings s;
    cfg c;
    cfg_error e;
    EXPECT_EQ(settings_load(&s, &c, nullptr, nullptr, 0, &e), 0) << e.where << ": " << e.msg;
}
