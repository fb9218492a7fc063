// The claimed figures and test limits of tests/claims.json, for the C++ tests: one place for
// the claimed figures (docs/figures.md) and the tests' limits, so that they cannot drift apart.
#ifndef PENDULUM_TEST_CLAIMS_HPP
#define PENDULUM_TEST_CLAIMS_HPP

#include <cjson/cJSON.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

namespace claims {

inline cJSON *figures()
{
    static cJSON *root = [] {
        std::FILE *f = std::fopen(PENDULUM_CLAIMS_FILE, "rb");
        if (!f) {
            return (cJSON *)nullptr;
        }
        std::string text;
        char buf[4096];
        size_t n;
        while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) {
            text.append(buf, n);
        }
        std::fclose(f);
        return cJSON_Parse(text.c_str());
    }();
    return root ? cJSON_GetObjectItemCaseSensitive(root, "figures") : nullptr;
}

/**
 * Asserts @p actual against the claim @p key: at most its limit, and (for a figure that is not a
 * physical bound) not below a third of what is claimed, which would make the claim stale.
 */
inline void check(const std::string &key, double actual)
{
    cJSON *all = figures();
    ASSERT_NE(all, nullptr) << "cannot read " << PENDULUM_CLAIMS_FILE;
    cJSON *c = cJSON_GetObjectItemCaseSensitive(all, key.c_str());
    ASSERT_NE(c, nullptr) << "no claim '" << key << "' in " << PENDULUM_CLAIMS_FILE;
    const double measured = cJSON_GetObjectItemCaseSensitive(c, "measured")->valuedouble;
    const double limit = cJSON_GetObjectItemCaseSensitive(c, "limit")->valuedouble;
    const bool physics = cJSON_GetObjectItemCaseSensitive(c, "physics") != nullptr;
    EXPECT_LE(actual, limit) << key << ": " << actual << " over its limit " << limit
                             << " (claimed " << measured << ")";
    if (!physics) {
        EXPECT_GE(actual, measured / 3.0)
            << key << ": " << actual << " is far better than the claimed " << measured
            << ": the claim is stale; update tests/claims.json and docs/figures.md "
               "(tools/claims --write)";
    }
}

}  // namespace claims

#endif
