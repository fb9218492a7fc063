# pendulumd, the controller daemon. The supervisor is a library of its own: a pure function
# that the unit tests and the in-process closed loop use as the daemon does.
add_library(pendulumd_supervisor STATIC src/supervisor.c)
target_include_directories(pendulumd_supervisor PUBLIC src)
target_link_libraries(pendulumd_supervisor PUBLIC pendulum_control pendulum_lcmtypes)

add_executable(pendulumd
  src/main.c src/loop.c src/planner.c src/settings.c src/status.c)
target_include_directories(pendulumd PRIVATE src)
target_link_libraries(pendulumd PRIVATE pendulumd_supervisor pendulum_control pendulum_common
  pendulum_lcmtypes pendulum_alloc_count Threads::Threads)
