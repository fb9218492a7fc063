cmake_minimum_required(VERSION 3.25)
project(pendulum VERSION 0.1.0 LANGUAGES C CXX)

# C11 for the daemon and the simulator; C++17 only inside the Eigen shim of the control library.
set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

option(PENDULUM_WERROR "Treat compiler warnings as errors" OFF)
option(PENDULUM_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

add_compile_options(-Wall -Wextra -Wshadow -Wpointer-arith -Wformat=2)
# Hardening as Debian builds its packages: checked string and memory calls where the size is
# known, and every symbol bound at start (no lazy binding on a first call inside the 200 Hz loop).
if(NOT PENDULUM_SANITIZE)
  add_compile_definitions($<$<NOT:$<CONFIG:Debug>>:_FORTIFY_SOURCE=2>)
endif()
add_link_options(-Wl,-z,relro,-z,now)
if(PENDULUM_WERROR)
  add_compile_options(-Werror)
endif()
if(PENDULUM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
# _GNU_SOURCE for clock_nanosleep, sched_setaffinity, CPU_SET and friends.
add_compile_definitions(_GNU_SOURCE)

# LCM comes from the PyPI wheel in the project's virtual environment (Debian's 1.3.1 is broken
# here: no CMake package, lcm-gen rejects const-sized arrays, lcm-spy does not start).
set(PENDULUM_VENV "${CMAKE_SOURCE_DIR}/.venv" CACHE PATH "Project virtual environment holding lcm==1.5.3")
file(GLOB _pendulum_lcm_dirs "${PENDULUM_VENV}/lib/python3*/site-packages/lib/lcm/cmake")
find_package(lcm 1.5 CONFIG HINTS ${_pendulum_lcm_dirs})
if(NOT lcm_FOUND)
  message(FATAL_ERROR "LCM 1.5 not found in ${PENDULUM_VENV}: run tools/test (or tools/demo) once, "
                      "it makes the project virtual environment with lcm==1.5.3 from PyPI")
endif()
include(${LCM_USE_FILE})

# The static liblcm keeps the binaries free of a run-time path into the virtual environment,
# so the daemon can be installed and run as a service on its own; it needs GLib at link time.
find_package(PkgConfig REQUIRED)
pkg_check_modules(GLIB REQUIRED IMPORTED_TARGET glib-2.0)
# HMAC-SHA256 of the optional message authentication (common/src/auth.c).
pkg_check_modules(NETTLE REQUIRED IMPORTED_TARGET nettle)
if(NOT TARGET GLib2::glib)
  add_library(GLib2::glib ALIAS PkgConfig::GLIB)
endif()
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Python3 COMPONENTS Interpreter REQUIRED)

include(CTest)
enable_testing()
include(${CMAKE_SOURCE_DIR}/cmake/PendulumTesting.cmake)
include(${CMAKE_SOURCE_DIR}/cmake/PendulumPackaging.cmake)

add_subdirectory(lcmtypes)
set(_pendulum_dirs common control plant_sim daemon daemon/canbridge tools/lib/pair web man)
if(BUILD_TESTING)
  list(APPEND _pendulum_dirs tests)
endif()
foreach(_dir ${_pendulum_dirs})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_dir}/CMakeLists.txt)
    add_subdirectory(${_dir})
  endif()
endforeach()
# The package (cpack -G DEB), once every target exists.
pendulum_packaging_finish()
