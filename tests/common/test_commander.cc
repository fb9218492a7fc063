// One commander (common/src/commander.c): source ids, which source a receiver follows, and which
// of two controllers commands. Pure: the times are given.
#include <gtest/gtest.h>

#include <cstring>

#include "pendulum/commander.h"
#include "pendulum_ctrl_status_t.h"

namespace {
constexpr int64_t MS = 1000000;  // ns
}

TEST(Commander, RolesAreTheTypesConstants)
{
    EXPECT_EQ(CMDR_ALONE, PENDULUM_CTRL_STATUS_T_COMMANDER_ALONE);
    EXPECT_EQ(CMDR_LEADS, PENDULUM_CTRL_STATUS_T_COMMANDER_LEADS);
    EXPECT_EQ(CMDR_YIELDS, PENDULUM_CTRL_STATUS_T_COMMANDER_YIELDS);
}

TEST(Commander, IdsAreRandomNonZeroAndRoundTrip)
{
    int64_t a = 0, b = 0;
    ASSERT_EQ(cmdr_new_id(&a), 0);
    ASSERT_EQ(cmdr_new_id(&b), 0);
    EXPECT_NE(a, 0);
    EXPECT_NE(a, b);
    char buf[17];
    int64_t back = 0;
    ASSERT_EQ(cmdr_parse_id(cmdr_format_id(a, buf), &back), 0) << buf;
    EXPECT_EQ(back, a);
    EXPECT_EQ(std::strlen(buf), 16u);
    EXPECT_EQ(cmdr_parse_id("0xFFFFFFFFFFFFFFFF", &back), 0);
    EXPECT_EQ(back, -1);
    EXPECT_EQ(cmdr_parse_id("1a", &back), 0);
    EXPECT_EQ(back, 0x1a);
    for (const char *bad : {"", "0", "0x", "00000000000000000", "12g4", "-1", " 1"}) {
        EXPECT_EQ(cmdr_parse_id(bad, &back), -1) << "'" << bad << "'";
    }
}

TEST(Commander, EarlierStartThenSmallerIdCommands)
{
    EXPECT_TRUE(cmdr_precedes(100, 9, 200, 1));
    EXPECT_FALSE(cmdr_precedes(200, 1, 100, 9));
    // Tie: equal starts, the smaller id as unsigned (a negative int64 is a large id).
    EXPECT_TRUE(cmdr_precedes(100, 1, 100, 2));
    EXPECT_FALSE(cmdr_precedes(100, 2, 100, 1));
    EXPECT_TRUE(cmdr_precedes(100, 5, 100, -5));
    EXPECT_FALSE(cmdr_precedes(100, 5, 100, 5));
    // A sender without an id (an older tool) never commands before one with an id.
    EXPECT_FALSE(cmdr_precedes(0, 0, 100, 7));
    EXPECT_TRUE(cmdr_precedes(100, 7, 0, 0));
}

TEST(Commander, FollowsTheFirstAfterAQuietBusAndCountsTheOthers)
{
    cmdr_follow f;
    cmdr_follow_init(&f, 0, 0.5, 0);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 0, 0), CMDR_OURS);
    EXPECT_EQ(f.id, 11);
    int64_t t = 0;
    for (int i = 1; i <= 100; i++) {
        t += 5 * MS;
        EXPECT_EQ(cmdr_follow_check(&f, 22, 2000, i, t), CMDR_FOREIGN);
        EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, i, t), CMDR_OURS);
    }
    EXPECT_EQ(f.foreign, 100);
    EXPECT_EQ(f.foreign_id, 22);
    // The same id with another start is another source (a forger or a restart).
    EXPECT_EQ(cmdr_follow_check(&f, 11, 999, 101, t), CMDR_FOREIGN);
    // The commander silent for exactly the quiet time: still followed; beyond it, the next
    // source heard is taken up.
    EXPECT_EQ(cmdr_follow_check(&f, 22, 2000, 200, t + 500 * MS), CMDR_FOREIGN);
    EXPECT_EQ(cmdr_follow_check(&f, 22, 2000, 201, t + 500 * MS + 1), CMDR_OURS);
    EXPECT_EQ(f.id, 22);
    EXPECT_EQ(f.switches, 1);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 102, t + 501 * MS), CMDR_FOREIGN);
    // Without the replay check a counter going back is still the commander's (lockstep
    // re-answers, a tool without counters).
    EXPECT_EQ(cmdr_follow_check(&f, 22, 2000, 5, t + 502 * MS), CMDR_OURS);
    EXPECT_EQ(f.replayed, 0);
}

