/*
 * The structured MPC solver built a third time, for x86-64 CPUs with AVX-512 F and VL: mpc.cpp
 * runs it where the CPU has them (mpc_kernel). Its vectors stay 256 bits wide; what AVX-512
 * adds is 32 vector registers, which hold the columns of the backward pass without spilling
 * them to the stack. Empty where the build does not ask for it.
 */
#if PENDULUM_MPC_AVX2
#define MPC_STRUCTURED_AVX512 1
#include "mpc_structured.cpp"
#endif
