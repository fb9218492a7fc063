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

namespace {

constexpr int64_t S = 1000000;                      // us of a wall clock
constexpr int64_t kEpoch = 1700000000LL * S;        // some day, us since the epoch

// What a recorder kept of one source's messages: id, start, seq, utime (us).
struct Sent {
    int64_t id, start, seq, utime;
};

std::vector<Sent> run_of(int64_t id, int64_t start_us, int64_t first_utime, int n)
{
    std::vector<Sent> v;
    for (int i = 0; i < n; i++) {
        v.push_back({id, start_us, i, first_utime + i * 5000});  // every 5 ms
    }
    return v;
}

}  // namespace

TEST(Commander, WithoutAWindowNothingIsRefusedForItsAge)
{
    // cmdr_follow_init leaves the stale check off: every caller that does not opt in judges as
    // before, whatever the utime says.
    cmdr_follow f;
    cmdr_follow_init(&f, 0, 0.5, 1);
    EXPECT_EQ(f.window_us, 0);
    EXPECT_EQ(cmdr_follow_check_sent(&f, 11, 1000, 1, 0, 0), CMDR_OURS);
    EXPECT_EQ(cmdr_follow_check_sent(&f, 11, 1000, 2, -5 * S, 1 * MS), CMDR_OURS);
    cmdr_follow_window(&f, kEpoch, 0);
    EXPECT_EQ(cmdr_follow_check_sent(&f, 11, 1000, 3, 0, 2 * MS), CMDR_OURS);
    EXPECT_EQ(f.stale, 0);
}

TEST(Commander, AMessageSentBeforeTheReceiverStartedIsStale)
{
    cmdr_follow f;
    cmdr_follow_init(&f, 0, 0.5, 0);
    cmdr_follow_window(&f, kEpoch, 1.0);
    EXPECT_EQ(f.window_us, 1 * S);
    // Older than the start minus the window by 1 us: refused, and nobody is taken up.
    EXPECT_EQ(cmdr_follow_check_sent(&f, 11, kEpoch - 60 * S, 100, kEpoch - S - 1, 0),
              CMDR_REPLAYED);
    EXPECT_EQ(f.stale, 1);
    EXPECT_EQ(f.replayed, 0);
    EXPECT_FALSE(f.have);
    // Exactly at the window's edge, and after the start: taken.
    EXPECT_EQ(cmdr_follow_check_sent(&f, 11, kEpoch - 60 * S, 101, kEpoch - S, 1 * MS), CMDR_OURS);
    EXPECT_EQ(cmdr_follow_check_sent(&f, 11, kEpoch - 60 * S, 102, kEpoch + S, 2 * MS), CMDR_OURS);
    // Of the followed source too, even with its counter ahead, and without the replay check.
    EXPECT_EQ(cmdr_follow_check_sent(&f, 11, kEpoch - 60 * S, 500, kEpoch - 2 * S, 3 * MS),
              CMDR_REPLAYED);
    EXPECT_EQ(f.stale, 2);
    EXPECT_EQ(f.last_seq, 102) << "a stale message moved the counter";
    EXPECT_EQ(f.last_ns, 2 * MS) << "a stale message kept the source heard";
}

TEST(Commander, ARecordingMadeBeforeARestartIsNotFollowedAfterIt)
{
    // The receiver ran from kEpoch and followed source 11 (started 60 s before it); someone
    // recorded 2 s of 11's signed messages. The receiver restarts 10 s later; 11 is gone.
    const int64_t sender_start = kEpoch - 60 * S;
    const std::vector<Sent> recording = run_of(11, sender_start, kEpoch + 3 * S, 400);
    const int64_t restart = kEpoch + 10 * S;

    // Without the window the first message of the recording is followed: the hole.
    cmdr_follow old;
    cmdr_follow_init(&old, 0, 0.5, 1);
    EXPECT_EQ(cmdr_follow_check_sent(&old, 11, sender_start, 0, recording[0].utime, 0),
              CMDR_OURS);

    cmdr_follow f;
    cmdr_follow_init(&f, 0, 0.5, 1);
    cmdr_follow_window(&f, restart, 1.0);
    int64_t now = 0;
    for (const Sent &m : recording) {
        now += 5 * MS;
        ASSERT_EQ(cmdr_follow_check_sent(&f, m.id, m.start, m.seq, m.utime, now), CMDR_REPLAYED)
            << "seq " << m.seq;
    }
    EXPECT_EQ(f.stale, (int64_t)recording.size());
    EXPECT_FALSE(f.have);
    // The real commander, started after the restart, is followed; the recording, played on
    // while it commands, still is not.
    EXPECT_EQ(cmdr_follow_check_sent(&f, 22, restart + 2 * S, 0, restart + 2 * S, now), CMDR_OURS);
    for (size_t i = 0; i < 10; i++) {
        now += 5 * MS;
        EXPECT_EQ(cmdr_follow_check_sent(&f, 22, restart + 2 * S, (int64_t)i + 1,
                                         restart + 2 * S + (int64_t)i * 5000, now),
                  CMDR_OURS);
        EXPECT_EQ(cmdr_follow_check_sent(&f, 11, sender_start, recording[i].seq,
                                         recording[i].utime, now),
                  CMDR_REPLAYED);
    }
    EXPECT_EQ(f.id, 22);
    EXPECT_EQ(f.stale, (int64_t)recording.size() + 10);
    EXPECT_EQ(f.foreign, 0) << "stale messages counted as foreign too";
}

TEST(Commander, ARecordingOfARestartedSenderIsRefusedByTheCounterAndTheStart)
{
    // The sender restarts (a new id and a later start); the receiver runs on. The recording of
    // the sender's first life is newer than the receiver's start, so the window lets it
    // through: the source's start, older than the one followed, refuses it.
    const int64_t receiver_start = kEpoch;
    cmdr_follow f;
    cmdr_follow_init(&f, 0, 0.5, 1);
    cmdr_follow_window(&f, receiver_start, 1.0);
    const std::vector<Sent> first = run_of(11, kEpoch + S, kEpoch + 2 * S, 100);
    int64_t now = 0;
    for (const Sent &m : first) {
        now += 5 * MS;
        ASSERT_EQ(cmdr_follow_check_sent(&f, m.id, m.start, m.seq, m.utime, now), CMDR_OURS);
    }
    now += 2000 * MS;  // the sender restarts
    EXPECT_EQ(cmdr_follow_check_sent(&f, 33, kEpoch + 5 * S, 0, kEpoch + 5 * S, now), CMDR_OURS);
    now += 2000 * MS;  // and falls silent; the recording of its first life is played
    for (const Sent &m : first) {
        now += 5 * MS;
        ASSERT_EQ(cmdr_follow_check_sent(&f, m.id, m.start, m.seq, m.utime, now), CMDR_REPLAYED);
    }
    EXPECT_EQ(f.replayed, (int64_t)first.size());
    EXPECT_EQ(f.stale, 0);
    EXPECT_EQ(f.id, 33);
}
