# The Debian package, made by CPack: cmake --build build && (cd build && cpack -G DEB).
#
# One package, `pendulum`, rather than a controller and a plant package. The programs are small
# (liblcm is linked statically), share the LCM types, the INI conventions and the man pages, and
# the package enables no service by itself: the controller host starts pendulumd.service, the
# plant host runs pendulum-sim (or a real rig's I/O process), from the same package. Two
# packages would need a third one for the shared types and versioned dependencies between the
# three, for a saving of a few hundred kB on each host.
#
# Layout: programs in /usr/bin, their INI files in /etc/pendulum (conffiles), the systemd unit
# and the networkd files in /lib/systemd/{system,network} (nothing enabled), the lcm-spy type jar
# in /usr/share/java, the generated Python module in /usr/share/pendulum/python (not in
# dist-packages: Debian's python3-pendulum, a date library, owns the name `pendulum` there), the
# two-host drop-in and network example under /usr/share/doc/pendulum/examples, the man pages
# in their sections (man/: programs in 1 and 8, the INI files in 5, whose settings are made from
# the programs' key tables at build time), gzip'd.
#
# The installed unit is the one of daemon/systemd/ with ExecStart pointing at the installed
# binary; the file in the source tree stays as it is for installing by hand.

include(GNUInstallDirs)

set(PENDULUM_SYSCONFDIR "/etc/pendulum" CACHE PATH "Where the INI files are installed")
set(PENDULUM_UNITDIR "/lib/systemd/system" CACHE PATH "Where the systemd units are installed")
set(PENDULUM_NETWORKDIR "/lib/systemd/network" CACHE PATH "Where the networkd files are installed")
set(PENDULUM_PYTHONDIR "${CMAKE_INSTALL_DATADIR}/pendulum/python" CACHE STRING
    "Where the generated Python module is installed (relative to the prefix)")
set(PENDULUM_DOCDIR "${CMAKE_INSTALL_DATADIR}/doc/pendulum")
# The conffiles of the package: every INI file installed through pendulum_install_config().
set_property(GLOBAL PROPERTY PENDULUM_CONFFILES "")

# gzip -9n: no name or time stamp inside, so that a page is the same from build to build.
find_program(PENDULUM_GZIP gzip REQUIRED)
# pendulum-web's page is made from its --help (web/CMakeLists.txt).
find_program(PENDULUM_HELP2MAN help2man)
if(NOT PENDULUM_HELP2MAN)
  message(WARNING "help2man not found: no man page for pendulum-web (tools/lib/setup.sh installs it)")
endif()
# The date on every page's .TH line ($SOURCE_DATE_EPOCH when set: a reproducible build).
string(TIMESTAMP PENDULUM_MAN_DATE "%Y-%m-%d" UTC)
set(PENDULUM_MAN_DIR ${CMAKE_BINARY_DIR}/man)

# pendulum_man_page(NAME SECTION): build/man/NAME.SECTION, configured (a program's page) or made
# by a command of man/CMakeLists.txt (a configuration file's), gzip'd at build time and installed
# into its section.
function(pendulum_man_page name section)
  set(page ${PENDULUM_MAN_DIR}/${name}.${section})
  add_custom_command(OUTPUT ${page}.gz
    COMMAND ${PENDULUM_GZIP} -9nkf ${page}
    DEPENDS ${page}
    COMMENT "Man page ${name}(${section})"
    VERBATIM)
  add_custom_target(${name}_man_${section} ALL DEPENDS ${page}.gz)
  install(FILES ${page}.gz DESTINATION ${CMAKE_INSTALL_MANDIR}/man${section})
endfunction()

