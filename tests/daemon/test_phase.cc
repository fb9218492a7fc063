// The phase lock on the card's samples (daemon/src/phase.c): a card 127 ppm slow with arrival
// jitter, one late datagram, a run of late ones, a gap, and the deadline put on the card's grid.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <random>

extern "C" {
#include "phase.h"
}

namespace {

// A card sampling at 1 kHz on its own clock, which runs 127 ppm slow against this host's
// (0.99987 ms here, as measured on loopback), its samples arriving after a transit of 40 us
// plus exponential jitter of mean 15 us.
struct Card {
    static constexpr double kNominal = 1e6;             // ns, on the card's clock
    static constexpr double kHostPeriod = 999873.0;     // ns, on this host's
    static constexpr double kTransit = 40000.0;         // ns
    phase_lock p;
    std::mt19937 rng{7};
    std::exponential_distribution<double> jitter{1.0 / 15000.0};
    int64_t seq = 0;

    Card() { phase_init(&p); }
    double sent(int64_t s) const { return 5e9 + (double)s * kHostPeriod; }
    // The next sample, @p extra_ns late on the way; @return its arrival.
    int64_t next(double extra_ns = 0.0)
    {
        const int64_t at = (int64_t)(sent(seq) + kTransit + jitter(rng) + extra_ns);
        phase_sample(&p, seq, (double)seq * kNominal * 1e-9, at);
        seq++;
        return at;
    }
    void run(int n)
    {
        for (int i = 0; i < n; i++) {
            next();
        }
    }
    // The filtered arrival of the newest sample against its true transit (no jitter), ns.
    double phase_error() const { return p.at - (sent(p.seq) + kTransit); }
};

// The figures the tests hold the filter to are literal, as phase.h documents them: a test that
// read PHASE_* would follow any change of them.
TEST(Phase, LocksOnlyAfterFiftySamplesFit)
{
    Card c;
    EXPECT_FALSE(phase_locked(&c.p));
    c.run(50);
    EXPECT_FALSE(phase_locked(&c.p));   // the first sample anchors, the second gives the period
    c.run(2);
    EXPECT_TRUE(phase_locked(&c.p));
}

TEST(Phase, FollowsTheCardsPeriodOnThisHostsClock)
{
    Card c;
    // The card's own clock says 1 ms; the arrivals say 127 ppm less.
    c.run(2);
    EXPECT_NEAR(c.p.period, Card::kNominal, 1.0);
    c.run(10000);  // 10 s
    EXPECT_NEAR(c.p.period, Card::kHostPeriod, 20.0);
    // The phase sits within the jitter's mean of the true transit, not at the last arrival.
    EXPECT_NEAR(c.phase_error(), 15000.0, 8000.0);
}

TEST(Phase, OneLateDatagramMovesThePhaseByAFewMicroseconds)
{
    Card c;
    c.run(5000);
    const double before = c.p.at - c.sent(c.p.seq);
    c.next(400000.0);  // 0.4 ms late: within half a period, it is filtered in
    const double after = c.p.at - c.sent(c.p.seq);
    // A tenth of its lateness at most (1/16 of it, 25 us, and the jitter's share): a phase that
    // followed each arrival would move the deadlines by the whole 0.4 ms.
    EXPECT_LT(std::fabs(after - before), 40000.0);
    EXPECT_TRUE(phase_locked(&c.p));
    // A datagram later than half a period is no fit: the prediction goes on untouched.
    const double pred = c.p.at + c.p.period;
    c.next(2e6);
    EXPECT_DOUBLE_EQ(c.p.at, pred);
    EXPECT_EQ(c.p.misses, 1);
    EXPECT_TRUE(phase_locked(&c.p));
    c.next();
    EXPECT_EQ(c.p.misses, 0);
}

TEST(Phase, ARunOfMissesStartsAgain)
{
    Card c;
    c.run(1000);
    ASSERT_TRUE(phase_locked(&c.p));
    // The card moved by 3 ms (a new route, a restarted sender): 20 misses in a row are still
    // late datagrams, the 21st starts again.
    for (int i = 0; i < 20; i++) {
        c.next(3e6);
    }
    EXPECT_TRUE(phase_locked(&c.p));
    c.next(3e6);
    EXPECT_FALSE(phase_locked(&c.p));
    EXPECT_EQ(c.p.fits, 0);
    // It locks again on the new timing.
    for (int i = 0; i < 55; i++) {
        c.next(3e6);
    }
    EXPECT_TRUE(phase_locked(&c.p));
}

TEST(Phase, AGapLongerThanTheBoundStartsAgainAShortOneDoesNot)
{
    Card c;
    c.run(1000);
    c.seq += 49;  // samples lost on the way: a gap of 50
    c.next();
    EXPECT_TRUE(phase_locked(&c.p));
    c.seq += 100;  // a gap of 101, more than 100
    c.next();
    EXPECT_FALSE(phase_locked(&c.p));
    EXPECT_EQ(c.p.fits, 0);
}

// After k lost samples the one that arrives is one arrival's evidence, not k: its error moves
// the phase by 1/16 of it and the period by 1/1024 of it shared over the k periods it spans.
// (Taken whole, k samples of a gap would shift the period k times as far as one late sample.)
TEST(Phase, AfterLostSamplesOneArrivalCorrectsAsOne)
{
    Card c;
    c.run(1000);
    ASSERT_TRUE(phase_locked(&c.p));
    const double at = c.p.at, period = c.p.period;
    const int64_t k = 10;
    c.seq += k - 1;  // nine samples lost on the way
    const double pred = at + (double)k * period;
    const double err = 200000.0;  // ns late against the prediction: within half a period
    phase_sample(&c.p, c.seq, (double)c.seq * 1e-3, (int64_t)llround(pred + err));
    const double e = (double)llround(pred + err) - pred;  // the error as the filter sees it
    EXPECT_NEAR(c.p.at - pred, e / 16.0, 1e-3);
    EXPECT_NEAR(c.p.period - period, e / 1024.0 / 10.0, 1e-6);
    EXPECT_TRUE(phase_locked(&c.p));
}

TEST(Phase, AnOlderOrRepeatedSampleStartsAgain)
{
    Card c;
    c.run(1000);
    phase_sample(&c.p, c.seq - 1, (double)(c.seq - 1) * 1e-3, (int64_t)c.sent(c.seq));
    EXPECT_FALSE(phase_locked(&c.p));
}

TEST(Phase, GridPutsTheDeadlineTheOffsetAfterAnArrivalWithinHalfAPeriod)
{
    Card c;
    c.run(3000);
    ASSERT_TRUE(phase_locked(&c.p));
    const double P = c.p.period, off = 300000.0;
    for (int64_t next : {int64_t(7e9), int64_t(7e9) + 123456, int64_t(7e9) + 999000,
                         int64_t(8e9) + 500000}) {
        const int64_t g = phase_grid(&c.p, next, off);
        EXPECT_LE(std::llabs(g - next), (long long)(0.5 * P) + 1) << next;
        // On the grid: a whole number of periods from the filtered arrival plus the offset.
        const double k = ((double)g - (c.p.at + off)) / P;
        EXPECT_NEAR(k, std::round(k), 1e-6) << next;
    }
    // On the grid already: unchanged.
    const int64_t on = (int64_t)std::llround(c.p.at + off + 4000.0 * P);
    EXPECT_LE(std::llabs(phase_grid(&c.p, on, off) - on), 1);
}

}  // namespace
