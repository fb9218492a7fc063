# pendulum-web (docs/web.md): the Python server (pendulum_web/), its page (static/) with uPlot
# from the set-up's npm fetch (.cache/web/vendor), a launcher for the build tree
# (build/bin/pendulum-web: the checkout's code and .venv) and one for the package
# (/usr/bin/pendulum-web: /usr/share/pendulum/web), its INI file as a conffile and its unit.
set(_web_libs pendulum_ini.py pendulum_auth.py q8_decode.py lcm_json.py demo_join.py)
set(_web_vendor ${CMAKE_SOURCE_DIR}/.cache/web/vendor)
set(_web_share ${CMAKE_INSTALL_DATADIR}/pendulum/web)

set(PENDULUM_WEB_WHERE "the build tree")
set(PENDULUM_WEB_PYTHON ${PENDULUM_VENV}/bin/python)
set(PENDULUM_WEB_PATH "${CMAKE_CURRENT_SOURCE_DIR}:${CMAKE_BINARY_DIR}/python:${CMAKE_SOURCE_DIR}/tools/lib")
set(PENDULUM_WEB_REQUIREMENTS "requirements.txt, in .venv")
configure_file(pendulum-web.in ${CMAKE_BINARY_DIR}/bin/pendulum-web @ONLY
  FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)

# The installed launcher: the package's copies, a virtual environment of the operator's for the
# PyPI modules Debian lacks (foxglove-sdk, mcap, lcm 1.5: docs/web.md says how).
set(PENDULUM_WEB_WHERE "installed")
set(PENDULUM_WEB_PYTHON /opt/pendulum-web/venv/bin/python)
# /usr/local/ stands for the prefix, known only at install time (cpack installs with /usr).
set(PENDULUM_WEB_PATH "/usr/local/${_web_share}:/usr/local/${PENDULUM_PYTHONDIR}")
set(PENDULUM_WEB_REQUIREMENTS "/usr/local/${_web_share}/requirements.txt")
configure_file(pendulum-web.in ${CMAKE_BINARY_DIR}/packaging/web/pendulum-web.in @ONLY)
install(CODE "
  file(READ \"${CMAKE_BINARY_DIR}/packaging/web/pendulum-web.in\" text)
  string(REPLACE \"/usr/local/\" \"\${CMAKE_INSTALL_PREFIX}/\" text \"\${text}\")
  file(WRITE \"${CMAKE_BINARY_DIR}/packaging/web/pendulum-web\" \"\${text}\")")
install(PROGRAMS ${CMAKE_BINARY_DIR}/packaging/web/pendulum-web DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY pendulum_web DESTINATION ${_web_share}
  FILES_MATCHING PATTERN "*.py" PATTERN "__pycache__" EXCLUDE)
install(DIRECTORY static DESTINATION ${_web_share})
foreach(f ${_web_libs})
  install(FILES ${CMAKE_SOURCE_DIR}/tools/lib/${f} DESTINATION ${_web_share})
endforeach()
if(EXISTS ${_web_vendor}/uPlot.iife.min.js)
  install(FILES ${_web_vendor}/uPlot.iife.min.js ${_web_vendor}/uPlot.min.css
    DESTINATION ${_web_share}/static/vendor)
else()
  message(WARNING "no uPlot in ${_web_vendor} (tools/lib/setup.sh fetches it): the package's page draws no charts")
endif()
# What the installed server's Python needs, the project's pins.
file(STRINGS ${CMAKE_SOURCE_DIR}/requirements.txt _reqs REGEX "^(aiohttp|foxglove-sdk|mcap|numpy|lcm)==")
list(JOIN _reqs "\n" _reqs)
file(WRITE ${CMAKE_BINARY_DIR}/packaging/web/requirements.txt "${_reqs}\n")
install(FILES ${CMAKE_BINARY_DIR}/packaging/web/requirements.txt DESTINATION ${_web_share})
pendulum_install_config(${CMAKE_CURRENT_SOURCE_DIR}/pendulum-web.ini)
pendulum_install_unit(${CMAKE_SOURCE_DIR}/daemon/systemd/pendulum-web.service)

# The man page, from --help as for the C programs.
if(PENDULUM_HELP2MAN AND PENDULUM_GZIP)
  set(_page ${CMAKE_BINARY_DIR}/man/pendulum-web.1.gz)
  add_custom_command(OUTPUT ${_page}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_BINARY_DIR}/man
    COMMAND ${PENDULUM_HELP2MAN} -N --no-discard-stderr --version-string=${PROJECT_VERSION}
            "--name=web view, operator console and Foxglove server of the pendulum rig"
            --output=${CMAKE_BINARY_DIR}/man/pendulum-web.1 ${CMAKE_BINARY_DIR}/bin/pendulum-web
    COMMAND ${PENDULUM_GZIP} -9nf ${CMAKE_BINARY_DIR}/man/pendulum-web.1
    DEPENDS pendulum-web.in pendulum_web/main.py pendulum_web/settings.py pendulum_lcmtypes_py
    COMMENT "Man page of pendulum-web (help2man)"
    VERBATIM)
  add_custom_target(pendulum-web_man ALL DEPENDS ${_page})
  install(FILES ${_page} DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
endif()