# pendulum_install_program(TARGET "one line of what it does"): the binary to /usr/bin and its
# man page, man/TARGET.SECTION.in (1: a user's program, 8: a system service's), with this line
# in its NAME. Its OPTIONS are held to the program's --help by tests/man/test_man_pages.py.
function(pendulum_install_program target description)
  install(TARGETS ${target} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  file(GLOB src ${CMAKE_SOURCE_DIR}/man/${target}.[0-9].in)
  list(LENGTH src n)
  if(NOT n EQUAL 1)
    message(FATAL_ERROR "${target}: no man page (man/${target}.SECTION.in), or more than one")
  endif()
  string(REGEX REPLACE ".*\\.([0-9])\\.in$" "\\1" section "${src}")
  set(PENDULUM_MAN_DESCRIPTION "${description}")
  configure_file(${src} ${PENDULUM_MAN_DIR}/${target}.${section} @ONLY)
  pendulum_man_page(${target} ${section})
endfunction()

# pendulum_install_config(FILE): an INI file to /etc/pendulum, listed as a conffile so that an
# upgrade keeps the user's edits.
function(pendulum_install_config file)
  install(FILES ${file} DESTINATION ${PENDULUM_SYSCONFDIR})
  get_filename_component(name ${file} NAME)
  set_property(GLOBAL APPEND PROPERTY PENDULUM_CONFFILES "${PENDULUM_SYSCONFDIR}/${name}")
endfunction()

# pendulum_install_rewritten(FILE DESTINATION): a systemd unit, drop-in or example installed with
# its paths pointed at the installed programs and documents (the source's say /usr/local/bin and
# /usr/local/share/doc/pendulum, for installing by hand). Rewritten at install time, when the
# prefix is known: cpack installs with /usr, `cmake --install` with whatever it is given.
function(pendulum_install_rewritten file destination)
  get_filename_component(name ${file} NAME)
  string(MAKE_C_IDENTIFIER "${destination}" sub)
  set(out ${CMAKE_BINARY_DIR}/packaging/${sub}/${name})
  install(CODE "
    file(READ \"${file}\" text)
    string(REPLACE \"/usr/local/bin/\" \"\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_BINDIR}/\" text \"\${text}\")
    string(REPLACE \"/usr/local/share/doc/pendulum/\" \"\${CMAKE_INSTALL_PREFIX}/${PENDULUM_DOCDIR}/\"
           text \"\${text}\")
    file(WRITE \"${out}\" \"\${text}\")")
  install(FILES ${out} DESTINATION ${destination})
endfunction()

# pendulum_install_unit(FILE): a systemd unit, its ExecStart the installed program.
function(pendulum_install_unit file)
  pendulum_install_rewritten(${file} ${PENDULUM_UNITDIR})
endfunction()

# Called at the end of the top CMakeLists, once every target exists.
function(pendulum_packaging_finish)
  if(TARGET pendulum-canbridge)
    pendulum_install_program(pendulum-canbridge "bridge between LCM and the drive's CAN link")
    pendulum_install_config(${CMAKE_SOURCE_DIR}/daemon/canbridge/pendulum-canbridge.ini)
    pendulum_install_unit(${CMAKE_SOURCE_DIR}/daemon/systemd/pendulum-canbridge.service)
  endif()

  install(FILES ${CMAKE_SOURCE_DIR}/README.md DESTINATION ${PENDULUM_DOCDIR})
  # docs/ beside it, so that the README's links and the man pages' pointers hold when installed.
  install(DIRECTORY ${CMAKE_SOURCE_DIR}/docs/ DESTINATION ${PENDULUM_DOCDIR}/docs)
  install(FILES ${CMAKE_SOURCE_DIR}/cmake/debian/copyright DESTINATION ${PENDULUM_DOCDIR})
  # Debian wants a changelog in every package; CPack writes none. The package is native (built
  # from the project's own tree, no Debian revision): changelog.gz, not changelog.Debian.gz.
  set(changelog ${CMAKE_BINARY_DIR}/packaging/changelog)
  # string(TIMESTAMP) takes $SOURCE_DATE_EPOCH when it is set (a reproducible build).
  string(TIMESTAMP date "%a, %d %b %Y %H:%M:%S +0000" UTC)
  file(WRITE ${changelog}
    "pendulum (${PROJECT_VERSION}) unstable; urgency=medium\n\n"
    "  * Built from the project's source tree with CPack.\n\n"
    " -- ${CPACK_PACKAGE_CONTACT}  ${date}\n")
  add_custom_command(OUTPUT ${changelog}.gz
    COMMAND ${PENDULUM_GZIP} -9nkf ${changelog}
    DEPENDS ${CMAKE_CURRENT_LIST_FILE}
    VERBATIM)
  add_custom_target(pendulum_changelog ALL DEPENDS ${changelog}.gz)
  install(FILES ${changelog}.gz DESTINATION ${PENDULUM_DOCDIR})

  get_property(conffiles GLOBAL PROPERTY PENDULUM_CONFFILES)
  list(JOIN conffiles "\n" text)
  file(WRITE ${CMAKE_BINARY_DIR}/packaging/conffiles "${text}\n")
  set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA ${CMAKE_BINARY_DIR}/packaging/conffiles PARENT_SCOPE)
  set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA ${CMAKE_BINARY_DIR}/packaging/conffiles)
  include(CPack)
endfunction()

set(CPACK_PACKAGE_NAME pendulum)
set(CPACK_PACKAGE_VENDOR "pendulum")
set(PENDULUM_PACKAGE_CONTACT "pendulum maintainers <pendulum@example.org>" CACHE STRING
    "Maintainer of the Debian package (name <address>)")
set(CPACK_PACKAGE_CONTACT "${PENDULUM_PACKAGE_CONTACT}")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "inverted pendulum controller with LTV predictive control over LCM")
set(CPACK_PACKAGE_DESCRIPTION "A controller daemon that swings an inverted pendulum on a cart up and balances
it with the linear-time-varying model predictive control of Varga and Lantos
(2005), at 200 Hz under SCHED_FIFO, talking to the plant over LCM; a simulator
of the Amira PS600 pendulum and its Quanser Q8 card; and a command-line tool
for the control library. Ships a systemd unit and networkd files.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_GENERATOR DEB)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
# The run-time libraries of the programs, found by dpkg-shlibdeps (GLib, inih, cJSON, libstdc++).
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_GENERATE_SHLIBS OFF)
# iproute2 for the networkd-less set-up of docs/two-hosts.md; the Python module needs LCM's Python
# binding, which Debian has only in a version too old for the project (1.3.1): suggested.
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "iproute2")
set(CPACK_DEBIAN_PACKAGE_SUGGESTS "python3, default-jre-headless")
set(CPACK_STRIP_FILES ON)
set(CPACK_SOURCE_IGNORE_FILES "/build.*/;/\\\\.venv/;/\\\\.cache/;/runs/;/\\\\.git/")
