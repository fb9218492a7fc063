// The INI configuration: defaults, files, --set, and errors that name file, line and reason.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>

#include <sys/stat.h>
#include <unistd.h>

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

// libinih's 200-character line limit split a long line in two, and the tail of a long
// comment set a key ("; ccc...c horizon = 7"). Lines of any length are one line now.
TEST_F(Config, LongLinesAreOneLine)
{
    for (int n : {150, 190, 196, 197, 198, 200, 255, 256, 5000, 100000}) {
        SetUp();
        std::string p = write_file("[mpc]\n; " + std::string(n, 'c') + " horizon = 7\n" +
                                   "horizon = 9 ; " + std::string(n, 'd') + " horizon = 8\n");
        ASSERT_EQ(cfg_load_file(&c, p.c_str(), &e), 0) << n << ": " << e.where << ": " << e.msg;
        EXPECT_EQ(v.horizon, 9) << n;
        std::remove(p.c_str());
    }
    // A long value is read whole, and one longer than its buffer is an error, not a cut.
    std::string url(63, 'u');
    std::string p = write_file("[lcm]\nurl = " + url + "\n");
    ASSERT_EQ(cfg_load_file(&c, p.c_str(), &e), 0) << e.msg;
    EXPECT_EQ(std::string(v.url), url);
    std::remove(p.c_str());
    p = write_file("[lcm]\nurl = " + url + "u\n");
    EXPECT_EQ(cfg_load_file(&c, p.c_str(), &e), -1);
    EXPECT_EQ(std::string(e.where), p + ":2");
    EXPECT_NE(std::string(e.msg).find("longer than 63"), std::string::npos) << e.msg;
    std::remove(p.c_str());
}

TEST_F(Config, QuotedValues)
{
    const struct {
        const char *line;
        const char *value;
    } ok[] = {
        {"url = \"a ; b # c\"", "a ; b # c"},
        {"url = \"  spaces  \"   ; comment", "  spaces  "},
        {"url = \"q\\\"b\\\\\"", "q\"b\\"},
        {"url = \"\\n\\t\\r\\x01\\x7f\"", "\n\t\r\x01\x7f"},
        {"url = \"\"", ""},
        {"url = a;b", "a;b"},
        {"url = a ;b", "a"},
        {"url = a#b # c", "a#b"},
    };
    for (const auto &t : ok) {
        SetUp();
        std::string p = write_file(std::string("[lcm]\n") + t.line + "\n");
        ASSERT_EQ(cfg_load_file(&c, p.c_str(), &e), 0) << t.line << ": " << e.msg;
        EXPECT_STREQ(v.url, t.value) << t.line;
        std::remove(p.c_str());
    }
    const char *bad[] = {"url = \"open", "url = \"a\" b", "url = \"\\q\"", "url = \"\\x0\"",
                         "url = \"\\x00\""};
    for (const char *line : bad) {
        SetUp();
        std::string p = write_file(std::string("[lcm]\n") + line + "\n");
        EXPECT_EQ(cfg_load_file(&c, p.c_str(), &e), -1) << line;
        EXPECT_EQ(std::string(e.where), p + ":2") << line;
        EXPECT_NE(std::string(e.msg).find("lcm.url: "), std::string::npos) << e.msg;
        std::remove(p.c_str());
    }
}

std::string written(const cfg &c)
{
    char *buf = nullptr;
    size_t len = 0;
    FILE *f = open_memstream(&buf, &len);
    cfg_write(f, &c);
    fclose(f);
    std::string s(buf, len);
    free(buf);
    return s;
}

// What cfg_write prints reads back to the same settings: values with every byte a string can
// hold, origins from paths with newlines and brackets. Printed again from the same path, the
// text is byte-equal.
TEST_F(Config, WrittenConfigurationReloadsToTheSameSettings)
{
    std::string every;
    for (int ch = 1; ch < 256 && every.size() < 62; ch += 4) {
        every += (char)ch;
    }
    const std::string values[] = {every, " lead", "trail ", "\"quoted\"", "a ; b", "#x", "\\",
                                  "udpm://239.1.2.3:7000?ttl=0&recv_buf_size=1", ""};
    char dir[] = "/tmp/pendulum-test-config-dir-XXXXXX";
    ASSERT_NE(mkdtemp(dir), nullptr);
    const std::string path = std::string(dir) + "/odd [name];\n\"x\".ini";
    for (const std::string &value : values) {
        SetUp();
        std::strcpy(v.url, value.c_str());
        ASSERT_EQ(cfg_set(&c, "mpc.horizon=17", &e), 0);
        ASSERT_EQ(cfg_set(&c, "loop.period=0.0031415926535897931", &e), 0);
        const std::string first = written(c);
        FILE *f = fopen(path.c_str(), "w");
        ASSERT_NE(f, nullptr);
        fputs(first.c_str(), f);
        fclose(f);
        Conf w;
        cfg c2;
        ASSERT_EQ(cfg_init(&c2, keys, 5, &w, &e), 0);
        ASSERT_EQ(cfg_load_file(&c2, path.c_str(), &e), 0) << e.where << ": " << e.msg;
        EXPECT_EQ(std::string(w.url), value);
        EXPECT_EQ(w.horizon, 17);
        EXPECT_EQ(w.period, 0.0031415926535897931);
        const std::string second = written(c2);
        // Every line is still one line: the path's newline is escaped in the origin comment.
        EXPECT_EQ(std::count(first.begin(), first.end(), '\n'),
                  std::count(second.begin(), second.end(), '\n'));
        f = fopen(path.c_str(), "w");
        fputs(second.c_str(), f);
        fclose(f);
        Conf x;
        cfg c3;
        ASSERT_EQ(cfg_init(&c3, keys, 5, &x, &e), 0);
        ASSERT_EQ(cfg_load_file(&c3, path.c_str(), &e), 0) << e.where << ": " << e.msg;
        EXPECT_EQ(written(c3), second) << "print, reload, print again: byte-equal";
    }
    std::remove(path.c_str());
    rmdir(dir);
}

