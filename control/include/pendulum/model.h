/*
 * The nonlinear cart-pole model of the PS600 (Varga and Lantos 2005, eq. 30-31) and its
 * analytic Jacobians (eq. 19).
 *
 * State x = (q1 cart position [m], q2 rod angle [rad, 0 upright, +-pi hanging], q1dot [m/s],
 * q2dot [rad/s]); input u = F, the force on the cart [N], positive to the right.
 */
#ifndef PENDULUM_MODEL_H
#define PENDULUM_MODEL_H

#ifdef __cplusplus
extern "C" {
#endif

#define MODEL_NX 4

/* Physical parameters, SI. The defaults are Table 2 of the paper. */
struct model_params {
    double m0;          /* cart mass, kg */
    double m1;          /* rod mass, kg */
    double ls;          /* pivot to the rod's centre of gravity, m */
    double theta;       /* rod inertia about its centre of gravity, kg m^2 */
    double fr;          /* cart viscous friction, kg/s (N per m/s) */
    double c;           /* rod viscous friction, kg m^2/s (N m per rad/s) */
    double fc;          /* cart Coulomb friction, N (0: none) */
    double fc_vel;      /* velocity over which the Coulomb force is smoothed (tanh), m/s */
    double g;           /* gravity, m/s^2 */
};

/** Fills @p p with the paper's PS600 values (Table 2, Coulomb friction off). */
void model_params_default(struct model_params *p);

/**
 * Checks that the parameters describe a physical plant.
 * @return NULL when valid, else a static string naming what is wrong.
 */
const char *model_params_check(const struct model_params *p);

/** model_params_check, naming the parameter that is wrong in @p key (its config key). */
const char *model_params_check_key(const struct model_params *p, const char **key);

/** Rod inertia about the pivot, theta + m1 ls^2 (the paper's J), kg m^2. */
double model_pivot_inertia(const struct model_params *p);

/** xdot = f(x, u). */
void model_f(const struct model_params *p, const double x[MODEL_NX], double u,
             double xdot[MODEL_NX]);

/**
 * Continuous-time Jacobians A = df/dx (row-major 4x4) and B = df/du (4), analytic.
 * Either output may be NULL. @p xdot, if not NULL, receives f(x, u) as well.
 */
void model_jacobians(const struct model_params *p, const double x[MODEL_NX], double u,
                     double A[MODEL_NX * MODEL_NX], double B[MODEL_NX], double xdot[MODEL_NX]);

/**
 * The Euler-discretised Jacobians of eq. 21, Ad = I + T A and Bd = T B (row-major 4x4 and 4),
 * bit for bit what model_jacobians() and that sum give, for the N stages of each period.
 */
void model_jacobians_euler(const struct model_params *p, const double x[MODEL_NX], double u,
                           double T, double Ad[MODEL_NX * MODEL_NX], double Bd[MODEL_NX]);

/**
 * model_jacobians_euler() for @p n states at once: @p x n x 4 (row-major), @p u n forces,
 * @p Ad 16 n and @p Bd 4 n doubles out; bit for bit one call of it per state, with the states'
 * arithmetic side by side (ltv_build()'s N stages). Does not allocate.
 */
void model_jacobians_euler_n(const struct model_params *p, int n, const double *x, const double *u,
                             double T, double *Ad, double *Bd);

/** One classical Runge-Kutta step of length @p h with u held constant (zero-order hold). */
void model_rk4_step(const struct model_params *p, double x[MODEL_NX], double u, double h);

/**
 * The cart force that produces the cart (pivot) acceleration @p a in state @p x, from both
 * rows of eq. 30 (friction included).
 */
double model_force_for_accel(const struct model_params *p, const double x[MODEL_NX], double a);

/** Rod energy E = 1/2 J q2dot^2 + m1 g ls (cos q2 - 1): 0 upright at rest, -2 m1 g ls hanging. */
double model_energy(const struct model_params *p, const double x[MODEL_NX]);

/** Wraps an angle to (-pi, pi]. */
double model_wrap_angle(double a);

#ifdef __cplusplus
}
#endif

#endif
