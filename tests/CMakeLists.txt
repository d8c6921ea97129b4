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

if(NOT CMAKE_CROSSCOMPILING)
  add_test(NAME install.find_package
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install/run.sh ${CMAKE_BINARY_DIR}
      ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/install_test)
  set_tests_properties(install.find_package PROPERTIES LABELS "install")
endif()
