// The sample plausibility check (daemon/src/plausible.c): a card's story at 1 kHz and at 200 Hz,
// the three forgeries of issue 10 one at a time, a restarted card, a long outage, late and
// repeated datagrams.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

extern "C" {
#include "plausible.h"
}

namespace {

struct Card {
    plaus_config c;
    plaus_state s;
    std::vector<int> verdicts;
    int64_t lost = 0;
    Card()
    {
        plaus_config_default(&c);
        plaus_init(&s);
    }
    plaus_verdict feed(int64_t seq, double t)
    {
        int64_t l = 0;
        const plaus_verdict v = plaus_check(&c, &s, seq, t, &l);
        lost += l;
        return v;
    }
    // n samples of a card at period p from (seq0, t0); @return how many were OK.
    int run(int64_t seq0, double t0, double p, int n)
    {
        int ok = 0;
        for (int i = 0; i < n; i++) {
            ok += feed(seq0 + i, t0 + i * p) == PLAUS_OK;
        }
        return ok;
    }
};

TEST(Plausible, ACardAtItsPeriodIsTakenWhole)
{
    for (double p : {0.001, 0.005}) {
        Card k;
        EXPECT_EQ(k.run(0, p, p, 2000), 2000) << p;
        EXPECT_EQ(k.lost, 0);
        EXPECT_DOUBLE_EQ(k.s.story.period, p);
    }
}

TEST(Plausible, LostSamplesAreCountedAndTheStoryGoesOn)
{
    Card k;
    k.run(0, 0.001, 0.001, 100);
    EXPECT_EQ(k.feed(105, 0.106), PLAUS_OK); // 5 lost on the way
    EXPECT_EQ(k.lost, 5);
    EXPECT_EQ(k.feed(106, 0.107), PLAUS_OK);
}

// Each forgery of the issue, once, in the middle of a real card's samples: nothing changes.
TEST(Plausible, OneForgedSampleChangesNothing)
{
    struct Forgery {
        int64_t seq;
        double t;
        plaus_verdict expect;
    };
    const double p = 0.001;
    const Forgery forged[] = {
        {5000 + 1000000, 5.0, PLAUS_UNCONFIRMED},         // a million ahead, card time as now
        {5000 + 1000000, 5.0 + 1000000 * p, PLAUS_UNCONFIRMED}, // ... and a card time to match
        {10, 0.011, PLAUS_UNCONFIRMED},                   // a replayed early sample
        {5000, NAN, PLAUS_BAD},                            // t_card = NaN
        {5000, INFINITY, PLAUS_BAD},
    };
    for (const Forgery &f : forged) {
        Card k;
        ASSERT_EQ(k.run(0, p, p, 5000), 5000);
        EXPECT_EQ(k.feed(f.seq, f.t), f.expect) << f.seq << " " << f.t;
        // The real card goes on: every sample taken, none counted lost, the story unmoved.
        EXPECT_EQ(k.run(5000, 5001 * p, p, 1000), 1000) << f.seq << " " << f.t;
        EXPECT_EQ(k.lost, 0);
        EXPECT_EQ(k.s.story.seq, 5999);
        EXPECT_NEAR(k.s.story.t, 6.0, 1e-9);
    }
}

// A forger who interleaves forged samples with the real ones never gets a story believed.
TEST(Plausible, InterleavedForgeriesAreNeverConfirmed)
{
    Card k;
    k.run(0, 0.001, 0.001, 100);
    for (int i = 0; i < 50; i++) {
        EXPECT_EQ(k.feed(2000000 + i, 2000.0 + i * 0.001), PLAUS_UNCONFIRMED);
        EXPECT_EQ(k.feed(100 + i, 0.101 + i * 0.001), PLAUS_OK);
    }
}

TEST(Plausible, ARestartedCardIsBelievedAfterConfirmingSamples)
{
    Card k;
    k.run(0, 0.001, 0.001, 20000);
    // Powered up again: seq and card time from near zero; the first two are held.
    EXPECT_EQ(k.feed(0, 0.001), PLAUS_UNCONFIRMED);
    EXPECT_EQ(k.feed(1, 0.002), PLAUS_UNCONFIRMED);
    EXPECT_EQ(k.feed(2, 0.003), PLAUS_RESTART);
    EXPECT_EQ(k.feed(3, 0.004), PLAUS_OK);
    EXPECT_EQ(k.s.story.seq, 3);
}

TEST(Plausible, ALongOutageIsAJumpBelievedAfterConfirmation)
{
    Card k;
    k.run(0, 0.001, 0.001, 1000);
    const int64_t s0 = 1000 + 2000; // 2 s of samples lost
    EXPECT_EQ(k.feed(s0, (s0 + 1) * 0.001), PLAUS_UNCONFIRMED);
    EXPECT_EQ(k.feed(s0 + 1, (s0 + 2) * 0.001), PLAUS_UNCONFIRMED);
    EXPECT_EQ(k.feed(s0 + 2, (s0 + 3) * 0.001), PLAUS_JUMP);
    EXPECT_EQ(k.feed(s0 + 3, (s0 + 4) * 0.001), PLAUS_OK);
}

TEST(Plausible, LateAndRepeatedDatagrams)
{
    Card k;
    k.run(0, 0.005, 0.005, 100);
    EXPECT_EQ(k.feed(99, 0.5), PLAUS_REPEAT);   // lockstep's re-send
    EXPECT_EQ(k.feed(97, 0.49), PLAUS_LATE);    // overtaken on the way
    EXPECT_EQ(k.feed(100, 0.505), PLAUS_OK);
}

TEST(Plausible, CardTimeOutOfStepWithTheSequenceIsHeld)
{
    Card k;
    k.run(0, 0.001, 0.001, 100);
    EXPECT_EQ(k.feed(100, 0.2), PLAUS_UNCONFIRMED);   // a card time 100 periods ahead of seq
    EXPECT_EQ(k.feed(100, 0.1005), PLAUS_UNCONFIRMED); // half a period off
    EXPECT_EQ(k.feed(100, 0.101), PLAUS_OK);
}

TEST(Plausible, VerdictNames)
{
    for (int v = 0; v < PLAUS_VERDICT_COUNT; v++) {
        EXPECT_STRNE(plaus_verdict_name((plaus_verdict)v), "?");
    }
    EXPECT_STREQ(plaus_verdict_name(PLAUS_VERDICT_COUNT), "?");
}

}  // namespace
