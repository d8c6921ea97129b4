# Host-side input library: model configuration, rig, motion, .npy, checkpoint readers,
# and the mapping of a checkpoint's keys onto the float path's weights.
add_library(vedet_host
  io/json_util.cc
  io/config_json.cc
  io/rig_json.cc
  io/motion_json.cc
  io/npy.cc
  io/tensor_map.cc
  io/decoder_weights.cc
  io/image_weights.cc
  io/detections_json.cc
  io/float_job.cc
  io/int8_job.cc
  io/output_file.cc
  io/manifest_json.cc
  nuscenes/tables.cc
  nuscenes/submission.cc
  convert/convert.cc
  convert/model_writer.cc
  convert/gptq.cc
  convert/image_quant.cc
  drift/drift.cc)
add_subdirectory(checkpoint)
target_include_directories(vedet_host PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(vedet_host PUBLIC vedet_float vedet_int8 vedet_quant_host vedet_plan_host
  vedet_image_int8
  PRIVATE nlohmann_json::nlohmann_json libzip::zip Eigen3::Eigen)
# The converter writes weights in the kernels' packing (runtime/src/kernels/gemm.h).
target_include_directories(vedet_host PRIVATE ${PROJECT_SOURCE_DIR}/runtime/src)
vedet_warnings(vedet_host)
install(TARGETS vedet_host EXPORT vedetHostTargets COMPONENT host)
include(eval/sources.cmake)
