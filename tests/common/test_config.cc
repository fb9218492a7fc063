// The INI configuration: defaults, files, --set, and errors that name file, line and reason.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>

extern "C" {
#include "pendulum/config.h"
}

namespace {

struct Conf {
    double period;
    int horizon;
    int lockstep;
    int solver;
    char url[64];
};

const char *const solvers[] = {"dense", "structured", NULL};

const cfg_key keys[] = {
    CFG_D(Conf, period, "loop", "period", "0.005", 0.0005, 0.1, "s", "control period"),
    CFG_I(Conf, horizon, "mpc", "horizon", "30", 1, 200, "steps", "prediction horizon"),
    CFG_B(Conf, lockstep, "loop", "lockstep", "false", "tick on samples"),
    CFG_E(Conf, solver, "mpc", "solver", "structured", solvers, "solver"),
    CFG_S(Conf, url, "lcm", "url", "udpm://239.255.76.67:7667?ttl=0", "LCM URL"),
};

std::string write_file(const std::string &text)
{
    char path[] = "/tmp/pendulum-test-config-XXXXXX";
    int fd = mkstemp(path);
    EXPECT_GE(fd, 0);
    FILE *f = fdopen(fd, "w");
    fputs(text.c_str(), f);
    fclose(f);
    return path;
}

class Config : public ::testing::Test {
protected:
    void SetUp() override { ASSERT_EQ(cfg_init(&c, keys, 5, &v, &e), 0) << e.msg; }
    cfg c;
    Conf v;
    cfg_error e;
};

TEST_F(Config, Defaults)
{
    EXPECT_EQ(v.period, 0.005);
    EXPECT_EQ(v.horizon, 30);
    EXPECT_EQ(v.lockstep, 0);
    EXPECT_EQ(v.solver, 1);
    EXPECT_STREQ(v.url, "udpm://239.255.76.67:7667?ttl=0");
}

TEST_F(Config, FileThenSet)
{
    std::string p = write_file("; comment\n[loop]\nperiod = 0.004\nlockstep = yes\n\n[mpc]\n"
                               "horizon = 25 ; inline comment\nsolver = dense\n");
    ASSERT_EQ(cfg_load_file(&c, p.c_str(), &e), 0) << e.where << ": " << e.msg;
    EXPECT_EQ(v.period, 0.004);
    EXPECT_EQ(v.lockstep, 1);
    EXPECT_EQ(v.horizon, 25);
    EXPECT_EQ(v.solver, 0);
    ASSERT_EQ(cfg_set(&c, "mpc.horizon=40", &e), 0) << e.msg;
    EXPECT_EQ(v.horizon, 40);
    // A check across keys points at the line that set the key.
    cfg_fail(&c, "loop", "period", &e, "not a divisor");
    EXPECT_EQ(std::string(e.where), p + ":3");
    cfg_fail(&c, "mpc", "horizon", &e, "too long");
    EXPECT_EQ(std::string(e.where), "--set");
    std::remove(p.c_str());
}

struct Bad {
    const char *text;
    int line;
    const char *reason;
};

TEST_F(Config, ErrorsNameFileLineAndReason)
{
    const Bad cases[] = {
        {"[loop]\nperiod = fast\n", 2, "loop.period: 'fast' is not a finite number"},
        {"[loop]\nperiod = 1\n", 2, "outside"},
        {"[loop]\n\nperiod = nan\n", 3, "not a finite number"},
        {"[mpc]\nhorizon = 3.5\n", 2, "not an integer"},
        {"[mpc]\nhorizon = 500\n", 2, "outside [1, 200]"},
        {"[mpc]\nsolver = qp\n", 2, "not one of: dense, structured"},
        {"[mpc]\nhorizonn = 3\n", 2, "mpc.horizonn: unknown key"},
        {"[mpcc]\nhorizon = 3\n", 2, "[mpcc]: unknown section"},
        {"[loop]\nlockstep = maybe\n", 2, "not a boolean"},
        {"horizon = 3\n", 1, "belong in a [section]"},
        {"[loop]\nthis line has no equals\n", 2, "not a 'key = value' line"},
    };
    for (const Bad &b : cases) {
        SetUp();
        std::string p = write_file(b.text);
        EXPECT_EQ(cfg_load_file(&c, p.c_str(), &e), -1) << b.text;
        EXPECT_EQ(std::string(e.where), p + ":" + std::to_string(b.line)) << b.text;
        EXPECT_NE(std::string(e.msg).find(b.reason), std::string::npos) << e.msg;
        std::remove(p.c_str());
    }
}

TEST_F(Config, SetErrors)
{
    EXPECT_EQ(cfg_set(&c, "horizon=3", &e), -1);
    EXPECT_NE(std::string(e.msg).find("section.key=value"), std::string::npos);
    EXPECT_EQ(cfg_set(&c, "mpc.nothing=3", &e), -1);
    EXPECT_NE(std::string(e.msg).find("unknown key"), std::string::npos);
    EXPECT_EQ(cfg_set(&c, "loop.period=-1", &e), -1);
    EXPECT_NE(std::string(e.msg).find("outside"), std::string::npos);
    EXPECT_EQ(v.period, 0.005) << "a failed --set leaves the value alone";
}

TEST_F(Config, MissingFile)
{
    EXPECT_EQ(cfg_load_file(&c, "/nonexistent/pendulum.ini", &e), -1);
    EXPECT_NE(std::string(e.msg).find("cannot open"), std::string::npos);
}

TEST_F(Config, WriteReadsBack)
{
    ASSERT_EQ(cfg_set(&c, "mpc.horizon=17", &e), 0);
    ASSERT_EQ(cfg_set(&c, "loop.period=0.0031415926535897931", &e), 0);
    ASSERT_EQ(cfg_set(&c, "lcm.url=udpm://239.1.2.3:7000", &e), 0);
    char path[] = "/tmp/pendulum-test-config-XXXXXX";
    int fd = mkstemp(path);
    FILE *f = fdopen(fd, "w");
    cfg_write(f, &c);
    fclose(f);
    Conf w;
    cfg c2;
    ASSERT_EQ(cfg_init(&c2, keys, 5, &w, &e), 0);
    ASSERT_EQ(cfg_load_file(&c2, path, &e), 0) << e.where << ": " << e.msg;
    EXPECT_EQ(w.horizon, 17);
    EXPECT_STREQ(w.url, "udpm://239.1.2.3:7000");
    EXPECT_EQ(w.period, 0.0031415926535897931) << "written values must read back exactly";
    std::remove(path);
}

}  // namespace
