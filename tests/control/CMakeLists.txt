# Every test_*.cc here is a GoogleTest executable against the control library; every test_*.py
# a pytest (e.g. of the pendulum-mpc CLI).
# tests/claims.json holds the claimed figures and the limits (tests/lib/claims.hpp reads it).
pkg_check_modules(CJSON_TESTS REQUIRED IMPORTED_TARGET libcjson)
file(GLOB _gtests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cc)
foreach(_src ${_gtests})
  get_filename_component(_name ${_src} NAME_WE)
  pendulum_add_gtest(control_${_name} SOURCES ${_src} LIBS pendulum_control pendulum_alloc_count
    PkgConfig::CJSON_TESTS LABELS unit TIMEOUT 300)
  target_include_directories(control_${_name} PRIVATE ${CMAKE_SOURCE_DIR}/tests/lib)
  target_compile_definitions(control_${_name} PRIVATE
    PENDULUM_CLAIMS_FILE="${CMAKE_SOURCE_DIR}/tests/claims.json")
endforeach()
# The in-process closed loop runs the daemon's own supervisor.
target_link_libraries(control_test_closed_loop PRIVATE pendulumd_supervisor)
# The solver tests again on the structured solver's portable and AVX2 kernels, which the CPU here
# may not choose by itself (it takes the AVX-512 one where it can, else the AVX2 one).
foreach(_kernel portable avx2)
  add_test(NAME control_test_mpc_${_kernel} COMMAND control_test_mpc --gtest_brief=1)
  set_tests_properties(control_test_mpc_${_kernel} PROPERTIES LABELS unit TIMEOUT 300
    ENVIRONMENT "PENDULUM_TEST_MPC_KERNEL=${_kernel}")
endforeach()
file(GLOB _pytests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.py)
foreach(_src ${_pytests})
  get_filename_component(_name ${_src} NAME_WE)
  file(RELATIVE_PATH _rel ${CMAKE_SOURCE_DIR} ${_src})
  if(_name STREQUAL "test_bench_mpc")
    # A timing: alone on the cores.
    pendulum_add_pytest(control_${_name} FILE ${_rel} LABELS bench TIMEOUT 180 SERIAL)
  else()
    pendulum_add_pytest(control_${_name} FILE ${_rel} LABELS unit)
  endif()
endforeach()
