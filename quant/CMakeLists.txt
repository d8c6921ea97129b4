# vedet_quant: the normative integer math of the int8 path (quant/README.md).
# No dependencies beyond the C++17 standard library.
#
#   src/runtime/  integer-only code used while running a frame (plus the inline functions of
#                 the headers): no floating point, no allocation, no exceptions.
#   src/host/     host-side builders (converter, calibration): may use double and std::vector.
include(CheckCXXCompilerFlag)

set(VEDET_QUANT_RUNTIME_SOURCES
  src/runtime/tables.cc
  src/runtime/fixed_recip.cc
  src/runtime/layernorm.cc
  src/runtime/softmax.cc
  src/runtime/lut.cc)
set(VEDET_QUANT_BOUNDARY_SOURCES
  src/boundary/quantize.cc)
set(VEDET_QUANT_HOST_SOURCES
  src/host/layernorm_prepare.cc
  src/host/softmax_prepare.cc
  src/host/lut_build.cc
  src/host/calibration.cc)

# vedet_quant: what a board links (the run-time math and the float/integer boundary).
add_library(vedet_quant STATIC ${VEDET_QUANT_RUNTIME_SOURCES} ${VEDET_QUANT_BOUNDARY_SOURCES})
target_include_directories(vedet_quant PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(vedet_quant PUBLIC cxx_std_17)
vedet_warnings(vedet_quant)
install(TARGETS vedet_quant EXPORT vedetRuntimeTargets COMPONENT runtime)
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT runtime)

# vedet_quant_host: the converter's builders (LayerNorm, softmax and table preparation) and
# calibration.
add_library(vedet_quant_host STATIC ${VEDET_QUANT_HOST_SOURCES})
target_link_libraries(vedet_quant_host PUBLIC vedet_quant)
vedet_warnings(vedet_quant_host)
install(TARGETS vedet_quant_host EXPORT vedetHostTargets COMPONENT host)

# ---- compile checks (part of the default build, nothing links them; at -O0: the check is
# what compiles, and -O0 never folds a floating-point operation away) ----
# (Not in sanitizer builds: they check the ordinary compile, and clang rejects <cmath> under
# -mgeneral-regs-only on x86.)
if(NOT VEDET_SANITIZE)
  # 1. The whole library builds without exceptions and RTTI.
  add_library(vedet_quant_noexcept_check OBJECT
    ${VEDET_QUANT_RUNTIME_SOURCES} ${VEDET_QUANT_BOUNDARY_SOURCES} ${VEDET_QUANT_HOST_SOURCES})
  target_include_directories(vedet_quant_noexcept_check PRIVATE
    ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_compile_options(vedet_quant_noexcept_check PRIVATE -fno-exceptions -fno-rtti -O0)
  vedet_warnings(vedet_quant_noexcept_check)

  # 2. The run-time sources and every inline run-time function of the headers contain no
  #    floating point: -mgeneral-regs-only (GCC >= 7 on x86-64, GCC/Clang on aarch64) makes any
  #    floating-point operation a compile error.
  add_library(vedet_quant_integer_only_check OBJECT
    ${VEDET_QUANT_RUNTIME_SOURCES} src/check/runtime_headers.cc)
  target_include_directories(vedet_quant_integer_only_check PRIVATE
    ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_compile_options(vedet_quant_integer_only_check PRIVATE -fno-exceptions -fno-rtti -O0)
  check_cxx_compiler_flag(-mgeneral-regs-only VEDET_QUANT_HAS_GENERAL_REGS_ONLY)
  if(VEDET_QUANT_HAS_GENERAL_REGS_ONLY)
    target_compile_options(vedet_quant_integer_only_check PRIVATE -mgeneral-regs-only)
  else()
    message(STATUS "vedet_quant: -mgeneral-regs-only unsupported, integer-only check reduced to "
      "-fno-exceptions -fno-rtti")
  endif()
  vedet_warnings(vedet_quant_integer_only_check)
endif()
