file(GLOB _gtests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cc)
foreach(_src ${_gtests})
  get_filename_component(_name ${_src} NAME_WE)
  pendulum_add_gtest(common_${_name} SOURCES ${_src} LIBS pendulum_common pendulum_lcmtypes LABELS unit)
endforeach()
# Both programs' configuration as a user meets it (the binaries, not the library).
pendulum_add_pytest(common_config_programs FILE tests/common/test_config_programs.py LABELS unit
  TIMEOUT 120)
# The key file rules of the C programs and of the Python tools, held to each other.
pendulum_add_pytest(common_key_rules FILE tests/common/test_key_rules.py LABELS unit TIMEOUT 120)
