/*
 * One control period of the paper's method, with all memory laid out at start:
 * reference lookup, the LTV model along it (N Jacobians), the closed-form gain, and
 * u = u0(t) - Khat (x - x0(t)) clipped to the force limit. The daemon adds timing, I/O and
 * the supervisor around it; the in-process closed-loop tests use it directly.
 *
 * The gain is solved every period from the reference itself (N Jacobians and one closed-form
 * solve, no table), so a reference made at run time after a fall is controlled like the first.
 * What to expect from the gains (tests/control/test_closed_loop.cc, nominal PS600): |Khat| up
 * to about 300 in balance and 600 on the swing-up (they peak and change sign where the
 * reference rod passes the horizontal), case 4 several times larger; above lambda ~ 1e-2 the
 * terminal constraint dominates and lambda changes little. With the EKF the force moves by
 * about 1 N rms per period in balance from the encoder quantisation, with the differentiator
 * by about 7 N.
 */
#ifndef PENDULUM_CONTROLLER_H
#define PENDULUM_CONTROLLER_H

#include <stddef.h>
#include <stdint.h>

#include "pendulum/model.h"
#include "pendulum/mpc.h"
#include "pendulum/reference.h"

#ifdef __cplusplus
extern "C" {
#endif

struct ctl_config {
    enum mpc_case mpc_case;        /* default 3 */
    enum mpc_solver_kind solver;   /* default structured */
    double lambda;                 /* default 0.1 */
    double T;                      /* prediction step, s, a multiple of Tc (default 0.04) */
    int N;                         /* horizon (default 30) */
    double Tc;                     /* control period, s (default 0.005) */
    double weights[MPC_NX_MAX];    /* diagonal state weights (default all 1) */
    double force_max;              /* N (default 40) */
    double friction_speed;         /* m/s: the Coulomb feedforward turns its sign over this cart
                                    * speed (tanh; default 0.003) */
    double ref_seconds_max;        /* longest swing-up reference the buffers hold, s */
    struct ref_config ref;
};

void ctl_config_default(struct ctl_config *c);

/** @return NULL when valid, else what is wrong (e.g. "T must be a multiple of Tc"). */
const char *ctl_config_check(const struct ctl_config *c);

struct ctl_output {
    double u;                      /* commanded force after the limit, N */
    double u_ff;                   /* u0(t), N */
    double u_fb;                   /* -Khat dx, N (before the limit) */
    double t_ref;                  /* time along the reference, s */
    double x_ref[MODEL_NX];        /* x0(t) */
    double dx[MPC_NX_MAX];         /* x - x0(t), angle wrapped; [4] the integrator in case 4 */
    double khat[MPC_NX_MAX];
    int n_gain;                    /* 4 or 5 */
    int on_swingup;                /* 1 while the swing-up reference lasts, 0 balancing */
    enum mpc_status status;        /* of the solve; not MPC_OK: u = 0 */
    /* Where the step's time went (CLOCK_MONOTONIC, ns): the reference at t_now, the N
     * Jacobians along it, the solve and the force after it. For the caller's breakdown only. */
    int64_t ns_reference, ns_jacobians, ns_solve;
};

struct ctl;

/** Bytes for ctl_create(), any alignment (it aligns inside); 0 if @p c is invalid. */
size_t ctl_memsize(const struct ctl_config *c);

/** Lays the controller into @p mem. @return NULL on success, else what is wrong. */
const char *ctl_create(const struct ctl_config *c, const struct model_params *p, void *mem,
                       struct ctl **out);

/**
 * A new swing-up reference from the measured state @p x, starting at time @p t_now (the same
 * clock as ctl_step's). Resets the case-4 integrator. Does not allocate (a few ms of CPU at
 * most: it simulates up to ref.t_max).
 * @return REF_OK, or why no swing-up fits the limits from @p x; then the reference is the
 *         hanging equilibrium nearest to @p x with the cart centred (never upright: balancing
 *         from below would throw the rod round), ctl_reference()->status keeps the reason, and
 *         on_swingup is 0. The supervisor may simply try again from a later state.
 */
enum ref_status ctl_start_swingup(struct ctl *k, const double x[MODEL_NX], double t_now);

/** Reference = the upright equilibrium nearest to @p x (cart centred) from @p t_now on.
 * Resets the case-4 integrator. */
void ctl_start_balance(struct ctl *k, const double x[MODEL_NX], double t_now);

/**
 * What the plant does beside the model, as estimated (est_disturbance): a bias force @p bias on
 * the cart (N, beside the drive's) and the cart's Coulomb friction level @p friction (N, >= 0),
 * for the following ctl_step calls. Both are fed forward: -bias, and +friction in the direction
 * the cart moves or is pushed (the level starts as the model's fc given to ctl_create). A
 * non-finite value is ignored.
 */
void ctl_set_disturbance(struct ctl *k, double bias, double friction);

/** The current reference (read-only), e.g. for figures. */
const struct ref_trajectory *ctl_reference(const struct ctl *k);

/*
 * Planning a swing-up off the loop. A plan is a second reference buffer that another thread
 * fills (ctl_plan_swingup, a few ms of CPU at most) while the loop goes on controlling along the
 * active one; the loop then makes it the active reference with ctl_plan_adopt, which exchanges
 * the two buffers (no copy, no allocation). Handing the plan between the threads (one atomic
 * flag, release/acquire) is the caller's. ctl_start_swingup is the same two steps in one call.
 */
struct ctl_plan {
    struct ref_trajectory ref;     /* the planned reference, in the plan's own memory */
    enum ref_status status;        /* of the last ctl_plan_swingup */
};

/** Bytes for ctl_plan_init() with this configuration; 0 if @p c is invalid. */
size_t ctl_plan_memsize(const struct ctl_config *c);

/** Points @p p into @p mem (ctl_plan_memsize bytes, any alignment). @return NULL or why not. */
const char *ctl_plan_init(const struct ctl_config *c, struct ctl_plan *p, void *mem);

/**
 * Plans a swing-up reference from @p x into @p p. Reads only @p k's configuration and model,
 * which never change after ctl_create: safe on another thread while ctl_step runs on @p k.
 * Does not allocate. @return REF_OK, or why no swing-up fits the limits from @p x (then @p p
 * must not be adopted).
 */
enum ref_status ctl_plan_swingup(const struct ctl *k, const double x[MODEL_NX],
                                 struct ctl_plan *p);

/**
 * Makes the reference planned in @p p the active one, starting at time @p t_start (the clock
 * of ctl_step), and gives @p p the buffer of the reference it replaces, for the next plan.
 * Resets the case-4 integrator. The loop's side only: not while ctl_step runs.
 */
void ctl_plan_adopt(struct ctl *k, struct ctl_plan *p, double t_start);

/**
 * One period at time @p t_now with the estimated state @p xhat. Does not allocate.
 * Fills @p out completely; u_ff is u0(t) with the disturbance's feedforward. on_swingup is 1 while t_ref < the reference's t_end; after it the
 * reference is x_end and the controller is LTI. In case 4 the integral of the cart-position
 * error is kept here (integrated over Tc after each period, not while the force is at its
 * limit) and is dx[4]. The force to feed back to est_update next period is the one actually
 * applied (after the daemon's own limits), not necessarily out->u.
 * @return the solver status; not MPC_OK: out->u = 0.
 */
enum mpc_status ctl_step(struct ctl *k, double t_now, const double xhat[MODEL_NX],
                         struct ctl_output *out);

#ifdef __cplusplus
}
#endif

#endif