TEST(Commander, AConfiguredCommanderIsTheOnlyOne)
{
    cmdr_follow f;
    cmdr_follow_init(&f, 33, 0.5, 0);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 0, 0), CMDR_FOREIGN);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 1, 10000 * MS), CMDR_FOREIGN);
    EXPECT_FALSE(f.have);
    EXPECT_EQ(cmdr_follow_check(&f, 33, 5000, 0, 10000 * MS), CMDR_OURS);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 2, 20000 * MS), CMDR_FOREIGN);
    // Restarted (a later start), the configured controller is followed again after quiet.
    EXPECT_EQ(cmdr_follow_check(&f, 33, 6000, 0, 30000 * MS), CMDR_OURS);
    EXPECT_EQ(f.start, 6000);
    EXPECT_EQ(f.foreign, 3);
}

TEST(Commander, ReplayCheckNeedsCountersAheadAndNoOlderSource)
{
    cmdr_follow f;
    cmdr_follow_init(&f, 0, 0.5, 1);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 10, 0), CMDR_OURS);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 10, 1 * MS), CMDR_REPLAYED);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 3, 2 * MS), CMDR_REPLAYED);
    EXPECT_EQ(cmdr_follow_check(&f, 11, 1000, 11, 3 * MS), CMDR_OURS);
    EXPECT_EQ(f.replayed, 2);
    // After a quiet bus: a source that started before the one followed is a recording.
    EXPECT_EQ(cmdr_follow_check(&f, 44, 999, 50, 1000 * MS), CMDR_REPLAYED);
    EXPECT_EQ(cmdr_follow_check(&f, 44, 1001, 0, 1001 * MS), CMDR_OURS);
    EXPECT_EQ(f.replayed, 3);
}

TEST(Commander, TheLaterOfTwoControllersYields)
{
    cmdr_rivals early, late;
    cmdr_rivals_init(&early, 7, 1000, 0.5);
    cmdr_rivals_init(&late, 3, 2000, 0.5);
    EXPECT_EQ(cmdr_rivals_role(&early, 0), CMDR_ALONE);
    // Each hears its own echo and the other's commands.
    EXPECT_EQ(cmdr_rivals_heard(&early, 7, 1000, 0), 0);
    EXPECT_EQ(cmdr_rivals_heard(&early, 3, 2000, 1 * MS), 1);
    EXPECT_EQ(cmdr_rivals_heard(&late, 3, 2000, 1 * MS), 0);
    EXPECT_EQ(cmdr_rivals_heard(&late, 7, 1000, 1 * MS), 1);
    EXPECT_EQ(cmdr_rivals_role(&early, 2 * MS), CMDR_LEADS);
    EXPECT_EQ(cmdr_rivals_role(&late, 2 * MS), CMDR_YIELDS);
    EXPECT_EQ(late.other_id, 7);
    EXPECT_EQ(early.foreign, 1);
    // The other gone for longer than the timeout: alone again.
    EXPECT_EQ(cmdr_rivals_role(&late, 501 * MS), CMDR_YIELDS);
    EXPECT_EQ(cmdr_rivals_role(&late, 502 * MS), CMDR_ALONE);

    // Same start: the smaller id commands.
    cmdr_rivals a, b;
    cmdr_rivals_init(&a, 5, 1000, 0.5);
    cmdr_rivals_init(&b, 6, 1000, 0.5);
    cmdr_rivals_heard(&a, 6, 1000, 0);
    cmdr_rivals_heard(&b, 5, 1000, 0);
    EXPECT_EQ(cmdr_rivals_role(&a, 0), CMDR_LEADS);
    EXPECT_EQ(cmdr_rivals_role(&b, 0), CMDR_YIELDS);
}

TEST(Commander, OfSeveralOthersTheFirstCommanderIsKept)
{
    cmdr_rivals r;
    cmdr_rivals_init(&r, 9, 5000, 0.5);
    cmdr_rivals_heard(&r, 1, 1000, 0);        // earlier than us
    for (int i = 1; i < 50; i++) {
        cmdr_rivals_heard(&r, 2, 9000, i * MS);  // later than us: does not hide the first
    }
    EXPECT_EQ(r.other_id, 1);
    EXPECT_EQ(cmdr_rivals_role(&r, 50 * MS), CMDR_YIELDS);
    // A sender without an id is counted but never makes us yield.
    cmdr_rivals t;
    cmdr_rivals_init(&t, 9, 5000, 0.5);
    cmdr_rivals_heard(&t, 0, 0, 0);
    EXPECT_EQ(cmdr_rivals_role(&t, 0), CMDR_LEADS);
    EXPECT_EQ(t.foreign, 1);
}
