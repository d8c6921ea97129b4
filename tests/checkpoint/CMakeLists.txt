# Checkpoint reader tests. The fixtures (torch.save files, safetensors files, damaged and
# hostile variants, and the expected values) are written by make_fixtures.py with torch, so
# what the tests expect comes from torch, never from the reader under test.
set(VEDET_TORCH_PYTHON /usr/bin/python3 CACHE FILEPATH "Python interpreter with torch and numpy (test fixtures)")

set(checkpoint_fixture_dir ${CMAKE_CURRENT_BINARY_DIR}/fixtures)
add_custom_command(
  OUTPUT ${checkpoint_fixture_dir}/manifest.json
  COMMAND ${VEDET_TORCH_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/make_fixtures.py ${checkpoint_fixture_dir}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/make_fixtures.py
  COMMENT "Writing checkpoint test fixtures with torch"
  VERBATIM)
add_custom_target(vedet_checkpoint_fixtures DEPENDS ${checkpoint_fixture_dir}/manifest.json)

add_executable(vedet_checkpoint_tests
  checkpoint_test.cc
  checkpoint_fuzz_test.cc
  fixtures.cc)
target_link_libraries(vedet_checkpoint_tests PRIVATE
  vedet_host GTest::gtest_main nlohmann_json::nlohmann_json libzip::zip)
target_compile_definitions(vedet_checkpoint_tests PRIVATE
  VEDET_CHECKPOINT_FIXTURES="${checkpoint_fixture_dir}")
add_dependencies(vedet_checkpoint_tests vedet_checkpoint_fixtures)
if(COMMAND vedet_warnings)
  vedet_warnings(vedet_checkpoint_tests)
endif()
# PRE_TEST: the test list comes from the manifest, which can change without a relink.
gtest_discover_tests(vedet_checkpoint_tests
  DISCOVERY_MODE PRE_TEST
  PROPERTIES LABELS checkpoint)
