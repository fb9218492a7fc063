# The man pages. A program's page (sections 1 and 8) is man/NAME.SECTION.in, configured and
# installed by pendulum_install_program() with the program. A configuration file's (section 5)
# is man/NAME.5.in with its SETTINGS made at build time from the program's own key table by
# pendulum-man-settings (man_settings.c), which links the tables themselves: every key, its
# type or choices, default, range, unit and help, as the program checks them.
add_executable(pendulum-man-settings man_settings.c
  ${CMAKE_SOURCE_DIR}/daemon/src/settings.c ${CMAKE_SOURCE_DIR}/daemon/canbridge/settings.c)
target_include_directories(pendulum-man-settings PRIVATE ${CMAKE_SOURCE_DIR}/daemon/src)
target_link_libraries(pendulum-man-settings PRIVATE pendulum_plant pendulum_canbridge_core
  pendulum_control pendulum_common)
set_target_properties(pendulum-man-settings PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/man)

# The INI format the three files share, written once.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/ini-format.roff PENDULUM_MAN_INI_FORMAT)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/ini-format.roff)
# page -> the program whose table it lists
set(_pendulum_conf_pages
  pendulumd.conf pendulumd
  pendulum-sim.conf pendulum-sim
  pendulum-canbridge.conf pendulum-canbridge)
while(_pendulum_conf_pages)
  list(POP_FRONT _pendulum_conf_pages _page _program)
  set(_in ${PENDULUM_MAN_DIR}/${_page}.5.in)
  configure_file(${CMAKE_CURRENT_SOURCE_DIR}/${_page}.5.in ${_in} @ONLY)
  add_custom_command(OUTPUT ${PENDULUM_MAN_DIR}/${_page}.5
    COMMAND pendulum-man-settings ${_program} ${_in} ${PENDULUM_MAN_DIR}/${_page}.5
    DEPENDS pendulum-man-settings ${_in}
    COMMENT "Man page ${_page}(5): the settings from ${_program}'s key table"
    VERBATIM)
  pendulum_man_page(${_page} 5)
endwhile()
