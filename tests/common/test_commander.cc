// One commander (common/src/commander.c): source ids, which source a receiver follows, and which
// of two controllers commands. Pure: the times are given.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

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

namespace {

// Controllers listed in the order they started. The second and third started in the same
// microsecond (the smaller id commands first); the ids are in no order that agrees with the
// starts, so that neither alone decides. The first three are "the three controllers"; the
// fourth makes one that has others on both sides of it.
struct Controller {
    int64_t id, start;
};
constexpr Controller kCtl[4] = {{0x7000, 1000}, {0x3000, 2000}, {0x5000, 2000}, {0x1000, 3000}};
constexpr double kTimeout = 0.5;
constexpr int64_t kTimeoutNs = 500 * MS;

// The rules again, over indices (a smaller index commands first), from the hearing alone: a
// controller yields while one that started before it was heard within the timeout, leads while
// any other was, and is alone otherwise. It names the first commander of those it hears, kept
// while heard, replaced when another that commands before it is heard or when it went quiet;
// while yielding it names one it yields to (the last such heard).
struct Model {
    int self;
    int64_t last[4] = {-1, -1, -1, -1};  // when each was last heard, -1 never
    int named = -1;
    int last_ahead = -1;

    bool fresh(int k, int64_t now) const { return last[k] >= 0 && now - last[k] <= kTimeoutNs; }
    void heard(int k, int64_t now)
    {
        const bool stale = named < 0 || !fresh(named, now);
        last[k] = now;
        if (stale || k <= named) {
            named = k;
        }
        if (k < self) {
            last_ahead = k;
        }
        if (last_ahead >= 0 && fresh(last_ahead, now) && named > self) {
            named = last_ahead;
        }
    }
    enum cmdr_role role(int64_t now) const
    {
        bool ahead = false, any = false;
        for (int k = 0; k < 4; k++) {
            any = any || (k != self && fresh(k, now));
            ahead = ahead || (k < self && fresh(k, now));
        }
        return ahead ? CMDR_YIELDS : any ? CMDR_LEADS : CMDR_ALONE;
    }
};

std::string role(enum cmdr_role r) { return cmdr_role_name(r); }

}  // namespace

TEST(Commander, OfThreeControllersTheFirstStartedCommandsInEveryOrderOfHearing)
{
    // Heard at once, in any order: the first started leads, the two others yield to it.
    for (const auto &order : {std::vector<int>{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0},
                              {2, 0, 1}, {2, 1, 0}}) {
        cmdr_rivals r[3];
        for (int k = 0; k < 3; k++) {
            cmdr_rivals_init(&r[k], kCtl[k].id, kCtl[k].start, kTimeout);
            for (int j : order) {
                cmdr_rivals_heard(&r[k], kCtl[j].id, kCtl[j].start, 0);
            }
        }
        EXPECT_EQ(cmdr_rivals_role(&r[0], 1 * MS), CMDR_LEADS);
        EXPECT_EQ(cmdr_rivals_role(&r[1], 1 * MS), CMDR_YIELDS);
        EXPECT_EQ(cmdr_rivals_role(&r[2], 1 * MS), CMDR_YIELDS);
        EXPECT_EQ(r[0].other_id, kCtl[1].id);
        EXPECT_EQ(r[1].other_id, kCtl[0].id);
        EXPECT_EQ(r[2].other_id, kCtl[0].id);
    }
    // Every sequence of events, for each controller as "self": hear one of the others, a
    // silence just past the timeout, or one of half the timeout (some heard before it are
    // gone after two, others not); of three up to 6 events, of four up to 5. After each event
    // the role is checked (and at the timeout's edge, still heard, and just past it, the one
    // heard last gone too) and the other it names.
    int sequences = 0;
    for (int n : {3, 4}) {
        const int events = n + 1, longest = n == 3 ? 6 : 5;  // n - 1 others, two silences
        for (int self = 0; self < n; self++) {
            std::vector<int> others;
            for (int k = 0; k < n; k++) {
                if (k != self) {
                    others.push_back(k);
                }
            }
            for (int len = 1, total = events; len <= longest; len++, total *= events) {
                for (int code = 0; code < total; code++) {
                    cmdr_rivals r;
                    cmdr_rivals_init(&r, kCtl[self].id, kCtl[self].start, kTimeout);
                    Model m{self};
                    int64_t now = 0;
                    std::string seq;
                    for (int i = 0, c = code; i < len; i++, c /= events) {
                        const int ev = c % events;
                        if (ev == n - 1) {
                            now += kTimeoutNs + MS;
                            seq += "-";
                        } else if (ev == n) {
                            now += kTimeoutNs / 2;
                            seq += ".";
                        } else {
                            now += MS;
                            const int k = others[(size_t)ev];
                            ASSERT_EQ(cmdr_rivals_heard(&r, kCtl[k].id, kCtl[k].start, now), 1);
                            m.heard(k, now);
                            seq += (char)('0' + k);
                            // Its own echo in between changes nothing.
                            ASSERT_EQ(cmdr_rivals_heard(&r, kCtl[self].id, kCtl[self].start, now),
                                      0);
                            ASSERT_EQ(r.other_id, kCtl[m.named].id)
                                << "of " << n << ", self " << self << ", heard " << seq;
                        }
                        for (int64_t at : {now, now + kTimeoutNs, now + kTimeoutNs + 1}) {
                            ASSERT_EQ(role(cmdr_rivals_role(&r, at)), role(m.role(at)))
                                << "of " << n << ", self " << self << ", heard " << seq
                                << " (- a silence, . half of one), at +" << (at - now) << " ns";
                        }
                    }
                    sequences++;
                }
            }
        }
    }
    EXPECT_EQ(sequences,
              3 * (4 + 16 + 64 + 256 + 1024 + 4096) + 4 * (5 + 25 + 125 + 625 + 3125));
}

