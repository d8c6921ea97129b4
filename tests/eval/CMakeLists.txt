# vedet-eval: the metric on hand-computed cases, the tool's exit codes and messages, and a
# numpy re-implementation of the nuScenes devkit's accumulate/calc_ap/calc_tp on random data.
add_executable(vedet_eval_tests test_eval.cc)
target_link_libraries(vedet_eval_tests PRIVATE vedet_host GTest::gtest_main)
vedet_warnings(vedet_eval_tests)
gtest_discover_tests(vedet_eval_tests DISCOVERY_TIMEOUT 300 PROPERTIES LABELS eval)

if(CMAKE_CROSSCOMPILING OR NOT TARGET vedet-eval OR NOT EXISTS /usr/bin/python3)
  return()
endif()
add_test(NAME eval.tool_bad_inputs
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/tool_bad_inputs.py
    $<TARGET_FILE:vedet-eval> ${CMAKE_CURRENT_BINARY_DIR}/tool_work)
set_tests_properties(eval.tool_bad_inputs PROPERTIES LABELS eval)
add_test(NAME eval.devkit_crosscheck
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/devkit_crosscheck.py
    $<TARGET_FILE:vedet-eval> ${CMAKE_CURRENT_BINARY_DIR}/crosscheck_work)
set_tests_properties(eval.devkit_crosscheck PROPERTIES LABELS eval)
