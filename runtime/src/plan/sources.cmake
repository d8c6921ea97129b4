# The arena planner, compiled into vedet_core (included from runtime/CMakeLists.txt).
# plan_verify.cc runs on the board on untrusted model data: it is built without exceptions and
# RTTI, so that nothing in it can throw. plan_arena.cc is host-side and reports through
# vedet::Error.
target_sources(vedet_core PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/plan_arena.cc
  ${CMAKE_CURRENT_LIST_DIR}/plan_verify.cc)
set_source_files_properties(${CMAKE_CURRENT_LIST_DIR}/plan_verify.cc
  PROPERTIES COMPILE_OPTIONS "-fno-exceptions;-fno-rtti")
