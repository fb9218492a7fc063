# Three tiers (labels): unit, sim (lockstep closed loops), system (real processes, real time).
# Each area keeps its tests in a folder of its own; a folder listed here must exist.
foreach(_dir lcm common can control plant_sim daemon deploy fuzz man system tools web)
  add_subdirectory(${_dir})
endforeach()
