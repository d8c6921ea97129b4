# Pictures (OpenCV) are a host-side convenience: required on the host, optional when
# cross-compiling (no arm64 OpenCV is needed to build for a board).
if(CMAKE_CROSSCOMPILING)
  find_package(OpenCV QUIET COMPONENTS core imgproc imgcodecs)
else()
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
endif()

# vedet_tool(NAME SOURCE [PICTURES picture sources...]): a tool over vedet_host; the picture
# sources and OpenCV join it when OpenCV is there (VEDET_HAVE_OPENCV).
function(vedet_tool name source)
  cmake_parse_arguments(T "" "" "PICTURES" ${ARGN})
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE vedet_host)
  if(OpenCV_FOUND AND T_PICTURES)
    target_sources(${name} PRIVATE ${T_PICTURES})
    target_link_libraries(${name} PRIVATE opencv_core opencv_imgproc opencv_imgcodecs)
    target_include_directories(${name} SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
    target_compile_definitions(${name} PRIVATE VEDET_HAVE_OPENCV=1)
  endif()
  vedet_warnings(${name})
  install(TARGETS ${name})
endfunction()

vedet_tool(vedet-run vedet_run.cc PICTURES bev_picture.cc camera_picture.cc)
vedet_tool(vedet-convert vedet_convert.cc PICTURES bev_picture.cc camera_picture.cc)
vedet_tool(vedet-drift vedet_drift.cc PICTURES bev_picture.cc camera_picture.cc drift_plot.cc)

vedet_tool(vedet-eval vedet_eval.cc)
vedet_tool(vedet-nuscenes vedet_nuscenes.cc)

if(VEDET_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_executable(vedet-bench vedet_bench.cc bench/int8_bench.cc bench/peak.cc)
  # The peak loops: one file per instruction set, each with its own flags (ARM: per-function
  # target attributes over the armv8-a baseline).
  if(VEDET_ARCH_X86)
    target_sources(vedet-bench PRIVATE bench/peak_avx2.cc bench/peak_avxvnni.cc bench/peak_avx512vnni.cc)
    set_source_files_properties(bench/peak_avx2.cc PROPERTIES COMPILE_OPTIONS "-mavx2")
    set_source_files_properties(bench/peak_avxvnni.cc PROPERTIES COMPILE_OPTIONS "-mavx2;-mavxvnni")
    set_source_files_properties(bench/peak_avx512vnni.cc PROPERTIES
      COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512vnni")
  elseif(VEDET_ARCH_ARM64)
    target_sources(vedet-bench PRIVATE bench/peak_arm.cc)
  endif()
  target_link_libraries(vedet-bench PRIVATE vedet_host benchmark::benchmark)
  # The image backbone's benchmarks quantise it (converter/convert/image_quant.h).
  target_include_directories(vedet-bench PRIVATE ${PROJECT_SOURCE_DIR}/runtime/src)
  target_compile_definitions(vedet-bench PRIVATE VEDET_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")
  vedet_warnings(vedet-bench)
  install(TARGETS vedet-bench)
  # A measurement of the int8 image backbone against the float path (not installed).
  if(OpenCV_FOUND)
    add_executable(vedet-image-int8-study bench/image_int8_study.cc)
    target_link_libraries(vedet-image-int8-study PRIVATE vedet_host opencv_core opencv_imgcodecs)
    target_include_directories(vedet-image-int8-study PRIVATE ${PROJECT_SOURCE_DIR}/runtime/src
      ${PROJECT_SOURCE_DIR}/converter)
    target_include_directories(vedet-image-int8-study SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
    vedet_warnings(vedet-image-int8-study)
  endif()
endif()
