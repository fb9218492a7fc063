// pendulum-sim's key table (plant_sim/sim_config.c), every key at and just beyond its bounds:
// generated from the table, so that a new key is covered by itself.
#include "config_boundaries.hpp"

#include <unistd.h>

#include "plant.h"

TEST(SimConfig, EveryKeyAcceptsItsBoundsAndRefusesJustOutside)
{
    size_t n = 0;
    const cfg_key *keys = sim_config_keys(&n);
    ASSERT_GT(n, 40u);
    static sim_config s;
    int types[CFG_ENUM + 1] = {0};
    config_boundaries::check_table(
        keys, n, &s, [&](cfg *c, cfg_error *e) { return sim_config_init(c, &s, e); }, types);
    // Every type of key is in the table, so every branch of the generator ran.
    for (int t = 0; t <= CFG_ENUM; t++) {
        EXPECT_GT(types[t], 0) << "no key of type " << t;
    }
}
