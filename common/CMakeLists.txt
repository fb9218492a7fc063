# Pieces the daemon and the simulator share beyond the mathematics: the INI configuration,
# the operating-system layer (real-time scheduling, memory locking, clocks, sd_notify),
# the Q8 encoder conventions, the command line, the bounded LCM receive path, percentiles, the
# machine-readable summary, the CANopen and CiA 402 codecs of the drive link, the source ids of
# one commander and the optional HMAC message authentication (Nettle).
file(GLOB PENDULUM_COMMON_SOURCES CONFIGURE_DEPENDS src/*.c)
add_library(pendulum_common STATIC ${PENDULUM_COMMON_SOURCES})
target_include_directories(pendulum_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(pendulum_common PUBLIC lcm-static m Threads::Threads PkgConfig::NETTLE)

# The allocation counter replaces malloc: only the executables that link it get it.
add_library(pendulum_alloc_count OBJECT alloc_count/alloc_count.c)
target_include_directories(pendulum_alloc_count PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
if(PENDULUM_SANITIZE)
  # The sanitizer runtime owns malloc: count nothing there.
  target_compile_definitions(pendulum_alloc_count PRIVATE PENDULUM_NO_ALLOC_COUNT)
endif()
