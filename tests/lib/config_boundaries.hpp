// Boundary tests generated from a configuration table (common/include/pendulum/config.h): for
// every key, the value at each end of its range is accepted and read back exactly, and the
// value just outside is refused as out of range, through --set and through a file line alike.
// A key added to a table is covered without a line of test code.
#pragma once

#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

extern "C" {
#include "pendulum/config.h"
}

namespace config_boundaries {

struct Case {
    std::string text;   // the value as written
    bool ok;            // accepted?
    const char *why;    // what the refusal must say
};

inline std::string g17(double v)
{
    char b[64];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
}

// The nearest double beyond @p v, kept normal (strtod flags subnormals as out of range).
inline double beyond(double v, double dir)
{
    double x = std::nextafter(v, dir * INFINITY);
    if (std::fabs(x) < DBL_MIN) {
        x = std::copysign(DBL_MIN, dir);
    }
    return x;
}

inline std::vector<Case> cases(const cfg_key &k)
{
    std::vector<Case> c;
    switch (k.type) {
    case CFG_DOUBLE:
        c = {{g17(k.min), true, ""},
             {g17(k.max), true, ""},
             {g17(beyond(k.min, -1)), false, "outside"},
             {g17(beyond(k.max, +1)), false, "outside"}};
        break;
    case CFG_INT:
        c = {{g17(k.min), true, ""},
             {g17(k.max), true, ""},
             {g17(k.min - 1), false, "outside"},
             {g17(k.max + 1), false, "outside"}};
        break;
    case CFG_BOOL:
        c = {{"false", true, ""}, {"true", true, ""}, {"-1", false, "not a boolean"},
             {"2", false, "not a boolean"}};
        break;
    case CFG_ENUM: {
        int last = 0;
        while (k.names[last + 1]) {
            last++;
        }
        c = {{k.names[0], true, ""},
             {k.names[last], true, ""},
             {std::string(k.names[last]) + "x", false, "not one of"},
             {"", false, "not one of"}};
        break;
    }
    case CFG_STRING:
        c = {{"", true, ""},
             {std::string(k.size - 1, 's'), true, ""},
             {std::string(k.size, 's'), false, "longer than"}};
        break;
    }
    return c;
}

// The value in the key's slot is exactly what @p text says.
inline void expect_slot(const cfg_key &k, const void *target, const std::string &text)
{
    const char *slot = static_cast<const char *>(target) + k.offset;
    int iv;
    double dv;
    switch (k.type) {
    case CFG_DOUBLE:
        std::memcpy(&dv, slot, sizeof dv);
        EXPECT_EQ(dv, std::strtod(text.c_str(), nullptr)) << k.section << "." << k.key;
        break;
    case CFG_INT:
        std::memcpy(&iv, slot, sizeof iv);
        EXPECT_EQ(iv, (int)std::strtod(text.c_str(), nullptr)) << k.section << "." << k.key;
        break;
    case CFG_BOOL:
        std::memcpy(&iv, slot, sizeof iv);
        EXPECT_EQ(iv, text == "true") << k.section << "." << k.key;
        break;
    case CFG_ENUM:
        std::memcpy(&iv, slot, sizeof iv);
        EXPECT_STREQ(k.names[iv], text.c_str()) << k.section << "." << k.key;
        break;
    case CFG_STRING:
        EXPECT_EQ(std::string(slot), text) << k.section << "." << k.key;
        break;
    }
}

// @p fresh resets the target to what the program starts from and binds @p c to the table.
template <typename Fresh>
void check_table(const cfg_key *keys, size_t n, void *target, Fresh fresh, int *types_seen)
{
    char path[] = "/tmp/pendulum-test-boundary-XXXXXX";
    const int fd = mkstemp(path);
    ASSERT_GE(fd, 0);
    close(fd);
    for (size_t i = 0; i < n; i++) {
        const cfg_key &k = keys[i];
        types_seen[k.type]++;
        const std::string name = std::string(k.section) + "." + k.key;
        for (const Case &t : cases(k)) {
            for (int via_file = 0; via_file < 2; via_file++) {
                cfg c;
                cfg_error e;
                ASSERT_EQ(fresh(&c, &e), 0) << e.msg;
                int rc;
                if (via_file) {
                    FILE *f = std::fopen(path, "w");
                    // Quoted, so that a string of blanks or an empty one is the value itself.
                    std::fprintf(f, "[%s]\n%s = \"%s\"\n", k.section, k.key, t.text.c_str());
                    std::fclose(f);
                    rc = cfg_load_file(&c, path, &e);
                } else {
                    rc = cfg_set(&c, (name + "=" + t.text).c_str(), &e);
                }
                const char *how = via_file ? " (file)" : " (--set)";
                if (t.ok) {
                    EXPECT_EQ(rc, 0) << name << " = '" << t.text << "'" << how << ": " << e.msg;
                    expect_slot(k, target, t.text);
                } else {
                    EXPECT_EQ(rc, -1) << name << " = '" << t.text << "' accepted" << how;
                    EXPECT_NE(std::string(e.msg).find(name + ": "), std::string::npos) << e.msg;
                    EXPECT_NE(std::string(e.msg).find(t.why), std::string::npos)
                        << name << " = '" << t.text << "'" << how << ": " << e.msg;
                }
            }
        }
    }
    std::remove(path);
}

}  // namespace config_boundaries
