# The plant simulator: its library called directly (unit), and the process started as a user
# would in a private network namespace (system: real time, so SERIAL).
pendulum_add_gtest(plant_sim_unit SOURCES test_plant.cc test_judge.cc LIBS pendulum_plant LABELS unit)
pendulum_add_pytest(plant_sim_process FILE tests/plant_sim/test_sim_process.py
  LABELS system SERIAL TIMEOUT 240)
# The key table's bounds, generated from the table (tests/lib/config_boundaries.hpp).
pendulum_add_gtest(plant_sim_config_boundaries SOURCES test_config_boundaries.cc
  LIBS pendulum_plant LABELS unit)
target_include_directories(plant_sim_config_boundaries PRIVATE ${CMAKE_SOURCE_DIR}/tests/lib)
