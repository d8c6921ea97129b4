# Bit-exactness of the x86 SIMD GEMMs, residual add and LayerNorm against the scalar kernels (included from
# tests/kernels/CMakeLists.txt). Only on x86: the kernels exist only there.
if(VEDET_ARCH_X86)
  add_executable(vedet_gemm_x86_tests test_gemm_x86.cc test_layernorm_kernels.cc)
  target_link_libraries(vedet_gemm_x86_tests PRIVATE vedet_core vedet_quant_host GTest::gtest_main)
  vedet_warnings(vedet_gemm_x86_tests)
  vedet_discover_gtests(vedet_gemm_x86_tests LABELS kernels)
endif()
