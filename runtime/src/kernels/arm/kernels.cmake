# aarch64 SIMD int8 kernels (neon, dotprod, i8mm), included from runtime/CMakeLists.txt inside
# elseif(VEDET_ARCH_ARM64). Every file is compiled with the baseline flags of the toolchain
# (-march=armv8-a): the dotprod and i8mm functions select their instructions with
# __attribute__((target(...))) on their own bodies, so nothing else in these objects needs more
# than armv8.0 (no LSE atomics, no sdot outside the dotprod functions).
target_sources(vedet_core PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/backends_arm.cc
  ${CMAKE_CURRENT_LIST_DIR}/epilogue_neon.cc
  ${CMAKE_CURRENT_LIST_DIR}/gemm_neon.cc
  ${CMAKE_CURRENT_LIST_DIR}/attention_neon.cc
  ${CMAKE_CURRENT_LIST_DIR}/elementwise_neon.cc
  ${CMAKE_CURRENT_LIST_DIR}/gemm_dotprod.cc
  ${CMAKE_CURRENT_LIST_DIR}/attention_dotprod.cc
  ${CMAKE_CURRENT_LIST_DIR}/gemm_i8mm.cc)
