/*
 * The structured MPC solver built a second time, for x86-64 CPUs with AVX2 and FMA: mpc.cpp
 * runs it where the CPU has both (mpc_kernel). Empty where the build does not ask for it.
 */
#if PENDULUM_MPC_AVX2
#define MPC_STRUCTURED_AVX2 1
#include "mpc_structured.cpp"
#endif
