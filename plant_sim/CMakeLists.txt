# The plant simulator: physics, Q8 card emulation and fault injection in a library of their
# own (the unit tests and the daemon's lockstep tests call it directly), and the process.
add_library(pendulum_plant STATIC plant.c sim_config.c drive_can.c drive_link.c judge.c)
target_include_directories(pendulum_plant PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(pendulum_plant PUBLIC pendulum_control pendulum_common m)

add_executable(pendulum-sim main.c)
target_link_libraries(pendulum-sim PRIVATE pendulum_plant pendulum_lcmtypes)

pendulum_install_program(pendulum-sim "simulator of the Amira PS600 pendulum and its Quanser Q8 card over LCM")
pendulum_install_config(${CMAKE_CURRENT_SOURCE_DIR}/pendulum-sim.ini)
