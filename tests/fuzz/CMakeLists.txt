# libFuzzer targets, one per untrusted input (VEDET_FUZZ=ON: the clang sanitizer build of
# scripts/test_sanitizers.sh, where every object also carries AddressSanitizer and UBSan).
# Each runs in the test command through run_fuzz.sh: its committed regression inputs
# (regressions/<name>/) first, then a fixed number of runs from its committed seeds
# (corpus/<name>/, written by make_seeds.py) with its dictionary (dict/). scripts/fuzz_campaign.sh
# runs the same targets for hours; docs/reliability.md records the campaigns.
if(NOT VEDET_FUZZ)
  return()
endif()

set(FUZZ_RIG ${PROJECT_SOURCE_DIR}/models/rigs/nuscenes-scene0061-small.json)
set(FUZZ_WORK ${CMAKE_CURRENT_BINARY_DIR}/work)
set(VEDET_FUZZ_TEST_RUNS 20000 CACHE STRING "libFuzzer -runs of each fuzz test in the test command")

# vedet_fuzz_target(NAME SOURCE [SOURCES more...] LIBS... [SEEDS dir...] [FIXTURE name]
#                   [ENV var=value] [RUNS n])   RUNS: instead of VEDET_FUZZ_TEST_RUNS (slow inputs)
function(vedet_fuzz_target name source)
  cmake_parse_arguments(F "" "FIXTURE;RUNS" "SOURCES;LIBS;SEEDS;ENV" ${ARGN})
  if(NOT F_RUNS)
    set(F_RUNS ${VEDET_FUZZ_TEST_RUNS})
  endif()
  set(exe vedet_fuzz_${name})
  add_executable(${exe} ${source} ${F_SOURCES})
  target_link_libraries(${exe} PRIVATE ${F_LIBS})
  target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(${exe} PRIVATE VEDET_FUZZ_RIG="${FUZZ_RIG}")
  set(extra)
  if(F_SEEDS)
    set(extra -- ${F_SEEDS})
  endif()
  add_test(NAME fuzz.${name}
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.sh $<TARGET_FILE:${exe}> ${name}
      ${FUZZ_WORK}/${name} -runs=${F_RUNS} -seed=1 ${extra})
  set_tests_properties(fuzz.${name} PROPERTIES LABELS "fuzz" TIMEOUT 600)
  if(F_FIXTURE)
    set_tests_properties(fuzz.${name} PROPERTIES FIXTURES_REQUIRED ${F_FIXTURE})
  endif()
  if(F_ENV)
    set_tests_properties(fuzz.${name} PROPERTIES ENVIRONMENT "${F_ENV}")
  endif()
endfunction()

vedet_fuzz_target(npy fuzz_npy.cc LIBS vedet_host)
vedet_fuzz_target(config fuzz_config.cc LIBS vedet_host)
vedet_fuzz_target(rig fuzz_rig.cc LIBS vedet_host)
vedet_fuzz_target(motion fuzz_motion.cc LIBS vedet_host)
vedet_fuzz_target(eval_json fuzz_eval_json.cc LIBS vedet_host)
vedet_fuzz_target(manifest fuzz_manifest.cc LIBS vedet_host)
# Six tables of tens of kilobytes per input: about 7 ms each under the sanitizers.
vedet_fuzz_target(nuscenes_tables fuzz_nuscenes_tables.cc LIBS vedet_host RUNS 3000)
vedet_fuzz_target(safetensors fuzz_safetensors.cc LIBS vedet_host)
vedet_fuzz_target(torch_zip fuzz_torch_zip.cc LIBS vedet_host)
# The pickle machine fed directly (inside a valid zip): about 600 inputs per second under the
# sanitizers, so 5,000 runs in the test command (cov 1,474 after 20,000, torch_zip's 958).
vedet_fuzz_target(torch_pickle fuzz_torch_pickle.cc LIBS vedet_host RUNS 5000)
# The model loader's seeds: the int8 fixture's tiny model and a few truncations of it
# (tests/int8/bad_model_inputs.py make).
vedet_fuzz_target(model_loader fuzz_model_loader.cc LIBS vedet_int8
  SEEDS ${CMAKE_BINARY_DIR}/int8/fuzz_seeds FIXTURE vedet_int8_model)
# The fixed sweep of truncations and byte changes of the tiny model under the sanitizers.
add_test(NAME fuzz.model_loader_sweep COMMAND vedet_fuzz_model_loader)
set_tests_properties(fuzz.model_loader_sweep PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  ENVIRONMENT "VEDET_FUZZ_SWEEP=${CMAKE_BINARY_DIR}/int8/tiny.vdet" LABELS "fuzz" TIMEOUT 600)
# The same over the model with an image network (the synthetic model, images.vdet), every 32nd
# byte outside the tensor payload (every byte: about 8 minutes under the sanitizers).
add_test(NAME fuzz.model_loader_sweep_images COMMAND vedet_fuzz_model_loader)
set_tests_properties(fuzz.model_loader_sweep_images PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  ENVIRONMENT "VEDET_FUZZ_SWEEP=${CMAKE_BINARY_DIR}/int8/images.vdet;VEDET_FUZZ_SWEEP_EVERY=32"
  LABELS "fuzz" TIMEOUT 600)
find_package(OpenCV QUIET COMPONENTS core imgproc imgcodecs)
if(OpenCV_FOUND)
  vedet_fuzz_target(camera_image fuzz_camera_image.cc
    SOURCES ${PROJECT_SOURCE_DIR}/tools/camera_picture.cc ${PROJECT_SOURCE_DIR}/tools/bev_picture.cc
    LIBS vedet_host opencv_core opencv_imgproc opencv_imgcodecs)
  target_include_directories(vedet_fuzz_camera_image SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  # The decoders' stderr stays open under the fuzzer: a crash inside one must be reported.
  target_compile_definitions(vedet_fuzz_camera_image PRIVATE VEDET_FUZZING=1)
endif()
