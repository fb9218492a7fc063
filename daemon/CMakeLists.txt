# pendulumd, the controller daemon. The supervisor (with the samples' plausibility check and the
# phase lock on the card's samples) is a library of its own: pure functions that the unit tests
# and the in-process closed loop use as the daemon does.
add_library(pendulumd_supervisor STATIC src/supervisor.c src/plausible.c src/phase.c)
target_include_directories(pendulumd_supervisor PUBLIC src)
target_link_libraries(pendulumd_supervisor PUBLIC pendulum_control pendulum_lcmtypes)

add_executable(pendulumd
  src/main.c src/loop.c src/planner.c src/settings.c src/status.c)
target_include_directories(pendulumd PRIVATE src)
target_link_libraries(pendulumd PRIVATE pendulumd_supervisor pendulum_control pendulum_common
  pendulum_lcmtypes pendulum_alloc_count Threads::Threads)

# Installed (cmake/PendulumPackaging.cmake): the program and its man page, its INI file as a
# conffile, the systemd unit and the networkd files (none enabled), the two-host examples.
pendulum_install_program(pendulumd "inverted pendulum controller daemon (LTV predictive control over LCM)")
pendulum_install_config(${CMAKE_CURRENT_SOURCE_DIR}/pendulumd.ini)
pendulum_install_unit(${CMAKE_CURRENT_SOURCE_DIR}/systemd/pendulumd.service)
file(GLOB PENDULUM_NETWORKD_FILES CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/systemd/*.network ${CMAKE_CURRENT_SOURCE_DIR}/systemd/*.netdev)
install(FILES ${PENDULUM_NETWORKD_FILES} DESTINATION ${PENDULUM_NETWORKDIR})
file(GLOB PENDULUM_SYSTEMD_EXAMPLES CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/systemd/*.example ${CMAKE_CURRENT_SOURCE_DIR}/systemd/*/*.example)
# The two-host drop-in names the program in its ExecStart: the installed one.
foreach(f ${PENDULUM_SYSTEMD_EXAMPLES})
  pendulum_install_rewritten(${f} ${PENDULUM_DOCDIR}/examples)
endforeach()

# pendulum-cpu-latency: the PM QoS request of loop.cpu_latency, held as root for the unit's
# dynamic user, which cannot open /dev/cpu_dma_latency (cpu_latency/main.c).
add_executable(pendulum-cpu-latency cpu_latency/main.c)
target_link_libraries(pendulum-cpu-latency PRIVATE pendulum_common)
pendulum_install_program(pendulum-cpu-latency "holds the CPUs' wake-up latency for pendulumd (PM QoS)")
pendulum_install_unit(${CMAKE_CURRENT_SOURCE_DIR}/systemd/pendulum-cpu-latency.service)
