# The drive link: the DBC and EDS against the C codec (unit).
add_executable(pendulum-canopen-frames canopen_frames.c)
target_link_libraries(pendulum-canopen-frames PRIVATE pendulum_plant pendulum_common)
set_target_properties(pendulum-canopen-frames PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)

pendulum_add_pytest(test_can_files FILE tests/can/test_can_files.py LABELS unit)

pendulum_add_gtest(test_canbridge SOURCES test_bridge.cc
  LIBS pendulum_canbridge_core pendulum_lcmtypes LABELS unit)

# The bridge's configuration, unit file, and an absent link, on the host's kernel.
pendulum_add_pytest(test_canbridge_process FILE tests/can/test_canbridge_process.py LABELS unit)

# Both ends of the link, bridge and drive emulator, frame by frame without sockets.
pendulum_add_gtest(test_can_link SOURCES test_link.cc
  LIBS pendulum_canbridge_core pendulum_plant LABELS unit)

# The link on a real bus in a guest kernel: one boot for every check (about 90 s), alone on the
# machine (SERIAL) since its real-time checks share the guest's one CPU. A guest that does not
# boot fails it (tools/guest exits 125), never a skip.
pendulum_add_pytest(test_can_guest FILE tests/can/test_can_system.py LABELS system TIMEOUT 480 SERIAL)
