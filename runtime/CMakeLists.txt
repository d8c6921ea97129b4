# vedet_core: what both paths share and what a board needs (no Eigen, no JSON, no OpenCV):
# configuration and rig geometry, detection decode, CPU features, the worker pool.
add_library(vedet_core
  src/common/config.cc
  src/common/rig.cc
  src/common/geometry.cc
  src/common/decode.cc
  src/common/cpu_features.cc
  src/common/thread_pool.cc
  src/kernels/pack.cc
  src/kernels/scalar/gemm_scalar.cc)
target_include_directories(vedet_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(vedet_core PUBLIC vedet_quant Threads::Threads)
vedet_warnings(vedet_core)
install(TARGETS vedet_core EXPORT vedetTargets)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/src/plan/sources.cmake)
  include(src/plan/sources.cmake)
endif()

add_subdirectory(float)
