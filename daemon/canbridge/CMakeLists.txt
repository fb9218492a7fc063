# pendulum-canbridge, the controller's side of the drive link (CANopen master, CiA 402).
add_library(pendulum_canbridge_core STATIC bridge.c)
target_include_directories(pendulum_canbridge_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(pendulum_canbridge_core PUBLIC pendulum_common)

add_executable(pendulum-canbridge main.c settings.c)
target_link_libraries(pendulum-canbridge PRIVATE pendulum_canbridge_core pendulum_common
  pendulum_lcmtypes)
