add_executable(vedet_kernel_tests test_gemm_scalar.cc test_int8_kernels.cc test_kernel_tables.cc
  test_image_ops.cc)
target_link_libraries(vedet_kernel_tests PRIVATE vedet_core vedet_quant_host GTest::gtest_main)
vedet_warnings(vedet_kernel_tests)
vedet_discover_gtests(vedet_kernel_tests LABELS kernels arm)

# Bit-exactness of each SIMD backend against the scalar kernels.
include(x86_gemm.cmake OPTIONAL)
include(x86_attention.cmake OPTIONAL)
include(arm.cmake OPTIONAL)

# The instruction-set units export only their own entry points (no weak symbols a linker could
# share between units compiled with different flags): isa_linkage.py on the static libraries.
find_program(VEDET_KERNELS_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(VEDET_SIMD_KERNELS AND VEDET_KERNELS_PYTHON AND CMAKE_NM)
  add_test(NAME kernels.isa_units_linkage
    COMMAND ${VEDET_KERNELS_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/isa_linkage.py --nm ${CMAKE_NM}
      $<TARGET_FILE:vedet_core> $<TARGET_FILE:vedet_image_int8>)
  set_tests_properties(kernels.isa_units_linkage PROPERTIES LABELS "kernels;arm")
endif()
