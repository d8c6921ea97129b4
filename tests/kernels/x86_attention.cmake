# Bit-exactness of the x86 SIMD attention kernels (runtime/src/kernels/x86/attention_*.cc)
# against the scalar reference. Backends the CPU lacks are skipped at run time.
if(VEDET_ARCH_X86)
  add_executable(vedet_attention_x86_tests test_attention_x86.cc)
  target_link_libraries(vedet_attention_x86_tests PRIVATE vedet_core vedet_quant_host GTest::gtest_main)
  vedet_warnings(vedet_attention_x86_tests)
  vedet_discover_gtests(vedet_attention_x86_tests LABELS kernels)
endif()
