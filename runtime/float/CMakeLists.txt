# vedet_float: the fp32 path (Eigen). Its kernels are compiled once per instruction set, each
# file with its own flags; select_float_kernels picks one at run time from the CPU's features.
add_library(vedet_float
  src/decoder.cc
  src/image_net.cc
  src/float_kernels_select.cc
  src/float_kernels_generic.cc)
if(NOT VEDET_SIMD_KERNELS)
  target_compile_definitions(vedet_float PRIVATE VEDET_SCALAR_KERNELS_ONLY)
elseif(VEDET_ARCH_X86)
  target_sources(vedet_float PRIVATE src/float_kernels_avx2.cc src/float_kernels_avx512.cc)
  set_source_files_properties(src/float_kernels_avx2.cc PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  set_source_files_properties(src/float_kernels_avx512.cc PROPERTIES
    COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mfma;-mavx2;-Wno-maybe-uninitialized")
  # (GCC 12 reports a false maybe-uninitialized inside its own avx512fintrin.h for Eigen's
  # masked loads; the warning is silenced for this one file.)
endif()
target_include_directories(vedet_float PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# Eigen is header-only and private: kept out of the exported link interface, so that a board
# application linking the float path does not need Eigen installed.
target_link_libraries(vedet_float PUBLIC vedet_core PRIVATE vedet_plan_host $<BUILD_INTERFACE:Eigen3::Eigen>)
vedet_warnings(vedet_float)
install(TARGETS vedet_float EXPORT vedetRuntimeTargets COMPONENT runtime)
