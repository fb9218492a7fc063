# The library the processes share: model, swing-up reference, LTV linearisation, MPC solvers
# (a C++17 shim over Eigen with a C API), state estimation, the per-period controller.
# Sources are globbed so that each module can be added without touching this file.
file(GLOB PENDULUM_CONTROL_SOURCES CONFIGURE_DEPENDS src/*.c src/*.cpp)
add_library(pendulum_control STATIC ${PENDULUM_CONTROL_SOURCES})
target_include_directories(pendulum_control PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# Above common: the Q8 conventions (the estimator's measurement noise) and the configuration
# rows of the model's parameters (model_config.h).
target_link_libraries(pendulum_control PUBLIC pendulum_common m PRIVATE Eigen3::Eigen)
set_target_properties(pendulum_control PROPERTIES POSITION_INDEPENDENT_CODE ON)
# The shim stays free of exceptions and RTTI so that it behaves like the C around it.
target_compile_options(pendulum_control PRIVATE $<$<COMPILE_LANGUAGE:CXX>:-fno-exceptions -fno-rtti>)
# Linking C++ into the C executables needs libstdc++.
set_target_properties(pendulum_control PROPERTIES LINKER_LANGUAGE CXX)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cli/CMakeLists.txt)
  add_subdirectory(cli)
endif()

# The structured solver built a second time for AVX2 and FMA (src/mpc_structured_avx2.cpp) and
# a third for AVX-512 F and VL (src/mpc_structured_avx512.cpp, 256-bit vectors, 32 registers);
# mpc_create() runs the best the CPU has, so the binaries still run on any x86-64.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64)$" AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_definitions(pendulum_control PRIVATE PENDULUM_MPC_AVX2=1)
  set_source_files_properties(src/mpc_structured_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  set_source_files_properties(src/mpc_structured_avx512.cpp PROPERTIES COMPILE_OPTIONS
                              "-mavx2;-mfma;-mavx512f;-mavx512vl;-mprefer-vector-width=256")
endif()

# The structured solver passes GCC vectors between inline functions of its own translation
# unit, where the ABI note GCC prints for the portable build (no AVX) concerns no caller.
set_property(SOURCE src/mpc_structured.cpp src/mpc_structured_avx2.cpp src/mpc_structured_avx512.cpp APPEND PROPERTY COMPILE_OPTIONS -Wno-psabi)