TEST_F(Config, OnlyRegularFiles)
{
    char dir[] = "/tmp/pendulum-test-config-dir-XXXXXX";
    ASSERT_NE(mkdtemp(dir), nullptr);
    EXPECT_EQ(cfg_load_file(&c, dir, &e), -1);
    EXPECT_STREQ(e.where, dir);
    EXPECT_NE(std::string(e.msg).find("directory"), std::string::npos) << e.msg;
    // A FIFO without a writer: refused at once instead of waiting in open().
    const std::string fifo = std::string(dir) + "/fifo";
    ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
    EXPECT_EQ(cfg_load_file(&c, fifo.c_str(), &e), -1);
    EXPECT_NE(std::string(e.msg).find("not a regular file"), std::string::npos) << e.msg;
    EXPECT_EQ(cfg_load_file(&c, "/dev/zero", &e), -1);
    EXPECT_NE(std::string(e.msg).find("not a regular file"), std::string::npos) << e.msg;
    std::remove(fifo.c_str());
    rmdir(dir);
    // Larger than CFG_FILE_MAX: refused, not read.
    std::string p = write_file("[mpc]\n; " + std::string(CFG_FILE_MAX, 'c') + "\n");
    EXPECT_EQ(cfg_load_file(&c, p.c_str(), &e), -1);
    EXPECT_NE(std::string(e.msg).find("larger than"), std::string::npos) << e.msg;
    std::remove(p.c_str());
    // A NUL byte is binary, not a shorter line.
    p = write_file(std::string("[mpc]\nhorizon = 7") + '\0' + "0\n");
    {
        FILE *f = fopen(p.c_str(), "w");
        const char text[] = "[mpc]\nhorizon = 7\0" "0\n";
        fwrite(text, 1, sizeof text - 1, f);
        fclose(f);
    }
    EXPECT_EQ(cfg_load_file(&c, p.c_str(), &e), -1);
    EXPECT_EQ(std::string(e.where), p + ":2");
    EXPECT_NE(std::string(e.msg).find("NUL"), std::string::npos) << e.msg;
    std::remove(p.c_str());
}

TEST_F(Config, IsSet)
{
    EXPECT_EQ(cfg_is_set(&c, "mpc", "horizon"), 0);
    ASSERT_EQ(cfg_set(&c, "mpc.horizon=17", &e), 0);
    EXPECT_EQ(cfg_is_set(&c, "mpc", "horizon"), 1);
    EXPECT_EQ(cfg_is_set(&c, "mpc", "nothing"), 0);
}

TEST(LcmUrl, OnlyWhatLiblcmOpens)
{
    const char *ok[] = {"", "udpm://", "udpm://239.255.76.67:7667",
                        "udpm://239.255.76.67:7667?ttl=0", "udpm://224.0.0.1:1?ttl=255",
                        "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=2097152",
                        "udpm://239.255.76.67:7667?ttl=1,recv_buf_size=8388608", "memq://",
                        "file:///tmp/run.lcmlog", "file:///tmp/run.lcmlog?mode=w", "tcpq://",
                        "tcpq://localhost:7700", "mpudpm://239.255.76.67:7667?nports=4"};
    for (const char *u : ok) {
        EXPECT_EQ(cfg_lcm_url_check(u), nullptr) << u << ": " << cfg_lcm_url_check(u);
    }
    const char *bad[] = {"bogus://x", "udpm", "udp://239.1.1.1:7667", "UDPM://239.1.1.1:1",
                         "udpm://10.0.0.1:7667", "udpm://240.0.0.1:7667", "udpm://239.1.1:7667",
                         "udpm://239.1.1.1.1:7667", "udpm://239.1.1.256:7667",
                         "udpm://239.1.1.1:0", "udpm://239.1.1.1:65536", "udpm://239.1.1.1:x",
                         "udpm://239.1.1.1:7667?ttl=256", "udpm://239.1.1.1:7667?ttl=-1",
                         "udpm://239.1.1.1:7667?tll=0", "udpm://239.1.1.1:7667?ttl",
                         "udpm://239.1.1.1:7667?recv_buf_size=0", "memq://x", "memq://?x=1",
                         "file://", "file:///tmp/x?mode=x", "file:///tmp/x?foo=1",
                         "udpm://239.1.1.1:7667?nports=2"};
    for (const char *u : bad) {
        EXPECT_NE(cfg_lcm_url_check(u), nullptr) << u;
    }
}

}  // namespace
