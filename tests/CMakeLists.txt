include(GoogleTest)
add_subdirectory(checkpoint)
add_subdirectory(quant)
add_subdirectory(planner)
# The SIMD kernel tests are not repeated in sanitizer builds (their page guards and canaries
# already catch out-of-bounds access, and under ASan they would take most of the time budget).
if(NOT VEDET_SANITIZE)
  add_subdirectory(kernels)
endif()
add_subdirectory(schema)
add_subdirectory(unit)
add_subdirectory(e2e)
add_subdirectory(int8)
add_subdirectory(eval)
add_subdirectory(fuzz)
add_subdirectory(nuscenes)

# The installed package from outside the tree: the host library, a runtime-only C++ program
# (no Eigen, nlohmann-json or libzip), and C programs on libvedet.so through CMake and
# pkg-config, on the int8 tests' tiny model (their detections equal vedet-run's).
if(NOT CMAKE_CROSSCOMPILING AND TARGET vedet-run)
  add_test(NAME install.find_package
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install/run.sh ${CMAKE_BINARY_DIR}
      ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/install_test ${CMAKE_BINARY_DIR}/int8/tiny.vdet
      ${CMAKE_BINARY_DIR}/int8/case)
  set_tests_properties(install.find_package PROPERTIES LABELS "install"
    FIXTURES_REQUIRED vedet_int8_model)
endif()

# The Python module (python/) against the tools, on the int8 tests' tiny model.
if(VEDET_PYTHON_MODULE_DIR)
  add_test(NAME python.module
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/test_vedet.py
      --bin ${CMAKE_BINARY_DIR}/bin --fixture ${CMAKE_BINARY_DIR}/int8 --work ${CMAKE_BINARY_DIR}/python_test)
  set_tests_properties(python.module PROPERTIES LABELS "python"
    FIXTURES_REQUIRED vedet_int8_model
    ENVIRONMENT "PYTHONPATH=${VEDET_PYTHON_MODULE_DIR};VEDET_MANIFEST_CASE=${CMAKE_BINARY_DIR}/nuscenes"
    DEPENDS nuscenes.end_to_end)
endif()
