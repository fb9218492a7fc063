# Every test_*.cc here is a GoogleTest executable against the control library; every test_*.py
# a pytest (e.g. of the pendulum-mpc CLI).
file(GLOB _gtests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cc)
foreach(_src ${_gtests})
  get_filename_component(_name ${_src} NAME_WE)
  pendulum_add_gtest(control_${_name} SOURCES ${_src} LIBS pendulum_control pendulum_alloc_count
    LABELS unit TIMEOUT 300)
endforeach()
# The solver tests again on the structured solver's portable kernel, which the CPU here may not
# choose by itself (it takes the AVX2 one where it can).
add_test(NAME control_test_mpc_portable COMMAND control_test_mpc --gtest_brief=1)
set_tests_properties(control_test_mpc_portable PROPERTIES LABELS unit TIMEOUT 300
  ENVIRONMENT "PENDULUM_TEST_MPC_KERNEL=portable")
file(GLOB _pytests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.py)
foreach(_src ${_pytests})
  get_filename_component(_name ${_src} NAME_WE)
  file(RELATIVE_PATH _rel ${CMAKE_SOURCE_DIR} ${_src})
  pendulum_add_pytest(control_${_name} FILE ${_rel} LABELS unit)
endforeach()
