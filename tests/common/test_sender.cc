// The one receive path of the three programs (common/src/sender.c): authenticate, then follow
// one source, under each receiver's policy. Real encoded force_cmd_t datagrams, signed with the
// real HMAC; the times are given.
#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "pendulum/sender.h"
#include "pendulum_force_cmd_t.h"

namespace {

constexpr int64_t MS = 1000000;  // ns
constexpr int64_t START_US = 1700000000000000;  // the receiver's start, us of the wall clock

const uint8_t KEY[16] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16};

struct Sent {
    std::vector<uint8_t> bytes;
    sender_stamp stamp;
};

// One force command of source @p id (started @p start), counter @p seq, sent at @p utime;
// signed under @p key when it is on.
Sent command(const auth_key &key, int64_t id, int64_t start, int64_t seq,
             int64_t utime = START_US)
{
    pendulum_force_cmd_t m;
    std::memset(&m, 0, sizeof m);
    m.utime = utime;
    m.seq = seq;
    m.source_id = id;
    m.source_start = start;
    Sent s;
    s.bytes.resize(static_cast<size_t>(pendulum_force_cmd_t_encoded_size(&m)));
    const int n = pendulum_force_cmd_t_encode(s.bytes.data(), 0, (int)s.bytes.size(), &m);
    EXPECT_EQ(n, (int)s.bytes.size());
    auth_sign(&key, s.bytes.data(), s.bytes.size());
    s.stamp = {m.utime, m.seq, m.source_id, m.source_start};
    return s;
}

sender_verdict check(sender_guard &g, const Sent &s, int64_t now_ns)
{
    return sender_check(&g, s.bytes.data(), s.bytes.size(), &s.stamp, now_ns);
}

class Sender : public ::testing::Test {
protected:
    void SetUp() override
    {
        std::memset(&off, 0, sizeof off);
        std::memset(&on, 0, sizeof on);
        auth_key_set(&on, KEY, sizeof KEY);
        std::memset(&other, 0, sizeof other);
        const uint8_t k2[16] = {9};
        auth_key_set(&other, k2, sizeof k2);
    }
    // The simulator's and the bridge's policy: one commander, with or without a key.
    sender_policy commander(const auth_key *k, int64_t fixed = 0)
    {
        return {k, fixed, 0.5, 1.0, START_US, 1, 0};
    }
    // The daemon's card: with a key one source, without one every sample.
    sender_policy card(const auth_key *k) { return {k, 0, 0.5, 1.0, START_US, 0, 1}; }
    auth_key off, on, other;
};

}  // namespace

TEST_F(Sender, WithoutAKeyOneCommanderIsFollowedAndNothingIsForged)
{
    sender_guard g;
    const sender_policy p = commander(&off);
    sender_guard_init(&g, &p);
    EXPECT_EQ(check(g, command(off, 11, 1000, 0), 0), SENDER_OURS);
    EXPECT_EQ(check(g, command(off, 22, 2000, 0), 1 * MS), SENDER_FOREIGN);
    // No counter check without a key: lockstep answers again, tools without counters.
    EXPECT_EQ(check(g, command(off, 11, 1000, 0), 2 * MS), SENDER_OURS);
    // Nor an age check: the wall clock of an unsigned message says nothing.
    EXPECT_EQ(check(g, command(off, 11, 1000, 1, START_US - 3600000000), 3 * MS), SENDER_OURS);
    // The commander quiet beyond bus.quiet: the next one heard is followed.
    EXPECT_EQ(check(g, command(off, 22, 2000, 1), 504 * MS), SENDER_OURS);
    EXPECT_EQ(g.follow.id, 22);
    EXPECT_EQ(g.follow.foreign, 1);
    EXPECT_EQ(g.follow.switches, 1);
    EXPECT_EQ(g.forged, 0);
    EXPECT_EQ(g.follow.replayed + g.follow.stale, 0);
}

TEST_F(Sender, AConfiguredCommanderIsTheOnlyOneTaken)
{
    sender_guard g;
    const sender_policy p = commander(&off, 33);
    sender_guard_init(&g, &p);
    EXPECT_EQ(check(g, command(off, 11, 1000, 0), 0), SENDER_FOREIGN);
    EXPECT_EQ(check(g, command(off, 11, 1000, 1), 1000 * MS), SENDER_FOREIGN);
    EXPECT_EQ(check(g, command(off, 33, 1000, 0), 1001 * MS), SENDER_OURS);
    EXPECT_EQ(g.follow.foreign, 2);
}

