# The daemon: command line and configuration (unit), lockstep closed loops against the real
# simulator (sim), real-time runs, faults and signals (system), the systemd unit (unit).
pendulum_add_pytest(daemon_cli FILE tests/daemon/test_cli.py LABELS unit TIMEOUT 60)
pendulum_add_pytest(daemon_systemd FILE tests/daemon/test_systemd.py LABELS unit TIMEOUT 120)
pendulum_add_pytest(daemon_lockstep FILE tests/daemon/test_lockstep.py LABELS sim TIMEOUT 600)
pendulum_add_pytest(daemon_realtime FILE tests/daemon/test_realtime.py LABELS system TIMEOUT 600 SERIAL)
pendulum_add_pytest(daemon_faults FILE tests/daemon/test_faults.py LABELS system TIMEOUT 400 SERIAL)
pendulum_add_pytest(daemon_notify FILE tests/daemon/test_notify.py LABELS system TIMEOUT 120 SERIAL)
# The PM QoS helper of the systemd unit (the kernel's target is one for the whole machine).
pendulum_add_pytest(daemon_cpu_latency FILE tests/daemon/test_cpu_latency.py LABELS system TIMEOUT 60 SERIAL)
# A bus that lies (issue 10): oversized fragments, a junk flood, forged samples; timing figures.
pendulum_add_pytest(daemon_bus_attacks FILE tests/daemon/test_bus_attacks.py LABELS system TIMEOUT 400 SERIAL)
pendulum_add_gtest(daemon_supervisor SOURCES test_supervisor.cc LIBS pendulumd_supervisor
  LABELS unit TIMEOUT 30)
pendulum_add_gtest(daemon_plausible SOURCES test_plausible.cc LIBS pendulumd_supervisor
  LABELS unit TIMEOUT 30)
pendulum_add_gtest(daemon_phase SOURCES test_phase.cc LIBS pendulumd_supervisor
  LABELS unit TIMEOUT 30)
# A timing figure: alone on the two cores, although lockstep.
pendulum_add_pytest(daemon_replan_timing FILE tests/daemon/test_replan_timing.py LABELS sim TIMEOUT 600 SERIAL)
pendulum_add_pytest(daemon_operator FILE tests/daemon/test_operator.py LABELS sim TIMEOUT 300)
pendulum_add_pytest(daemon_replan_realtime FILE tests/daemon/test_replan_realtime.py LABELS system TIMEOUT 120 SERIAL)
pendulum_add_pytest(daemon_quality FILE tests/daemon/test_quality.py LABELS sim TIMEOUT 900)
pendulum_add_pytest(daemon_start_states FILE tests/daemon/test_start_states.py LABELS sim TIMEOUT 600)
# The key table's bounds, generated from the table (tests/lib/config_boundaries.hpp).
pendulum_add_gtest(daemon_config_boundaries
  SOURCES test_config_boundaries.cc ${CMAKE_SOURCE_DIR}/daemon/src/settings.c
  LIBS pendulum_control pendulum_common LABELS unit)
target_include_directories(daemon_config_boundaries PRIVATE ${CMAKE_SOURCE_DIR}/daemon/src
  ${CMAKE_SOURCE_DIR}/tests/lib)
# The starts that had no reference (issue 22): the supervisor's decision and the plan, with the
# daemon's own settings, over a coarse grid (PENDULUM_FULL_SWEEP=1: the full one).
pendulum_add_gtest(daemon_start_grid
  SOURCES test_start_grid.cc ${CMAKE_SOURCE_DIR}/daemon/src/settings.c
  LIBS pendulumd_supervisor pendulum_control pendulum_common LABELS unit TIMEOUT 120)
target_include_directories(daemon_start_grid PRIVATE ${CMAKE_SOURCE_DIR}/daemon/src)
# One commander: foreign force commands, a second daemon, forged and replayed messages with a
# key (lockstep, with another process on the bus).
pendulum_add_pytest(daemon_commander FILE tests/daemon/test_commander.py LABELS sim TIMEOUT 300)
# Issue 10's foreign-force attack as measured: real time, 200 commands/s (about 25 s).
pendulum_add_pytest(daemon_commander_realtime FILE tests/daemon/test_commander_realtime.py
  LABELS system TIMEOUT 180 SERIAL)
