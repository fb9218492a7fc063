# The library the processes share: model, swing-up reference, LTV linearisation, MPC solvers
# (a C++ shim over Eigen with a C API), state estimation.
add_library(pendulum_control STATIC
  src/model.c)
target_include_directories(pendulum_control PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(pendulum_control PUBLIC m)
set_target_properties(pendulum_control PROPERTIES POSITION_INDEPENDENT_CODE ON)
