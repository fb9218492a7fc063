# Three tiers (labels): unit, sim (lockstep closed loops), system (real processes, real time).
# Each area keeps its tests in a folder of its own.
foreach(_dir lcm common control plant_sim daemon fuzz system tools)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_dir}/CMakeLists.txt)
    add_subdirectory(${_dir})
  endif()
endforeach()
