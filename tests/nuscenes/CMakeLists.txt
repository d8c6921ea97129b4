# nuScenes in and out on a fixture dataroot (make_fixture.py): vedet-nuscenes against the
# official composition and past-frame choice (check_prepare.py), vedet-run --manifest against
# one-frame runs and mmdet3d's export, vedet-eval on the submission against the devkit's own
# metric when scripts/setup_devkit.sh has installed it (else that part says it is skipped).
find_program(VEDET_NUSC_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(CMAKE_CROSSCOMPILING OR NOT VEDET_NUSC_PYTHON OR NOT TARGET vedet-nuscenes)
  message(STATUS "nuScenes tests: skipped (cross-compiling, or no /usr/bin/python3)")
  return()
endif()
add_test(NAME nuscenes.end_to_end
  COMMAND ${VEDET_NUSC_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/run.py
    --bin ${CMAKE_BINARY_DIR}/bin --work ${CMAKE_BINARY_DIR}/nuscenes
    --tiny-model ${CMAKE_BINARY_DIR}/int8/tiny.vdet --tiny-case ${CMAKE_BINARY_DIR}/int8/case
    --devkit-python ${CMAKE_BINARY_DIR}/devkit-venv/bin/python)
set_tests_properties(nuscenes.end_to_end PROPERTIES FIXTURES_REQUIRED vedet_int8_model
  LABELS "nuscenes" TIMEOUT 600)
