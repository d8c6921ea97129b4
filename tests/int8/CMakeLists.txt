# int8 model loading on untrusted bytes, the session's input checks, no allocation in run(), and
# a libFuzzer target for Model::load. Host only: the model is made by the PyTorch reference
# (Debian's /usr/bin/python3) and the build's vedet-convert.
#
#   int8.make_model         fixture: the tiny 2-frame case converted into ${WORK}/tiny.vdet,
#                           a second case on another rig, the fuzzer's seed corpus
#   int8.<Suite>.<Test>     test_model_loader.cc, test_no_alloc.cc (GoogleTest)
#   int8.bad_model_inputs   vedet-run --model on bad model files and inputs
# The loader's fuzzer is tests/fuzz/fuzz_model_loader.cc (the sanitizer build).
find_program(VEDET_INT8_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(CMAKE_CROSSCOMPILING OR NOT VEDET_INT8_PYTHON OR NOT TARGET vedet-convert OR NOT TARGET vedet-run)
  message(STATUS "int8 model tests: skipped (cross-compiling, no /usr/bin/python3 or no tools)")
  return()
endif()

set(WORK ${CMAKE_BINARY_DIR}/int8)
set(INT8_ENV "VEDET_INT8_MODEL=${WORK}/tiny.vdet;VEDET_INT8_CASE=${WORK}/case;VEDET_INT8_IMAGES_MODEL=${WORK}/images.vdet")

add_test(NAME int8.make_model
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/bad_model_inputs.py make
    --vedet-convert $<TARGET_FILE:vedet-convert> --work ${WORK})
set_tests_properties(int8.make_model PROPERTIES FIXTURES_SETUP vedet_int8_model
  LABELS "int8" TIMEOUT 300)

# Every backend the CPU runs against the scalar kernels on the whole model (1 and 2 threads):
# the fixture with every int16 group and smoothing, the one with the converter's defaults, and
# the defaults with --qk-bits 8.
add_test(NAME int8.backends_identical
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/backends_identical.py
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK})
add_test(NAME int8.backends_identical_defaults
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/backends_identical.py
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK} --model tiny_defaults.vdet)
add_test(NAME int8.backends_identical_qk8
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/backends_identical.py
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK} --model tiny_qk8.vdet)
# The synthetic model from camera images (its int8 backbone and neck too): the dumps of the
# decoder and the detections.
add_test(NAME int8.backends_identical_images
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/backends_identical.py
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK} --model images.vdet
    --images-dir ${WORK}/images_frame)
set_tests_properties(int8.backends_identical int8.backends_identical_defaults
  int8.backends_identical_qk8 int8.backends_identical_images PROPERTIES
  FIXTURES_REQUIRED vedet_int8_model LABELS "int8;kernels" TIMEOUT 300)

# gtest_discover_tests with the prefix int8., the model fixture, the inputs' environment and
# several labels (set again from an include file: see vedet_discover_gtests).
function(int8_gtests target)
  gtest_discover_tests(${target} TEST_PREFIX int8. DISCOVERY_TIMEOUT 120)
  set(include_file ${CMAKE_CURRENT_BINARY_DIR}/${target}_properties.cmake)
  file(WRITE ${include_file} "if(${target}_TESTS)
  set_tests_properties(\${${target}_TESTS} PROPERTIES LABELS \"int8;unit\"
    FIXTURES_REQUIRED vedet_int8_model ENVIRONMENT \"${INT8_ENV}\" TIMEOUT 300)
  # The 10,000-frame run (about a minute on 2 threads) starts early, not at the tail.
  foreach(t \${${target}_TESTS})
    if(t MATCHES \"LongRun\")
      set_tests_properties(\${t} PROPERTIES COST 60)
    endif()
  endforeach()
endif()
")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${include_file})
endfunction()

add_executable(vedet_int8_loader_tests test_model_loader.cc)
target_link_libraries(vedet_int8_loader_tests PRIVATE vedet_host GTest::gtest_main)
vedet_warnings(vedet_int8_loader_tests)
int8_gtests(vedet_int8_loader_tests)

# A model with an image network: the loader's checks of it, the session's camera-image entry.
add_executable(vedet_int8_image_tests test_image_session.cc)
target_link_libraries(vedet_int8_image_tests PRIVATE vedet_host GTest::gtest_main)
target_include_directories(vedet_int8_image_tests PRIVATE ${PROJECT_SOURCE_DIR}/runtime/src)
vedet_warnings(vedet_int8_image_tests)
int8_gtests(vedet_int8_image_tests)

# Its own binary: it replaces the global allocation functions to count them.
# (Not in sanitizer builds, whose runtimes own malloc.)
if(NOT VEDET_SANITIZE)
  add_executable(vedet_int8_no_alloc_tests test_no_alloc.cc)
  target_link_libraries(vedet_int8_no_alloc_tests PRIVATE vedet_host GTest::gtest_main)
  vedet_warnings(vedet_int8_no_alloc_tests)
  int8_gtests(vedet_int8_no_alloc_tests)
endif()

# The C API, compiled as C.
enable_language(C)
add_executable(vedet_c_api_test test_c_api.c)
target_link_libraries(vedet_c_api_test PRIVATE vedet_int8 m)
set_target_properties(vedet_c_api_test PROPERTIES LINKER_LANGUAGE CXX C_STANDARD 11)
add_test(NAME int8.c_api COMMAND vedet_c_api_test)
set_tests_properties(int8.c_api PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  ENVIRONMENT "${INT8_ENV}" LABELS "int8;unit" TIMEOUT 300)

add_test(NAME int8.bad_model_inputs
  COMMAND ${VEDET_INT8_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/bad_model_inputs.py check
    --vedet-run $<TARGET_FILE:vedet-run> --work ${WORK})
set_tests_properties(int8.bad_model_inputs PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  LABELS "int8;e2e" TIMEOUT 300)

# Several sessions of one model on different threads (the thread-safety contract); also run
# under ThreadSanitizer by scripts/test_sanitizers.sh.
# Links only the runtime; the ThreadSanitizer build adds the thread pool's tests to it.
add_executable(vedet_int8_concurrency_tests test_concurrent_sessions.cc)
if(VEDET_SANITIZE MATCHES "thread")
  target_sources(vedet_int8_concurrency_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/test_thread_pool.cc)
endif()
target_link_libraries(vedet_int8_concurrency_tests PRIVATE vedet_int8 GTest::gtest_main)
vedet_warnings(vedet_int8_concurrency_tests)
int8_gtests(vedet_int8_concurrency_tests)
