# Bit-exactness of the aarch64 SIMD kernels (neon, dotprod, i8mm) against the scalar kernels.
# Runs under qemu-aarch64 in the cross build (QEMU_CPU picks the core; backends the core lacks
# are skipped). Inert on other processors.
if(VEDET_ARCH_ARM64)
  add_executable(vedet_kernels_arm_tests test_kernels_arm.cc test_layernorm_kernels.cc)
  target_link_libraries(vedet_kernels_arm_tests PRIVATE vedet_core vedet_quant_host GTest::gtest_main)
  vedet_warnings(vedet_kernels_arm_tests)
  vedet_discover_gtests(vedet_kernels_arm_tests LABELS kernels arm)
endif()
