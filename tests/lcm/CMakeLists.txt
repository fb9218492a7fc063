pendulum_add_gtest(test_lcm_codec SOURCES test_codec.cc LIBS pendulum_lcmtypes pendulum_common)

add_executable(pendulum-lcm-test-pub lcm_test_pub.c)
target_link_libraries(pendulum-lcm-test-pub PRIVATE pendulum_lcmtypes)
set_target_properties(pendulum-lcm-test-pub PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)

pendulum_add_pytest(test_lcm_python FILE tests/lcm/test_lcm.py LABELS unit)

# The junk flood of the bus-attack tests at rates the Python sender cannot reach.
add_executable(pendulum-lcm-flood ${CMAKE_SOURCE_DIR}/tests/lib/lcm_flood.c)
set_target_properties(pendulum-lcm-flood PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
