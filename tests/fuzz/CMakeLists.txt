# Fuzz runs of the configuration parser and the message decoders (tests/fuzz/fuzz_targets.h):
# the driver of our own, built with ASan and UBSan whatever the preset, runs a bounded number of
# inputs from the seed corpus in corpus/ (a few seconds) as a unit test. tools/fuzz runs the
# same targets under clang's libFuzzer for as long as asked.
add_executable(pendulum-fuzz fuzz_driver.c fuzz_targets.c ${CMAKE_SOURCE_DIR}/daemon/src/settings.c)
target_include_directories(pendulum-fuzz PRIVATE ${CMAKE_SOURCE_DIR}/daemon/src)
target_link_libraries(pendulum-fuzz PRIVATE pendulum_plant pendulum_control pendulum_common
  pendulum_lcmtypes)
target_compile_options(pendulum-fuzz PRIVATE -fsanitize=address,undefined -fno-omit-frame-pointer
  -fno-sanitize-recover=undefined)
target_link_options(pendulum-fuzz PRIVATE -fsanitize=address,undefined)
set_target_properties(pendulum-fuzz PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
foreach(_target config messages)
  add_test(NAME fuzz_${_target}
    COMMAND pendulum-fuzz ${_target} --inputs 200000 --seconds 4 --seed 1
      ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${_target})
  set_tests_properties(fuzz_${_target} PROPERTIES LABELS unit TIMEOUT 60
    ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1;UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1")
endforeach()

# The same targets under clang's libFuzzer (Debian's clang and libclang-rt-14-dev), linked
# against the gcc-built libraries: not in the sanitizer presets, whose gcc ASan runtime would
# meet clang's.
find_program(PENDULUM_CLANG NAMES clang clang-14)
if(PENDULUM_CLANG AND NOT PENDULUM_SANITIZE)
  set(_fuzz_dir ${CMAKE_BINARY_DIR}/fuzz)
  set(_srcs ${CMAKE_CURRENT_SOURCE_DIR}/libfuzzer_entry.c ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_targets.c
    ${CMAKE_SOURCE_DIR}/daemon/src/settings.c)
  foreach(_target config messages)
    set(_exe ${_fuzz_dir}/libfuzzer_${_target})
    add_custom_command(OUTPUT ${_exe}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${_fuzz_dir}/new_${_target}
      COMMAND ${PENDULUM_CLANG} -g -O1 -fsanitize=fuzzer,address,undefined
        -DFUZZ_TARGET=fuzz_${_target}
        -I${CMAKE_SOURCE_DIR}/common/include -I${CMAKE_SOURCE_DIR}/control/include
        -I${CMAKE_SOURCE_DIR}/daemon/src -I${CMAKE_SOURCE_DIR}/plant_sim
        -I${CMAKE_BINARY_DIR}/lcmgen/c
        "-I$<JOIN:$<TARGET_PROPERTY:lcm-static,INTERFACE_INCLUDE_DIRECTORIES>,;-I>"
        ${_srcs} $<TARGET_FILE:pendulum_lcmtypes> $<TARGET_FILE:pendulum_plant>
        $<TARGET_FILE:pendulum_control> $<TARGET_FILE:pendulum_common>
        $<TARGET_FILE:lcm-static> ${GLIB_LINK_LIBRARIES} ${NETTLE_LINK_LIBRARIES} -lstdc++ -lm
        -lpthread -o ${_exe}
      DEPENDS ${_srcs} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_targets.h pendulum_lcmtypes
        pendulum_plant pendulum_control pendulum_common
      COMMAND_EXPAND_LISTS
      COMMENT "libFuzzer target ${_target} (clang)")
    add_custom_target(libfuzzer_${_target} ALL DEPENDS ${_exe})
    # New inputs go to the scratch folder, the seed corpus stays as it is in the tree.
    add_test(NAME fuzz_libfuzzer_${_target}
      COMMAND ${_exe} -max_total_time=4 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
        ${_fuzz_dir}/new_${_target} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${_target})
    set_tests_properties(fuzz_libfuzzer_${_target} PROPERTIES LABELS unit TIMEOUT 60)
  endforeach()
endif()
