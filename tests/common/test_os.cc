// The OS layer: clocks, absolute sleeps, the sd_notify protocol against a real socket.
#include <gtest/gtest.h>

#include <sys/mman.h>

#include <cstdlib>
#include <string>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

extern "C" {
#include "pendulum/os.h"
}

TEST(Os, SleepUntilIsAbsolute)
{
    int64_t t0 = os_mono_ns();
    int64_t deadline = t0 + 20 * 1000000LL;
    os_sleep_until(deadline);
    int64_t t1 = os_mono_ns();
    EXPECT_GE(t1, deadline);
    EXPECT_LT(t1 - deadline, 50 * 1000000LL) << "woke far too late";
    // A deadline in the past returns at once.
    int64_t t2 = os_mono_ns();
    os_sleep_until(t2 - 1000000);
    EXPECT_LT(os_mono_ns() - t2, 5 * 1000000LL);
}

TEST(Os, WallClockIsMicrosecondsSinceEpoch)
{
    int64_t us = os_wall_us();
    EXPECT_GT(us, 1700000000LL * 1000000LL);
}

TEST(Os, NotifyWithoutSystemdDoesNothing)
{
    unsetenv("NOTIFY_SOCKET");
    EXPECT_EQ(os_notify("READY=1"), 0);
}

TEST(Os, NotifyReachesTheSocket)
{
    std::string path = "/tmp/pendulum-test-notify-" + std::to_string(getpid());
    unlink(path.c_str());
    int fd = socket(AF_UNIX, SOCK_DGRAM, 0);
    ASSERT_GE(fd, 0);
    sockaddr_un sa{};
    sa.sun_family = AF_UNIX;
    snprintf(sa.sun_path, sizeof sa.sun_path, "%s", path.c_str());
    ASSERT_EQ(bind(fd, (sockaddr *)&sa, sizeof sa), 0);
    setenv("NOTIFY_SOCKET", path.c_str(), 1);
    EXPECT_EQ(os_notify("READY=1\nSTATUS=balancing"), 1);
    char buf[128] = {};
    ssize_t n = recv(fd, buf, sizeof buf - 1, 0);
    EXPECT_EQ(std::string(buf, n > 0 ? n : 0), "READY=1\nSTATUS=balancing");
    unsetenv("NOTIFY_SOCKET");
    close(fd);
    unlink(path.c_str());
}

TEST(Os, WatchdogInterval)
{
    setenv("WATCHDOG_USEC", "500000", 1);
    setenv("WATCHDOG_PID", std::to_string(getpid()).c_str(), 1);
    EXPECT_EQ(os_watchdog_ns(), 500000000LL);
    setenv("WATCHDOG_PID", "1", 1);
    EXPECT_EQ(os_watchdog_ns(), 0) << "the watchdog belongs to another process";
    unsetenv("WATCHDOG_USEC");
    unsetenv("WATCHDOG_PID");
    EXPECT_EQ(os_watchdog_ns(), 0);
}

TEST(Os, RealtimeClampsAndReports)
{
    char msg[256];
    int rc = os_set_realtime(1000, msg, sizeof msg);
    EXPECT_NE(std::string(msg).find("clamped to 99"), std::string::npos) << msg;
    if (rc == 0) {
        // Back to normal scheduling so the rest of the suite is not affected.
        sched_param sp{};
        sched_setscheduler(0, SCHED_OTHER, &sp);
    }
}

// The figure the daemon's summary reports: it must see a lock of our own come and go.
TEST(Os, LockedKbSeesAnMlock)
{
    const long before = os_locked_kb();
    ASSERT_GE(before, 0);
    static char buf[1 << 20];
    if (mlock(buf, sizeof buf) != 0) {
        GTEST_SKIP() << "mlock refused (RLIMIT_MEMLOCK)";
    }
    EXPECT_GE(os_locked_kb() - before, 1000);
    munlock(buf, sizeof buf);
    EXPECT_LE(os_locked_kb(), before + 4);
}
