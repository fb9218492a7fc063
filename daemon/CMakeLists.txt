# pendulumd, the controller daemon.
add_executable(pendulumd
  src/main.c src/loop.c src/settings.c src/status.c)
target_include_directories(pendulumd PRIVATE src)
target_link_libraries(pendulumd PRIVATE pendulum_control pendulum_common pendulum_lcmtypes
  pendulum_alloc_count Threads::Threads)
