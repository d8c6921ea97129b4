# The arena planner (included from runtime/CMakeLists.txt). plan_verify.cc runs on the board on
# untrusted model data and plan_arena.cc plans the int8 image network when a model is loaded:
# both are part of vedet_core, built without exceptions and RTTI, so that nothing in them can
# throw. plan_arena_host.cc is plan_arena, the throwing form for the converter and the float
# image network: the library vedet_plan_host (installed with the runtime, as the float path
# needs it).
target_sources(vedet_core PRIVATE ${CMAKE_CURRENT_LIST_DIR}/plan_verify.cc
  ${CMAKE_CURRENT_LIST_DIR}/plan_arena.cc ${CMAKE_CURRENT_LIST_DIR}/../int8/image_net_int8.cc)
add_library(vedet_plan_host STATIC ${CMAKE_CURRENT_LIST_DIR}/plan_arena_host.cc)
target_link_libraries(vedet_plan_host PUBLIC vedet_core)
vedet_warnings(vedet_plan_host)
install(TARGETS vedet_plan_host EXPORT vedetRuntimeTargets COMPONENT runtime)
# The int8 image backbone and neck (runtime/src/int8/image_net_int8.h): its runner is part of
# vedet_core (the session runs it from a model file); Int8ImageNet, the runner with its own
# parameters and memory for the converter and the tools, is this library.
add_library(vedet_image_int8 STATIC ${CMAKE_CURRENT_LIST_DIR}/../int8/int8_image_net.cc)
target_link_libraries(vedet_image_int8 PUBLIC vedet_plan_host vedet_core)
vedet_warnings(vedet_image_int8)
install(TARGETS vedet_image_int8 EXPORT vedetRuntimeTargets COMPONENT runtime)
set_source_files_properties(${CMAKE_CURRENT_LIST_DIR}/plan_verify.cc
  ${CMAKE_CURRENT_LIST_DIR}/plan_arena.cc ${CMAKE_CURRENT_LIST_DIR}/../int8/image_net_int8.cc
  PROPERTIES COMPILE_OPTIONS "-fno-exceptions;-fno-rtti")
