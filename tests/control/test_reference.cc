// The swing-up reference: reaches the truncation set in time inside the track and force limits,
// is an exact zero-order-hold trajectory of the sampled model, and ref_at interpolates it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <vector>

#include "pendulum/reference.h"

namespace {

struct Ref {
    std::vector<unsigned char> mem;
    ref_trajectory r;
    explicit Ref(int cap) : mem(ref_memsize(cap)) { ref_init(&r, cap, mem.data()); }
};

void expect_exact_zoh(const model_params &p, const ref_trajectory &r)
{
    double worst = 0.0;
    for (int k = 0; k + 1 < r.len; k++) {
        double x[4];
        std::memcpy(x, r.x + 4 * k, sizeof x);
        model_rk4_step(&p, x, r.u[k], r.Tc);
        for (int i = 0; i < 4; i++) {
            worst = std::fmax(worst, std::fabs(x[i] - r.x[4 * (k + 1) + i]));
        }
    }
    EXPECT_LE(worst, 1e-12);
}

void expect_limits(const ref_config &c, const ref_trajectory &r)
{
    double fmax_seen = 0.0, qmax_seen = 0.0;
    for (int k = 0; k < r.len; k++) {
        fmax_seen = std::fmax(fmax_seen, std::fabs(r.u[k]));
        qmax_seen = std::fmax(qmax_seen, std::fabs(r.x[4 * k]));
    }
    EXPECT_LE(fmax_seen, c.force_max);
    EXPECT_LT(qmax_seen, c.track_half);
    EXPECT_DOUBLE_EQ(fmax_seen, r.max_abs_force);
    EXPECT_DOUBLE_EQ(qmax_seen, r.max_abs_q1);
}

void expect_truncated_upright(const ref_config &c, const ref_trajectory &r)
{
    const double *xl = r.x + 4 * (r.len - 1);
    EXPECT_LT(std::fabs(model_wrap_angle(xl[1])), c.upright_angle);
    EXPECT_LT(std::fabs(xl[3]), c.upright_rate);
    EXPECT_LT(std::fabs(xl[0]), c.upright_cart);
    EXPECT_LT(std::fabs(xl[2]), c.upright_cart);
    EXPECT_DOUBLE_EQ(r.t_end, (r.len - 1) * r.Tc);
    // x_end: the upright with q2 the multiple of 2 pi nearest the last angle.
    EXPECT_EQ(r.x_end[0], 0.0);
    EXPECT_EQ(r.x_end[2], 0.0);
    EXPECT_EQ(r.x_end[3], 0.0);
    EXPECT_NEAR(std::fmod(std::fabs(r.x_end[1]), 2.0 * M_PI), 0.0, 1e-12);
    EXPECT_LT(std::fabs(r.x_end[1] - xl[1]), M_PI);
}

// A reference from @p x0 that plans (REF_OK), ends within @p t_end_max, keeps the limits, is an
// exact zero-order-hold trajectory and ends in the truncation set.
void expect_plans(const model_params &p, const ref_config &c, const double (&x0)[4],
                  double t_end_max)
{
    Ref R(4000);
    ASSERT_EQ(ref_generate(&c, &p, x0, &R.r), REF_OK)
        << "from " << x0[0] << "," << x0[1] << "," << x0[2] << "," << x0[3] << ": "
        << ref_status_name(R.r.status);
    EXPECT_LT(R.r.t_end, t_end_max);
    expect_limits(c, R.r);
    expect_exact_zoh(p, R.r);
    expect_truncated_upright(c, R.r);
}

// The default reference from hanging at rest, on the default model.
struct HangingRef {
    model_params p;
    ref_config c;
    Ref R{4000};
    ref_status status;
    HangingRef()
    {
        model_params_default(&p);
        ref_config_default(&c);
        const double x0[4] = {0.0, M_PI, 0.0, 0.0};
        status = ref_generate(&c, &p, x0, &R.r);
    }
};

}  // namespace

