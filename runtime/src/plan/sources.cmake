# The arena planner (included from runtime/CMakeLists.txt). plan_verify.cc runs on the board on
# untrusted model data and is part of vedet_core: built without exceptions and RTTI, so that
# nothing in it can throw. plan_arena.cc places buffers for the converter and for the float
# image network (which plans its activations at construction), reports through vedet::Error,
# and is the library vedet_plan_host (installed with the runtime, as the float path needs it).
target_sources(vedet_core PRIVATE ${CMAKE_CURRENT_LIST_DIR}/plan_verify.cc)
add_library(vedet_plan_host STATIC ${CMAKE_CURRENT_LIST_DIR}/plan_arena.cc)
target_link_libraries(vedet_plan_host PUBLIC vedet_core)
vedet_warnings(vedet_plan_host)
install(TARGETS vedet_plan_host EXPORT vedetRuntimeTargets COMPONENT runtime)
# The int8 image backbone and neck (runtime/src/int8/image_net_int8.h): plans its activations
# at construction, like the float image network; not yet part of the model file.
add_library(vedet_image_int8 STATIC ${CMAKE_CURRENT_LIST_DIR}/../int8/image_net_int8.cc)
target_link_libraries(vedet_image_int8 PUBLIC vedet_plan_host vedet_core)
vedet_warnings(vedet_image_int8)
install(TARGETS vedet_image_int8 EXPORT vedetRuntimeTargets COMPONENT runtime)
set_source_files_properties(${CMAKE_CURRENT_LIST_DIR}/plan_verify.cc
  PROPERTIES COMPILE_OPTIONS "-fno-exceptions;-fno-rtti")
