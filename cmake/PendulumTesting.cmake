# Helpers every test directory uses, so that each tier is declared the same way.
#   pendulum_add_gtest(NAME SOURCES s.cc... [LIBS l...] [LABELS unit] [TIMEOUT s])
#   pendulum_add_pytest(NAME FILE tests/x/test_y.py [LABELS sim] [TIMEOUT s] [SERIAL])
# Python tests get PENDULUM_BUILD_DIR (binaries in $PENDULUM_BUILD_DIR/bin), the generated Python
# types and tests/lib on PYTHONPATH, and run with the project's .venv interpreter.
if(BUILD_TESTING)
  find_package(GTest REQUIRED)
endif()

function(pendulum_add_gtest name)
  cmake_parse_arguments(A "" "TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  if(NOT A_LABELS)
    set(A_LABELS unit)
  endif()
  if(NOT A_TIMEOUT)
    set(A_TIMEOUT 120)
  endif()
  add_executable(${name} ${A_SOURCES})
  target_link_libraries(${name} PRIVATE ${A_LIBS} GTest::gtest_main)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${name} COMMAND ${name} --gtest_brief=1)
  set_tests_properties(${name} PROPERTIES LABELS "${A_LABELS}" TIMEOUT ${A_TIMEOUT})
endfunction()

set(PENDULUM_PYTHON "${PENDULUM_VENV}/bin/python" CACHE FILEPATH "Python of the project venv")

function(pendulum_add_pytest name)
  cmake_parse_arguments(A "SERIAL" "FILE;TIMEOUT" "LABELS;DEPENDS" ${ARGN})
  if(NOT A_LABELS)
    set(A_LABELS unit)
  endif()
  if(NOT A_TIMEOUT)
    set(A_TIMEOUT 300)
  endif()
  add_test(NAME ${name}
    COMMAND ${PENDULUM_PYTHON} -m pytest -q -p no:cacheprovider -rs ${CMAKE_SOURCE_DIR}/${A_FILE}
    WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
  set_tests_properties(${name} PROPERTIES
    LABELS "${A_LABELS}" TIMEOUT ${A_TIMEOUT}
    ENVIRONMENT "PENDULUM_BUILD_DIR=${CMAKE_BINARY_DIR};PENDULUM_SOURCE_DIR=${CMAKE_SOURCE_DIR};PYTHONPATH=${CMAKE_BINARY_DIR}/python:${CMAKE_SOURCE_DIR}/tests/lib:${CMAKE_SOURCE_DIR}/tools/lib:${CMAKE_SOURCE_DIR}/web;PYTHONDONTWRITEBYTECODE=1;PENDULUM_SANITIZE=${PENDULUM_SANITIZE}")
  if(A_SERIAL)
    # Real-time and timing tests must not share the two cores with another test.
    set_tests_properties(${name} PROPERTIES RUN_SERIAL TRUE)
  endif()
endfunction()
