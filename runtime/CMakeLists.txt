# vedet_core: what both paths share and what a board needs (no Eigen, no JSON, no OpenCV):
# configuration and rig geometry, detection decode, CPU features, the worker pool.
add_library(vedet_core
  src/common/config.cc
  src/common/rig.cc
  src/common/image_graph.cc
  src/common/image_resize.cc
  src/common/geometry.cc
  src/common/decode.cc
  src/common/cpu_features.cc
  src/common/thread_pool.cc
  src/kernels/pack.cc
  src/kernels/scalar/gemm_scalar.cc
  src/kernels/scalar/attention_scalar.cc
  src/kernels/scalar/elementwise_scalar.cc
  src/kernels/select.cc
  src/int8/layout.cc
  src/int8/schedule.cc
  src/int8/image_ops.cc
  src/common/version.cc)
target_include_directories(vedet_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# The version: the project's, and the git commit, refreshed at every build.
set(VEDET_GIT_HASH_HEADER ${CMAKE_CURRENT_BINARY_DIR}/generated/vedet_git_hash.h)
# Written once now (every target compiling version.cc finds it) and refreshed at each build.
execute_process(COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${VEDET_GIT_HASH_HEADER}
  -P ${PROJECT_SOURCE_DIR}/cmake/version.cmake)
add_custom_target(vedet_git_hash
  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${VEDET_GIT_HASH_HEADER}
    -P ${PROJECT_SOURCE_DIR}/cmake/version.cmake
  BYPRODUCTS ${VEDET_GIT_HASH_HEADER} VERBATIM)
add_dependencies(vedet_core vedet_git_hash)
# The camera-image resize computes its fixed-point coefficients in double: no fused
# multiply-adds, so that every target rounds them alike (byte-identical prepared images).
set_source_files_properties(src/common/image_resize.cc PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
set_source_files_properties(src/common/version.cc PROPERTIES
  COMPILE_DEFINITIONS "VEDET_VERSION=\"${PROJECT_VERSION}\""
  INCLUDE_DIRECTORIES ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(vedet_core PUBLIC vedet_quant Threads::Threads)
vedet_warnings(vedet_core)
install(TARGETS vedet_core EXPORT vedetRuntimeTargets COMPONENT runtime)

# SIMD int8 kernels: one translation unit per instruction set, each with its own flags (set in
# these files); nothing else is compiled with them.
if(NOT VEDET_SIMD_KERNELS)
  # Sanitizer builds: the scalar reference kernels only (every int8 run goes through them).
  target_compile_definitions(vedet_core PRIVATE VEDET_SCALAR_KERNELS_ONLY)
elseif(VEDET_ARCH_X86)
  include(src/kernels/x86/gemm.cmake OPTIONAL)
  include(src/kernels/x86/attention.cmake OPTIONAL)
elseif(VEDET_ARCH_ARM64)
  include(src/kernels/arm/kernels.cmake OPTIONAL)
endif()

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/src/plan/sources.cmake)
  include(src/plan/sources.cmake)
endif()

# vedet_int8: the int8 runtime (model view, session). Built without exceptions and RTTI: it
# reports every failure as a value and can be linked into code built that way.
add_library(vedet_int8
  src/int8/model.cc
  src/int8/session.cc
  src/c_api/vedet_c.cc)
target_link_libraries(vedet_int8 PUBLIC vedet_core vedet_schema)
target_compile_options(vedet_int8 PRIVATE -fno-exceptions -fno-rtti)
vedet_warnings(vedet_int8)
install(TARGETS vedet_int8 EXPORT vedetRuntimeTargets COMPONENT runtime)

# libvedet.so: the C API as a shared library for C programs (pkg-config vedet, or
# find_package(vedet COMPONENTS runtime) and vedet::vedet). The whole int8 runtime is linked in;
# the version script exports the vedet_* C functions and nothing else.
add_library(vedet SHARED src/c_api/vedet_c_shared.c)
target_link_libraries(vedet PRIVATE $<LINK_LIBRARY:WHOLE_ARCHIVE,vedet_int8>)
target_include_directories(vedet PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_options(vedet PRIVATE
  -Wl,--version-script=${CMAKE_CURRENT_SOURCE_DIR}/src/c_api/vedet_c.map)
if(NOT VEDET_SANITIZE AND NOT VEDET_FUZZ)  # (sanitizer runtimes resolve at program load)
  target_link_options(vedet PRIVATE -Wl,--no-undefined)
endif()
set_target_properties(vedet PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/c_api/vedet_c.map LINKER_LANGUAGE CXX)
install(TARGETS vedet EXPORT vedetRuntimeTargets COMPONENT runtime)

# Compile check: everything a board runs (vedet_core without the host-side planner, and the
# int8 runtime) builds with -fno-exceptions -fno-rtti. Not repeated in sanitizer builds.
# Compiled at -O0: the check is what compiles, and the optimised objects are vedet_core's
# (the AVX-512 VNNI GEMM alone takes 40 s at -O3 and 5 s at -O0).
if(NOT VEDET_SANITIZE)
  get_target_property(vedet_core_sources vedet_core SOURCES)
  add_library(vedet_runtime_noexcept_check OBJECT ${vedet_core_sources} src/int8/model.cc
    src/int8/session.cc src/c_api/vedet_c.cc)
  target_link_libraries(vedet_runtime_noexcept_check PRIVATE vedet_quant vedet_schema
    Threads::Threads)
  target_include_directories(vedet_runtime_noexcept_check PRIVATE include)
  add_dependencies(vedet_runtime_noexcept_check vedet_git_hash)
  target_compile_options(vedet_runtime_noexcept_check PRIVATE -fno-exceptions -fno-rtti -O0)
  vedet_warnings(vedet_runtime_noexcept_check)
endif()

add_subdirectory(float)
