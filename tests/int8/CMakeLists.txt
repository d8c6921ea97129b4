# int8 model loading on untrusted bytes, the session's input checks, no allocation in run(), and
# a libFuzzer target for Model::load. Host only: the model is made by the PyTorch reference
# (Debian's /usr/bin/python3) and the build's vedet-convert.
#
#   int8.make_model         fixture: the tiny 2-frame case converted into ${WORK}/tiny.vdet,
#                           a second case on another rig, the fuzzer's seed corpus
#   int8.<Suite>.<Test>     test_model_loader.cc, test_no_alloc.cc (GoogleTest)
#   int8.bad_model_inputs   vedet-run --model on bad model files and inputs
#   int8.fuzz_*             the fuzzer (label fuzz): a fixed sweep and a short run, when clang
#                           with -fsanitize=fuzzer is available
find_program(VEDET_INT8_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(CMAKE_CROSSCOMPILING OR NOT VEDET_INT8_PYTHON OR NOT TARGET vedet-convert OR NOT TARGET vedet-run)
  message(STATUS "int8 model tests: skipped (cross-compiling, no /usr/bin/python3 or no tools)")
  return()
endif()

set(WORK ${CMAKE_BINARY_DIR}/int8)
set(INT8_ENV "VEDET_INT8_MODEL=${WORK}/tiny.vdet;VEDET_INT8_CASE=${WORK}/case")

add_test(NAME int8.make_model
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/bad_model_inputs.py make
    --vedet-convert $<TARGET_FILE:vedet-convert> --work ${WORK})
set_tests_properties(int8.make_model PROPERTIES FIXTURES_SETUP vedet_int8_model
  LABELS "int8" TIMEOUT 300)

# Every backend the CPU runs against the scalar kernels on the whole model (1 and 2 threads):
# the fixture with every int16 group and smoothing, and the one with the converter's defaults.
add_test(NAME int8.backends_identical
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/backends_identical.py
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK})
add_test(NAME int8.backends_identical_defaults
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/backends_identical.py
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK} --model tiny_defaults.vdet)
set_tests_properties(int8.backends_identical int8.backends_identical_defaults PROPERTIES
  FIXTURES_REQUIRED vedet_int8_model LABELS "int8;kernels" TIMEOUT 300)