TEST(Commander, OfThreeControllersOnABusTheOneStartedFirstCommandsUntilItFallsSilent)
{
    // All three publish every 5 ms at their own phase; each hears the others' messages (each
    // one twice: a duplicate on the bus) in every order of the three for ties. Controller
    // `silent` stops at 1 s; the roles are checked every millisecond for 2 s.
    const int orders[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
    for (const auto &order : orders) {
        for (int silent = 0; silent < 3; silent++) {
            cmdr_rivals r[3];
            Model m[3] = {{0}, {1}, {2}};
            for (int k = 0; k < 3; k++) {
                cmdr_rivals_init(&r[k], kCtl[k].id, kCtl[k].start, kTimeout);
            }
            for (int64_t ms = 0; ms <= 2000; ms++) {
                const int64_t now = ms * MS;
                for (int k : order) {
                    const bool speaks = (ms + k) % 5 == 0 && !(k == silent && ms >= 1000);
                    if (!speaks) {
                        continue;
                    }
                    for (int self = 0; self < 3; self++) {
                        for (int twice = 0; twice < 2; twice++) {
                            cmdr_rivals_heard(&r[self], kCtl[k].id, kCtl[k].start, now);
                        }
                        if (self != k) {
                            m[self].heard(k, now);
                            ASSERT_EQ(r[self].other_id, kCtl[m[self].named].id)
                                << "self " << self << " at " << ms << " ms";
                        }
                    }
                }
                for (int self = 0; self < 3; self++) {
                    ASSERT_EQ(role(cmdr_rivals_role(&r[self], now)), role(m[self].role(now)))
                        << "self " << self << " at " << ms << " ms, silent from 1000 ms: "
                        << silent << ", order " << order[0] << order[1] << order[2];
                }
            }
            // Spelled out, 2 s in: of those still speaking, the first started commands;
            // every controller that started after it yields to it (the silent one too: it
            // stopped publishing, not listening).
            const int first = silent == 0 ? 1 : 0;
            for (int self = 0; self < 3; self++) {
                const enum cmdr_role want = self <= first ? CMDR_LEADS : CMDR_YIELDS;
                EXPECT_EQ(role(cmdr_rivals_role(&r[self], 2000 * MS)), role(want))
                    << "self " << self << ", silent " << silent;
                if (want == CMDR_YIELDS) {
                    EXPECT_EQ(r[self].other_id, kCtl[first].id) << "self " << self;
                }
            }
        }
    }
}

TEST(Commander, OurIdWithAnotherStartIsAnotherController)
{
    // Only the id and the start together are this controller's echo: the same id with another
    // start is a forger, an old recording or another that drew the same id, and is judged by
    // its start like any other.
    cmdr_rivals r;
    cmdr_rivals_init(&r, 7, 1000, kTimeout);
    EXPECT_EQ(cmdr_rivals_heard(&r, 7, 2000, 0), 1);
    EXPECT_EQ(cmdr_rivals_role(&r, 0), CMDR_LEADS);
    EXPECT_EQ(cmdr_rivals_heard(&r, 7, 500, 1 * MS), 1);
    EXPECT_EQ(cmdr_rivals_role(&r, 1 * MS), CMDR_YIELDS);
    EXPECT_EQ(r.other_start, 500);
    EXPECT_EQ(r.foreign, 2);
}
