# Host-side input library: model configuration, rig, motion, .npy, checkpoint readers,
# and the mapping of a checkpoint's keys onto the float path's weights.
add_library(vedet_host
  io/config_json.cc
  io/rig_json.cc
  io/motion_json.cc
  io/npy.cc
  io/tensor_map.cc
  io/decoder_weights.cc
  io/detections_json.cc
  io/float_job.cc)
add_subdirectory(checkpoint)
target_include_directories(vedet_host PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(vedet_host PUBLIC vedet_float
  PRIVATE nlohmann_json::nlohmann_json libzip::zip)
vedet_warnings(vedet_host)
install(TARGETS vedet_host EXPORT vedetTargets)
include(eval/sources.cmake)