TEST(Reference, SwingsUpFromHangingAtRestWithinSixSeconds)
{
    HangingRef h;
    ASSERT_EQ(h.status, REF_OK);
    const model_params &p = h.p;
    const ref_config &c = h.c;
    const Ref &R = h.R;
    EXPECT_EQ(R.r.status, REF_OK);
    EXPECT_LT(R.r.t_end, 6.0);
    EXPECT_LE(R.r.max_abs_force, 40.0);
    EXPECT_LT(R.r.max_abs_q1, 0.5);
    expect_limits(c, R.r);
    expect_exact_zoh(p, R.r);
    expect_truncated_upright(c, R.r);
    std::printf("hanging at rest: t_end %.3f s, max |F| %.2f N, max |q1| %.3f m\n", R.r.t_end,
                R.r.max_abs_force, R.r.max_abs_q1);
}

TEST(Reference, FromOtherInitialStates)
{
    model_params p;
    model_params_default(&p);
    ref_config c;
    ref_config_default(&c);
    // Hanging and swinging, fallen from upright at speed, off-centre; both directions.
    const double starts[][4] = {
        {0.0, -M_PI, 0.0, 0.0}, {0.0, 3.1, 0.0, 2.0},   {0.0, 3.1, 0.0, -4.0},
        {0.2, M_PI, 0.0, 0.0},  {-0.3, M_PI, 0.0, 0.0}, {0.0, 0.5, 0.3, 3.0},
        {0.0, -0.8, -0.5, -4.0}, {0.0, 2.5, 0.0, -6.0}, {0.0, 0.2, 0.0, 0.0},
        {0.0, 4.0 * M_PI + 0.3, 0.0, 1.0},
    };
    for (const auto &x0 : starts) {
        expect_plans(p, c, x0, 8.0);
    }
}

// Just outside the daemon's balance region, near upright and falling away: caught at once the rod
// took the cart off the track, and energy control alone brought it back to turn about 0.1 rad
// short of upright for the whole 15 s (before: "no feasible reference: timeout", SAFE once).
TEST(Reference, NearUprightFallingAwayIsTakenRoundAndCaughtAsItTurns)
{
    model_params p;
    model_params_default(&p);
    ref_config c;
    ref_config_default(&c);
    const double starts[][4] = {
        {0.0, 0.1, 0.0, 1.0}, {0.0, -0.1, 0.0, -1.0}, {0.2, 0.1, 0.3, 1.0}, {0.0, 0.12, 0.0, 0.9},
    };
    for (const auto &x0 : starts) {
        expect_plans(p, c, x0, 6.0);
    }
    // A grid of starts within 0.8 rad of upright at up to 4 rad/s, the cart at rest at the
    // centre: every one plans (before: 124 of 1089 did not).
    int failed = 0, n = 0;
    Ref R(4000);
    for (int i = -16; i <= 16; i++) {
        for (int j = -16; j <= 16; j++) {
            const double x0[4] = {0.0, 0.05 * i, 0.0, 0.25 * j};
            failed += ref_generate(&c, &p, x0, &R.r) != REF_OK;
            n++;
        }
    }
    std::printf("near upright: %d of %d starts without a reference\n", failed, n);
    EXPECT_EQ(failed, 0);
}

// A cart started off centre and moving: energy control with its soft centring took these off
// the track in every try. Now they plan within the limits: the first two only with the cart
// stopped and centred first (the stiffer centring spring alone loses the track too), the rest
// with either of the new tries.
TEST(Reference, AMovingOffCentreCartIsStoppedAndCentredFirst)
{
    model_params p;
    model_params_default(&p);
    ref_config c;
    ref_config_default(&c);
    const double starts[][4] = {
        {-0.3, -0.2, -1.0, 1.75},   // moving out at 1 m/s (stops 0.09 m on), rod near upright
        {-0.45, -0.05, 0.0, 0.0},   // at rest near the end, the rod near upright
        {-0.3, -0.8, -1.0, 2.5},    // moving out, the rod further from upright
        {-0.45, -0.8, 0.0, 2.0},    // at rest near the end, the rod falling towards it
        {0.3, -M_PI, 1.0, 4.0},     // hanging and swinging, moving out
        {0.0, -0.45, 1.0, 2.75},    // centred, fast, the rod falling the other way (stiff spring)
        {0.0, M_PI / 2.0, 0.0, 0.0} // horizontal at rest, centred (stiff spring)
    };
    for (const auto &x0 : starts) {
        expect_plans(p, c, x0, 15.0);
        Ref R(4000);
        ASSERT_EQ(ref_generate(&c, &p, x0, &R.r), REF_OK);
        std::printf("from %+.2f m, %+.2f rad, %+.1f m/s, %+.2f rad/s: t_end %.2f s, max |q1| "
                    "%.3f m, max |F| %.1f N\n", x0[0], x0[1], x0[2], x0[3], R.r.t_end,
                    R.r.max_abs_q1, R.r.max_abs_force);
    }
}

