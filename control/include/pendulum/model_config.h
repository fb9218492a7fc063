/*
 * The configuration rows of the model's parameters, for a struct model_params member @p m of
 * the settings struct @p T in section @p s: the daemon's [model] (the controller's model) and
 * the simulator's [plant] (the plant itself) are the same keys with the same units and ranges.
 * No default text: fill the member with model_params_default() before cfg_init(), so the
 * paper's Table 2 values live in one place (control/src/model.c).
 */
#ifndef PENDULUM_MODEL_CONFIG_H
#define PENDULUM_MODEL_CONFIG_H

#include "pendulum/config.h"
#include "pendulum/model.h"

#define MODEL_CFG_KEYS(T, m, s)                                                                  \
    CFG_D(T, m.m0, s, "m0", NULL, 0.01, 1000, "kg", "cart mass"),                                \
    CFG_D(T, m.m1, s, "m1", NULL, 0.001, 100, "kg", "rod mass"),                                 \
    CFG_D(T, m.ls, s, "ls", NULL, 0.001, 10, "m", "pivot to the rod's centre of gravity"),      \
    CFG_D(T, m.theta, s, "theta", NULL, 0, 100, "kg m^2", "rod inertia about its centre"),       \
    CFG_D(T, m.fr, s, "fr", NULL, 0, 1000, "kg/s", "cart viscous friction"),                     \
    CFG_D(T, m.c, s, "c", NULL, 0, 10, "kg m^2/s", "rod viscous friction"),                      \
    CFG_D(T, m.fc, s, "fc", NULL, 0, 100, "N", "cart Coulomb friction"),                         \
    CFG_D(T, m.fc_vel, s, "fc_vel", NULL, 1e-4, 1, "m/s",                                        \
          "velocity over which the Coulomb force is smoothed (tanh)"),                           \
    CFG_D(T, m.g, s, "g", NULL, 0.1, 100, "m/s^2", "gravity")

#endif
