add_executable(vedet_unit_tests test_gptq.cc test_geometry.cc test_decode.cc test_thread_pool.cc
  test_float_kernels.cc test_positional_encoding.cc test_inputs.cc test_cpu_features.cc test_output_file.cc
  test_nuscenes.cc test_image_net.cc test_image_int8.cc test_image_resize.cc)
target_link_libraries(vedet_unit_tests PRIVATE vedet_host vedet_float GTest::gtest_main)
target_include_directories(vedet_unit_tests PRIVATE ${PROJECT_SOURCE_DIR}/runtime/float/src
  ${PROJECT_SOURCE_DIR}/runtime/src
  ${PROJECT_SOURCE_DIR}/converter/convert)
target_compile_definitions(vedet_unit_tests PRIVATE VEDET_UNIT_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
vedet_warnings(vedet_unit_tests)
vedet_discover_gtests(vedet_unit_tests LABELS unit arm)
