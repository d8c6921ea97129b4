add_executable(vedet_kernel_tests test_gemm_scalar.cc test_int8_kernels.cc test_kernel_tables.cc
  test_image_ops.cc)
target_link_libraries(vedet_kernel_tests PRIVATE vedet_core vedet_quant_host GTest::gtest_main)
vedet_warnings(vedet_kernel_tests)
vedet_discover_gtests(vedet_kernel_tests LABELS kernels arm)

# Bit-exactness of each SIMD backend against the scalar kernels.
include(x86_gemm.cmake OPTIONAL)
include(x86_attention.cmake OPTIONAL)
include(arm.cmake OPTIONAL)