TEST_F(Sender, WithAKeyTheUnsignedTheOtherKeysAndTheAlteredAreForged)
{
    sender_guard g;
    const sender_policy p = commander(&on);
    sender_guard_init(&g, &p);
    EXPECT_EQ(check(g, command(off, 11, 1000, 0), 0), SENDER_FORGED);
    EXPECT_EQ(check(g, command(other, 11, 1000, 1), 1 * MS), SENDER_FORGED);
    Sent altered = command(on, 11, 1000, 2);
    altered.bytes[20] ^= 1;
    EXPECT_EQ(check(g, altered, 2 * MS), SENDER_FORGED);
    Sent cut = command(on, 11, 1000, 3);
    EXPECT_EQ(sender_check(&g, cut.bytes.data(), 31, &cut.stamp, 3 * MS), SENDER_FORGED);
    EXPECT_EQ(g.forged, 4);
    // A forgery is not a source: it neither takes the bus nor counts as another's.
    EXPECT_FALSE(g.follow.have);
    EXPECT_EQ(g.follow.foreign, 0);
    EXPECT_EQ(check(g, command(on, 11, 1000, 4), 4 * MS), SENDER_OURS);
}

TEST_F(Sender, WithAKeyACopyAnOlderSourceAndARecordingAreReplays)
{
    sender_guard g;
    const sender_policy p = commander(&on);
    sender_guard_init(&g, &p);
    const Sent first = command(on, 11, 1000, 5);
    EXPECT_EQ(check(g, first, 0), SENDER_OURS);
    EXPECT_EQ(check(g, first, 1 * MS), SENDER_REPLAYED);               // the same bytes
    EXPECT_EQ(check(g, command(on, 11, 1000, 4), 2 * MS), SENDER_REPLAYED);  // counter back
    EXPECT_EQ(g.follow.replayed, 2);
    // After a quiet bus: a source that started before the one followed is a recording.
    EXPECT_EQ(check(g, command(on, 44, 999, 50), 1000 * MS), SENDER_REPLAYED);
    EXPECT_EQ(g.follow.replayed, 3);
    // Sent more than the window before this receiver started: refused before anything else,
    // whoever's it is; within the window it counts.
    EXPECT_EQ(check(g, command(on, 11, 1000, 6, START_US - 1000001), 1001 * MS),
              SENDER_REPLAYED);
    EXPECT_EQ(g.follow.stale, 1);
    EXPECT_EQ(check(g, command(on, 11, 1000, 7, START_US - 999999), 1002 * MS), SENDER_OURS);
    EXPECT_EQ(g.forged, 0);
}

TEST_F(Sender, TheCardWithoutAKeyIsEverySampleOfEverySource)
{
    sender_guard g;
    const sender_policy p = card(&off);
    sender_guard_init(&g, &p);
    // A card powered up again is a new source at once: its restart is the plausibility
    // check's to judge, not the bus's.
    for (int64_t seq = 0; seq < 10; seq++) {
        EXPECT_EQ(check(g, command(off, 11, 1000, seq), seq * MS), SENDER_OURS);
        EXPECT_EQ(check(g, command(off, 22, 2000, seq), seq * MS), SENDER_OURS);
    }
    EXPECT_EQ(check(g, command(off, 11, 1000, 3), 20 * MS), SENDER_OURS);
    EXPECT_EQ(g.follow.foreign + g.follow.replayed + g.forged, 0);
}

TEST_F(Sender, TheCardWithAKeyTakesItsNewestSampleAgainButNoOlderOne)
{
    sender_guard g;
    const sender_policy p = card(&on);
    sender_guard_init(&g, &p);
    EXPECT_EQ(check(g, command(on, 11, 1000, 7), 0), SENDER_OURS);
    // Lockstep re-sends the sample it waits on (signed again, a later utime): taken again.
    EXPECT_EQ(check(g, command(on, 11, 1000, 7, START_US + 100000), 100 * MS), SENDER_AGAIN);
    EXPECT_EQ(check(g, command(on, 11, 1000, 6), 101 * MS), SENDER_REPLAYED);
    EXPECT_EQ(check(g, command(on, 22, 2000, 8), 102 * MS), SENDER_FOREIGN);
    EXPECT_EQ(check(g, command(on, 11, 1000, 8), 103 * MS), SENDER_OURS);
    // Another source's copy of the newest counter is not the newest sample again.
    EXPECT_EQ(check(g, command(on, 22, 2000, 8), 104 * MS), SENDER_FOREIGN);
    EXPECT_EQ(g.follow.replayed, 1);
    EXPECT_EQ(g.follow.foreign, 2);
}

TEST(SenderNames, EveryVerdictHasOne)
{
    for (int v = SENDER_OURS; v <= SENDER_REPLAYED; v++) {
        EXPECT_STRNE(sender_verdict_name(static_cast<sender_verdict>(v)), "unknown") << v;
    }
}
