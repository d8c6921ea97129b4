# Arena planner tests: plan_arena (hand, random and decoder-like schedules), verify_arena_plan
# (rejections, no heap use) and the no-exceptions build of the runtime half.

add_executable(vedet_planner_tests
  test_decoder_plan.cc
  test_plan_arena.cc
  test_verify_arena_plan.cc
  transformer_schedule.cc)
target_link_libraries(vedet_planner_tests PRIVATE vedet_plan_host GTest::gtest_main)
vedet_warnings(vedet_planner_tests)
vedet_discover_gtests(vedet_planner_tests LABELS unit arm planner)

# Its own binary: it replaces the global operator new/delete to count allocations.
add_executable(vedet_planner_no_heap_tests test_verify_no_heap.cc)
target_link_libraries(vedet_planner_no_heap_tests PRIVATE vedet_plan_host GTest::gtest_main)
vedet_warnings(vedet_planner_no_heap_tests)
vedet_discover_gtests(vedet_planner_no_heap_tests LABELS unit arm planner)

# The runtime half of the planner compiled on its own the way a board build would: without
# exceptions and RTTI. The object must then reference no allocator, no throw and no typeinfo.
add_library(vedet_plan_verify_nothrow OBJECT
  ${PROJECT_SOURCE_DIR}/runtime/src/plan/plan_verify.cc)
target_include_directories(vedet_plan_verify_nothrow PRIVATE
  ${PROJECT_SOURCE_DIR}/runtime/include)
target_compile_options(vedet_plan_verify_nothrow PRIVATE -fno-exceptions -fno-rtti)
vedet_warnings(vedet_plan_verify_nothrow)
add_test(NAME planner.verify_object_has_no_heap_or_throw
  COMMAND ${CMAKE_COMMAND} -DNM=${CMAKE_NM}
    "-DOBJECTS=$<TARGET_OBJECTS:vedet_plan_verify_nothrow>"
    -P ${PROJECT_SOURCE_DIR}/cmake/check_undefined_symbols.cmake)
set_tests_properties(planner.verify_object_has_no_heap_or_throw PROPERTIES
  LABELS "unit;arm;planner")
