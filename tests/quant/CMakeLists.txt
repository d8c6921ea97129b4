# quant tests: exhaustive / randomized checks of the normative integer math (quant/) against
# independent double-precision or exact-integer references. Run: ctest -L quant

add_executable(vedet_quant_tests
  test_requant.cc
  test_fixed_exp.cc
  test_fixed_recip.cc
  test_layernorm.cc
  test_gelu_lut.cc
  test_softmax.cc
  test_calibration.cc
  test_tables.cc)
target_link_libraries(vedet_quant_tests PRIVATE vedet_quant_host GTest::gtest_main)
vedet_warnings(vedet_quant_tests)
vedet_discover_gtests(vedet_quant_tests LABELS unit arm quant)

# Its own binary: it replaces the global operator new/delete to count allocations (not in
# sanitizer builds, whose runtimes own the allocator).
if(NOT VEDET_SANITIZE)
  add_executable(vedet_quant_no_alloc_tests test_no_alloc.cc)
  target_link_libraries(vedet_quant_no_alloc_tests PRIVATE vedet_quant_host GTest::gtest_main)
  vedet_warnings(vedet_quant_no_alloc_tests)
  vedet_discover_gtests(vedet_quant_no_alloc_tests LABELS unit arm quant)
endif()

# The run-time objects (compiled -fno-exceptions -fno-rtti [-mgeneral-regs-only] by
# quant/CMakeLists.txt) reference no allocator, throw, typeinfo or libm function.
if(TARGET vedet_quant_integer_only_check)  # not in sanitizer builds
  add_test(NAME quant.runtime_objects_no_heap_throw_rtti_libm
    COMMAND ${CMAKE_COMMAND} -DNM=${CMAKE_NM}
      "-DOBJECTS=$<TARGET_OBJECTS:vedet_quant_integer_only_check>"
      -DFORBID_LIBM=ON -P ${PROJECT_SOURCE_DIR}/cmake/check_undefined_symbols.cmake)
  set_tests_properties(quant.runtime_objects_no_heap_throw_rtti_libm PROPERTIES
    LABELS "unit;arm;quant")
endif()

# Exhaustive sweeps (about 95 s natively, far longer under qemu): always built, run by hand
# (bin/vedet_quant_exhaustive) or registered with -DVEDET_QUANT_EXHAUSTIVE_TESTS=ON under the
# label "exhaustive" (not "quant": ctest -L is a regex, and scripts/test.sh runs every test).
add_executable(vedet_quant_exhaustive exhaustive_main.cc)
target_link_libraries(vedet_quant_exhaustive PRIVATE vedet_quant_host)
vedet_warnings(vedet_quant_exhaustive)
option(VEDET_QUANT_EXHAUSTIVE_TESTS "Register the exhaustive quant sweeps as a ctest test" OFF)
if(VEDET_QUANT_EXHAUSTIVE_TESTS)
  add_test(NAME quant.exhaustive COMMAND vedet_quant_exhaustive)
  set_tests_properties(quant.exhaustive PROPERTIES LABELS "exhaustive" TIMEOUT 7200)
endif()
