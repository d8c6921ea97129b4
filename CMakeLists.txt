cmake_minimum_required(VERSION 3.25)
project(vedet VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(VEDET_BUILD_TOOLS "Build the command-line tools" ON)
option(VEDET_BUILD_TESTS "Build the tests" ON)
option(VEDET_BUILD_BENCH "Build vedet-bench (Google Benchmark)" ON)
option(VEDET_WERROR "Treat warnings as errors" OFF)
# Sanitizer builds (scripts/test_sanitizers.sh): every target compiled and linked with
# -fsanitize=VEDET_SANITIZE (address,undefined or thread). VEDET_FUZZ adds the libFuzzer
# targets of tests/fuzz (clang with libclang-rt-dev; every object gets -fsanitize=fuzzer-no-link
# for coverage).
set(VEDET_SANITIZE "" CACHE STRING "Sanitizers for every target, e.g. address,undefined or thread")
option(VEDET_FUZZ "Build the libFuzzer targets (clang)" OFF)
# OFF: only the scalar int8 kernels and the generic float kernels (the sanitizer builds, where
# the SIMD files would take most of the build time; the kernel tests check them byte for byte
# against the scalar ones in the ordinary builds).
option(VEDET_SIMD_KERNELS "Compile the SIMD kernels" ON)
if(VEDET_SANITIZE)
  add_compile_options(-fsanitize=${VEDET_SANITIZE} -fno-sanitize-recover=all
    -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=${VEDET_SANITIZE})
endif()
if(VEDET_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "VEDET_FUZZ needs clang (-DCMAKE_CXX_COMPILER=clang++)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

include(GNUInstallDirs)
include(cmake/vedet_helpers.cmake)

# ---- processor: which ISA variants can be compiled here ----
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(VEDET_ARCH_X86 ON)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64|ARM64)$")
  set(VEDET_ARCH_ARM64 ON)
endif()

# ---- dependencies (Debian 12 packages) ----
find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(libzip REQUIRED)

if(VEDET_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
endif()

add_subdirectory(converter/schema)
add_subdirectory(quant)
add_subdirectory(runtime)
add_subdirectory(converter)
if(VEDET_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
option(VEDET_BUILD_PYTHON "The Python module (pybind11; host builds only)" ON)
if(VEDET_BUILD_PYTHON)
  add_subdirectory(python)
endif()
if(VEDET_BUILD_TESTS)
  add_subdirectory(tests)
endif()

# ---- install and package config ----
include(CMakePackageConfigHelpers)
# Two components: runtime (what a board links: vedet_int8, vedet_core, vedet_quant, the float
# path, and libvedet.so with the C API; nothing beyond the C++ standard library and threads)
# and host (converter, checkpoint readers, calibration, evaluation: Eigen, nlohmann-json and
# libzip). find_package(vedet) without COMPONENTS loads both.
install(EXPORT vedetRuntimeTargets NAMESPACE vedet:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/vedet
  COMPONENT runtime)
install(EXPORT vedetHostTargets NAMESPACE vedet:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/vedet
  COMPONENT host)
configure_package_config_file(cmake/vedetConfig.cmake.in
  ${CMAKE_BINARY_DIR}/vedetConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/vedet)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/vedetConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/vedetConfig.cmake ${CMAKE_BINARY_DIR}/vedetConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/vedet COMPONENT runtime)
install(DIRECTORY runtime/include/ runtime/float/include/
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT runtime)
install(DIRECTORY converter/include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT host)
# pkg-config for C programs linking libvedet.so (prefix relative to the .pc file: relocatable).
configure_file(cmake/vedet.pc.in ${CMAKE_BINARY_DIR}/vedet.pc @ONLY)
install(FILES ${CMAKE_BINARY_DIR}/vedet.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig
  COMPONENT runtime)