# gtest_discover_tests with the prefix int8., the model fixture, the inputs' environment and
# several labels (set again from an include file: see vedet_discover_gtests).
function(int8_gtests target)
  gtest_discover_tests(${target} TEST_PREFIX int8. DISCOVERY_TIMEOUT 120)
  set(include_file ${CMAKE_CURRENT_BINARY_DIR}/${target}_properties.cmake)
  file(WRITE ${include_file} "if(${target}_TESTS)
  set_tests_properties(\${${target}_TESTS} PROPERTIES LABELS \"int8;unit\"
    FIXTURES_REQUIRED vedet_int8_model ENVIRONMENT \"${INT8_ENV}\" TIMEOUT 300)
endif()
")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${include_file})
endfunction()

add_executable(vedet_int8_loader_tests test_model_loader.cc)
target_link_libraries(vedet_int8_loader_tests PRIVATE vedet_host GTest::gtest_main)
vedet_warnings(vedet_int8_loader_tests)
int8_gtests(vedet_int8_loader_tests)

# Its own binary: it replaces the global allocation functions to count them.
add_executable(vedet_int8_no_alloc_tests test_no_alloc.cc)
target_link_libraries(vedet_int8_no_alloc_tests PRIVATE vedet_host GTest::gtest_main)
vedet_warnings(vedet_int8_no_alloc_tests)
int8_gtests(vedet_int8_no_alloc_tests)

# The C API, compiled as C.
enable_language(C)
add_executable(vedet_c_api_test test_c_api.c)
target_link_libraries(vedet_c_api_test PRIVATE vedet_int8 m)
set_target_properties(vedet_c_api_test PROPERTIES LINKER_LANGUAGE CXX C_STANDARD 11)
add_test(NAME int8.c_api COMMAND vedet_c_api_test)
set_tests_properties(int8.c_api PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  ENVIRONMENT "${INT8_ENV}" LABELS "int8;unit" TIMEOUT 120)

add_test(NAME int8.bad_model_inputs
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/bad_model_inputs.py check
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK})
set_tests_properties(int8.bad_model_inputs PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  LABELS "int8;e2e" TIMEOUT 300)

# ---- libFuzzer target --------------------------------------------------------------------------
# Built by invoking clang++ directly (the project's compiler is usually GCC, which has no
# libFuzzer): the loader and what it links, compiled with -fsanitize=fuzzer-no-link,address,
# undefined, one object per source, linked with -fsanitize=fuzzer.
find_program(VEDET_FUZZ_CLANGXX NAMES clang++ clang++-14 clang++-15 clang++-16)
# Probed until it works (a failure is not cached: installing libclang-rt-dev later is enough).
if(VEDET_FUZZ_CLANGXX AND NOT VEDET_FUZZ_CLANG_WORKS STREQUAL VEDET_FUZZ_CLANGXX)
  set(probe_dir ${CMAKE_CURRENT_BINARY_DIR}/fuzz_probe)
  file(MAKE_DIRECTORY ${probe_dir})
  file(WRITE ${probe_dir}/probe.cc
    "#include <cstddef>\n#include <cstdint>\n"
    "extern \"C\" int LLVMFuzzerTestOneInput(const uint8_t*, size_t) { return 0; }\n")
  execute_process(
    COMMAND ${VEDET_FUZZ_CLANGXX} -fsanitize=fuzzer,address,undefined ${probe_dir}/probe.cc
      -o ${probe_dir}/probe
    RESULT_VARIABLE probe_rc OUTPUT_QUIET ERROR_VARIABLE probe_err)
  if(probe_rc EQUAL 0)
    set(VEDET_FUZZ_CLANG_WORKS ${VEDET_FUZZ_CLANGXX} CACHE INTERNAL "links -fsanitize=fuzzer")
  else()
    string(STRIP "${probe_err}" probe_err)
    message(STATUS "int8 fuzz target: ${VEDET_FUZZ_CLANGXX} cannot link -fsanitize=fuzzer: "
      "${probe_err}")
  endif()
endif()
if(NOT VEDET_FUZZ_CLANGXX OR NOT VEDET_FUZZ_CLANG_WORKS STREQUAL VEDET_FUZZ_CLANGXX)
  message(STATUS "int8 fuzz target: skipped (needs clang++ with libFuzzer: scripts/setup.sh "
    "installs clang and libclang-rt-dev)")
  return()
endif()

set(src ${PROJECT_SOURCE_DIR})
get_target_property(schema_include vedet_schema INTERFACE_INCLUDE_DIRECTORIES)
file(GLOB fuzz_sources CONFIGURE_DEPENDS
  ${src}/runtime/src/common/*.cc
  ${src}/runtime/src/kernels/*.cc
  ${src}/runtime/src/kernels/scalar/*.cc
  ${src}/runtime/src/int8/*.cc
  ${src}/quant/src/runtime/*.cc
  ${src}/quant/src/host/*.cc)
list(APPEND fuzz_sources ${src}/runtime/src/plan/plan_verify.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_model_loader.cc)
# Scalar kernels only (the target is the loader; the SIMD files need their own flags).
set(fuzz_flags -std=c++17 -O2 -g -fno-omit-frame-pointer -fsanitize=address,undefined
  -fno-sanitize-recover=all -DVEDET_SCALAR_KERNELS_ONLY -I${src}/runtime/include
  -I${src}/quant/include)
# The generated schema header and the flatbuffers headers: the build-tree paths of
# $<BUILD_INTERFACE:...>, without the compiler's own system directories.
foreach(dir ${schema_include})
  string(REGEX REPLACE "^\\$<BUILD_INTERFACE:(.*)>$" "\\1" dir "${dir}")
  if(NOT dir MATCHES "^\\$<" AND NOT dir MATCHES "^/usr(/local)?/include/?$")
    list(APPEND fuzz_flags -I${dir})
  endif()
endforeach()

set(fuzz_dir ${CMAKE_CURRENT_BINARY_DIR}/fuzz_objects)
file(MAKE_DIRECTORY ${fuzz_dir})
set(fuzz_objects)
foreach(s ${fuzz_sources})
  file(RELATIVE_PATH rel ${src} ${s})
  string(REPLACE "/" "_" obj ${rel})
  set(obj ${fuzz_dir}/${obj}.o)
  set(extra -fsanitize=fuzzer-no-link)
  if(s MATCHES "/runtime/src/int8/|plan_verify\\.cc$")
    # As in the library: no exceptions, no RTTI.
    list(APPEND extra -fno-exceptions -fno-rtti)
  endif()
  add_custom_command(OUTPUT ${obj}
    COMMAND ${VEDET_FUZZ_CLANGXX} ${fuzz_flags} ${extra} -MD -MF ${obj}.d -c ${s} -o ${obj}
    DEPENDS ${s}
    DEPFILE ${obj}.d
    COMMENT "clang++ (fuzzer, address, undefined): ${rel}"
    VERBATIM)
  list(APPEND fuzz_objects ${obj})
endforeach()
set(fuzz_bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/vedet_fuzz_model_loader)
add_custom_command(OUTPUT ${fuzz_bin}
  COMMAND ${VEDET_FUZZ_CLANGXX} -fsanitize=fuzzer,address,undefined ${fuzz_objects} -pthread
    -o ${fuzz_bin}
  DEPENDS ${fuzz_objects}
  COMMENT "Linking the fuzzer vedet_fuzz_model_loader"
  VERBATIM)
add_custom_target(vedet_fuzz_model_loader ALL DEPENDS ${fuzz_bin})
add_dependencies(vedet_fuzz_model_loader vedet_schema_header)

# A fixed sweep of truncations and byte changes under the sanitizers, then a short fuzzing run
# from the model, a few truncations and the inputs that once crashed the loader
# (fuzz_regressions/, each run first; new inputs go to ${WORK}/fuzz_corpus, emptied by the
# fixture; a crashing input is written to ${WORK}/fuzz_artifacts).
add_test(NAME int8.fuzz_sweep COMMAND ${fuzz_bin})
set_tests_properties(int8.fuzz_sweep PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  ENVIRONMENT "VEDET_FUZZ_SWEEP=${WORK}/tiny.vdet" LABELS "int8;fuzz" TIMEOUT 300)
add_test(NAME int8.fuzz_model_loader
  COMMAND ${fuzz_bin} -max_total_time=20 -runs=200000 -rss_limit_mb=2048 -timeout=20
    -print_final_stats=1 -artifact_prefix=${WORK}/fuzz_artifacts/
    ${WORK}/fuzz_corpus ${WORK}/fuzz_seeds ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_regressions)
set_tests_properties(int8.fuzz_model_loader PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  LABELS "int8;fuzz" TIMEOUT 300)
