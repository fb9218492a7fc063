// The helpers the daemon and the simulator share: percentiles, the command line, the summary.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include "pendulum/opts.h"
#include "pendulum/quantile.h"
#include "pendulum/summary.h"

TEST(Quantile, HistogramGivesTheUpperEdgeOfTheBinNeverAboveTheMax)
{
    int64_t bins[100];
    qnt_hist h;
    qnt_hist_init(&h, bins, 100, 10.0);
    EXPECT_EQ(qnt_hist_quantile(&h, 0.99), 0.0);
    for (int i = 0; i < 1000; i++) {
        qnt_hist_add(&h, i * 0.1);  // 0 .. 99.9, uniform
    }
    qnt_hist_add(&h, 5000.0);       // beyond the last bin: counted there
    EXPECT_EQ(h.n, 1001);
    EXPECT_DOUBLE_EQ(h.max, 5000.0);
    EXPECT_DOUBLE_EQ(qnt_hist_quantile(&h, 0.5), 60.0);   // 501st value 50.0, bin [50, 60)
    EXPECT_DOUBLE_EQ(qnt_hist_quantile(&h, 0.99), 100.0); // 991st value 99.0, bin [90, 100)
    EXPECT_DOUBLE_EQ(qnt_hist_quantile(&h, 1.0), 1000.0); // last bin's edge, below the max
    EXPECT_NEAR(qnt_hist_mean(&h), (49950.0 + 5000.0) / 1001.0, 1e-9);

    qnt_hist_init(&h, bins, 100, 10.0);
    qnt_hist_add(&h, 3.0);
    EXPECT_DOUBLE_EQ(qnt_hist_quantile(&h, 0.99), 3.0);   // the edge 10 is clamped to the max
}

TEST(Quantile, NearestRankOfSortedValues)
{
    const double v[] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
    EXPECT_EQ(qnt_sorted(v, 10, 0.5), 5);
    EXPECT_EQ(qnt_sorted(v, 10, 0.99), 10);
    EXPECT_EQ(qnt_sorted(v, 10, 0.0), 1);
    EXPECT_EQ(qnt_sorted(v, 0, 0.5), 0);
}

namespace {

int parse(opts *o, std::initializer_list<const char *> args)
{
    static const opts_alias aliases[] = {{"lockstep", "sim.mode=lockstep"},
                                         {"duration", "sim.duration=%s"}};
    std::vector<std::string> store(args.begin(), args.end());
    std::vector<char *> argv;
    for (auto &s : store) {
        argv.push_back(&s[0]);
    }
    argv.push_back(nullptr);
    const int rc = opts_parse(o, "prog", (int)store.size(), argv.data(), aliases, 2);
    // The sets point into o->buf, so they outlive the strings parsed.
    return rc;
}

}  // namespace

TEST(Opts, SetsAndShorthandsInCommandLineOrder)
{
    static opts o;
    ASSERT_EQ(parse(&o, {"prog", "--set", "a.b=1", "--duration", "7", "--lockstep",
                         "--set=c.d=%s", "--summary", "out.json", "--config", "x.ini",
                         "--check-config"}), 0);
    ASSERT_EQ(o.nsets, 4);
    EXPECT_STREQ(o.sets[0], "a.b=1");
    EXPECT_STREQ(o.sets[1], "sim.duration=7");
    EXPECT_STREQ(o.sets[2], "sim.mode=lockstep");
    EXPECT_STREQ(o.sets[3], "c.d=%s");
    EXPECT_STREQ(o.summary, "out.json");
    EXPECT_STREQ(o.config, "x.ini");
    EXPECT_TRUE(o.check_only);
    EXPECT_FALSE(o.help);
    ASSERT_EQ(parse(&o, {"prog", "-h"}), 0);
    EXPECT_TRUE(o.help);
}

TEST(Opts, ABadCommandLineIsUsage64)
{
    static opts o;
    EXPECT_EQ(OPTS_EXIT_USAGE, 64);
    EXPECT_EQ(parse(&o, {"prog", "--frobnicate"}), 64);
    EXPECT_EQ(parse(&o, {"prog", "--duration"}), 64);
    EXPECT_EQ(parse(&o, {"prog", "stray"}), 64);
    EXPECT_EQ(parse(&o, {"prog", "--config", "a", "--config", "b"}), 64);
    EXPECT_EQ(parse(&o, {"prog", "--lockstep=yes"}), 64);
}

TEST(Summary, WritesNestedJsonAndRenamesItIntoPlace)
{
    char dir[] = "/tmp/summary-test-XXXXXX";
    ASSERT_NE(mkdtemp(dir), nullptr);
    const std::string path = std::string(dir) + "/s.json";
    summary s;
    ASSERT_EQ(summary_open(&s, path.c_str(), "prog"), 0);
    EXPECT_NE(access(path.c_str(), F_OK), 0);  // not there until it is whole
    summary_object(&s, "prog");
    summary_int(&s, "n", -3);
    summary_num(&s, "x", 0.5);
    summary_num(&s, "none", NAN);
    summary_str(&s, "why", "a \"quoted\"\nline");
    summary_object(&s, "inner");
    summary_bool(&s, "ok", 1);
    ASSERT_EQ(summary_close(&s), 0);  // closes the open objects
    std::ifstream f(path);
    std::stringstream text;
    text << f.rdbuf();
    const std::string want =
        "{\n  \"schema\": 1,\n  \"program\": \"prog\",\n  \"prog\": {\n    \"n\": -3,\n"
        "    \"x\": 0.5,\n    \"none\": null,\n    \"why\": \"a \\\"quoted\\\"\\u000aline\",\n"
        "    \"inner\": {\n      \"ok\": true\n    }\n  }\n}\n";
    EXPECT_EQ(text.str(), want);
    unlink(path.c_str());
    EXPECT_NE(summary_open(&s, "/nonexistent-dir/s.json", "prog"), 0);
    rmdir(dir);
}
