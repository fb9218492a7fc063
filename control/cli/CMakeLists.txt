find_package(PkgConfig REQUIRED)
pkg_check_modules(CJSON REQUIRED IMPORTED_TARGET libcjson)
file(GLOB PENDULUM_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.c ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(pendulum-mpc ${PENDULUM_CLI_SOURCES})
target_link_libraries(pendulum-mpc PRIVATE pendulum_control PkgConfig::CJSON)

pendulum_install_program(pendulum-mpc "the pendulum control library from the command line (JSON in and out)")