TEST(Reference, ErrorStatuses)
{
    model_params p;
    model_params_default(&p);
    ref_config c;
    ref_config_default(&c);
    const double x0[4] = {0.0, M_PI, 0.0, 0.0};
    {
        Ref R(100);  // 15 s at 5 ms does not fit
        EXPECT_EQ(ref_generate(&c, &p, x0, &R.r), REF_ERR_CAPACITY);
    }
    Ref R(4000);
    ref_config bad = c;
    bad.Tc = 0.0;
    EXPECT_EQ(ref_generate(&bad, &p, x0, &R.r), REF_ERR_ARGUMENT);
    const double nan_x[4] = {0.0, NAN, 0.0, 0.0};
    EXPECT_EQ(ref_generate(&c, &p, nan_x, &R.r), REF_ERR_ARGUMENT);
    const double off[4] = {0.6, M_PI, 0.0, 0.0};
    EXPECT_EQ(ref_generate(&c, &p, off, &R.r), REF_ERR_TRACK);
    // A track too short for the swing: the cart would leave it.
    ref_config shortc = c;
    shortc.track_half = 0.1;
    EXPECT_EQ(ref_generate(&shortc, &p, x0, &R.r), REF_ERR_TRACK);
    EXPECT_LT(R.r.max_abs_q1, 0.1 + 0.01);
    // Not enough time.
    ref_config quick = c;
    quick.t_max = 1.0;
    EXPECT_EQ(ref_generate(&quick, &p, x0, &R.r), REF_ERR_TIMEOUT);
    EXPECT_STREQ(ref_status_name(REF_ERR_TIMEOUT), "timeout");
    EXPECT_STREQ(ref_status_name(REF_OK), "ok");
}

TEST(Reference, AtGridPointsBetweenAndAfterTheEnd)
{
    HangingRef h;
    ASSERT_EQ(h.status, REF_OK);
    const Ref &R = h.R;
    const ref_trajectory &r = R.r;
    double x[4], u;
    for (int k = 0; k < r.len; k += 37) {
        ref_at(&r, k * r.Tc, x, &u);
        for (int i = 0; i < 4; i++) {
            EXPECT_NEAR(x[i], r.x[4 * k + i], 1e-9 * (1.0 + std::fabs(r.x[4 * k + i])));
        }
        EXPECT_EQ(u, r.u[k]) << "at grid point " << k;
    }
    // Between grid points: linear in x, u held from the left point.
    for (int k = 3; k + 1 < r.len; k += 53) {
        for (double f : {0.25, 0.5, 0.9}) {
            ref_at(&r, (k + f) * r.Tc, x, &u);
            for (int i = 0; i < 4; i++) {
                const double want = r.x[4 * k + i] + f * (r.x[4 * (k + 1) + i] - r.x[4 * k + i]);
                EXPECT_NEAR(x[i], want, 1e-9 * (1.0 + std::fabs(want)));
            }
            EXPECT_EQ(u, r.u[k]);
        }
    }
    // Before the start: the first sample.
    ref_at(&r, -1.0, x, &u);
    EXPECT_EQ(x[1], r.x[1]);
    EXPECT_EQ(u, r.u[0]);
    // After the end: the upright equilibrium, no force.
    ref_at(&r, r.t_end + 1e-3, x, &u);
    for (int i = 0; i < 4; i++) {
        EXPECT_EQ(x[i], r.x_end[i]);
    }
    EXPECT_EQ(u, 0.0);
    ref_at(&r, 1e6, x, &u);
    EXPECT_EQ(x[1], r.x_end[1]);
    EXPECT_EQ(u, 0.0);
}

TEST(Reference, SetUpright)
{
    double buf[5 * 4];
    ref_trajectory r;
    ref_init(&r, 4, buf);
    ref_set_upright(&r, 2.0 * M_PI + 0.2);
    EXPECT_EQ(r.len, 0);
    double x[4], u = 1.0;
    ref_at(&r, 0.0, x, &u);
    EXPECT_DOUBLE_EQ(x[1], 2.0 * M_PI);
    EXPECT_EQ(x[0], 0.0);
    EXPECT_EQ(u, 0.0);
}
