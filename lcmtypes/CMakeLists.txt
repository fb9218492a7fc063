# Message types, generated at build time for C, Python and Java (the jar is for lcm-spy).
file(GLOB PENDULUM_LCM_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.lcm)

lcm_wrap_types(
  C_HEADERS pendulum_c_headers
  C_SOURCES pendulum_c_sources
  DESTINATION ${CMAKE_BINARY_DIR}/lcmgen/c
  ${PENDULUM_LCM_FILES})
add_library(pendulum_lcmtypes STATIC ${pendulum_c_sources} ${pendulum_c_headers})
target_include_directories(pendulum_lcmtypes PUBLIC ${CMAKE_BINARY_DIR}/lcmgen/c)
target_link_libraries(pendulum_lcmtypes PUBLIC lcm-static Threads::Threads)
set_target_properties(pendulum_lcmtypes PROPERTIES POSITION_INDEPENDENT_CODE ON)
# lcm-gen's C output is not ours to fix.
target_compile_options(pendulum_lcmtypes PRIVATE -Wno-unused-parameter -Wno-shadow)

lcm_wrap_types(
  PYTHON_SOURCES pendulum_py_sources
  DESTINATION ${CMAKE_BINARY_DIR}/python
  ${PENDULUM_LCM_FILES})
add_custom_target(pendulum_lcmtypes_py ALL DEPENDS ${pendulum_py_sources})

# JSON Schemas of the types, one PACKAGE.TYPE.json each (tools/lib/lcm_schema.py, from the same
# .lcm files): the schemas of tools/lcm2mcap's MCAP files and of pendulum-web's Foxglove channels.
set(PENDULUM_SCHEMA_DIR ${CMAKE_BINARY_DIR}/share/pendulum/jsonschema)
add_custom_command(OUTPUT ${PENDULUM_SCHEMA_DIR}/.stamp
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/tools/lib/lcm_schema.py
          --out ${PENDULUM_SCHEMA_DIR} ${PENDULUM_LCM_FILES}
  COMMAND ${CMAKE_COMMAND} -E touch ${PENDULUM_SCHEMA_DIR}/.stamp
  DEPENDS ${PENDULUM_LCM_FILES} ${CMAKE_SOURCE_DIR}/tools/lib/lcm_schema.py
  COMMENT "JSON Schemas of the LCM types"
  VERBATIM)
add_custom_target(pendulum_lcmtypes_schemas ALL DEPENDS ${PENDULUM_SCHEMA_DIR}/.stamp)

find_package(Java 17 COMPONENTS Development)
if(Java_FOUND)
  include(UseJava)
  lcm_wrap_types(
    JAVA_SOURCES pendulum_java_sources
    DESTINATION ${CMAKE_BINARY_DIR}/lcmgen/java
    ${PENDULUM_LCM_FILES})
  get_target_property(PENDULUM_LCM_JAR lcm-java JAR_FILE)
  add_jar(pendulum_lcmtypes_jar
    SOURCES ${pendulum_java_sources}
    INCLUDE_JARS ${PENDULUM_LCM_JAR}
    OUTPUT_NAME pendulum_lcmtypes
    OUTPUT_DIR ${CMAKE_BINARY_DIR}/share/java)
else()
  message(WARNING "No Java compiler: the lcm-spy type jar is not built")
endif()

# Installed: the Python module (beside, not in, dist-packages: see cmake/PendulumPackaging.cmake)
# and the type jar for lcm-spy.
install(DIRECTORY ${CMAKE_BINARY_DIR}/python/pendulum DESTINATION ${PENDULUM_PYTHONDIR}
  FILES_MATCHING PATTERN "*.py" PATTERN "__pycache__" EXCLUDE)
# Beside the module's folder, where tools/lib/lcm_json.py looks (/usr/share/pendulum/jsonschema).
install(DIRECTORY ${PENDULUM_SCHEMA_DIR} DESTINATION ${CMAKE_INSTALL_DATADIR}/pendulum
  FILES_MATCHING PATTERN "*.json")
# Debian's Java policy: /usr/share/java/NAME-VERSION.jar and the link NAME.jar to it.
if(Java_FOUND)
  get_target_property(_pendulum_jar pendulum_lcmtypes_jar JAR_FILE)
  set(_pendulum_jar_name pendulum-lcmtypes-${PROJECT_VERSION}.jar)
  file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/packaging)
  file(CREATE_LINK ${_pendulum_jar_name} ${CMAKE_BINARY_DIR}/packaging/pendulum-lcmtypes.jar SYMBOLIC)
  install(FILES ${_pendulum_jar} DESTINATION ${CMAKE_INSTALL_DATADIR}/java RENAME ${_pendulum_jar_name})
  install(FILES ${CMAKE_BINARY_DIR}/packaging/pendulum-lcmtypes.jar DESTINATION ${CMAKE_INSTALL_DATADIR}/java)
endif()
