# pendulumd, the controller daemon.
add_executable(pendulumd
  src/main.c src/loop.c src/settings.c src/status.c src/alloc_count.c)
target_include_directories(pendulumd PRIVATE src)
target_link_libraries(pendulumd PRIVATE pendulum_control pendulum_common pendulum_lcmtypes Threads::Threads)
if(PENDULUM_SANITIZE)
  # The sanitizer runtime owns malloc: no allocation counting there.
  target_compile_definitions(pendulumd PRIVATE PENDULUM_NO_ALLOC_COUNT)
endif()
