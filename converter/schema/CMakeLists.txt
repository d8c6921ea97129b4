# The model format: converter/schema/vedet.fbs compiled by flatc into a header that the
# converter (writer) and the runtime (zero-copy reader + Verifier) include. The flatbuffers
# runtime used here is header-only, so the cross build needs only the host's flatc and headers.
if(CMAKE_CROSSCOMPILING)
  find_program(VEDET_FLATC flatc REQUIRED)
  find_path(VEDET_FLATBUFFERS_INCLUDE flatbuffers/flatbuffers.h PATHS /usr/include
    NO_CMAKE_FIND_ROOT_PATH REQUIRED)
else()
  find_package(FlatBuffers REQUIRED)
  set(VEDET_FLATC $<TARGET_FILE:flatbuffers::flatc>)
  get_target_property(VEDET_FLATBUFFERS_INCLUDE flatbuffers::flatbuffers
    INTERFACE_INCLUDE_DIRECTORIES)
endif()

set(schema_out ${CMAKE_CURRENT_BINARY_DIR}/include/vedet/schema)
add_custom_command(
  OUTPUT ${schema_out}/vedet_generated.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${schema_out}
  COMMAND ${VEDET_FLATC} --cpp --scoped-enums -o ${schema_out}
    ${CMAKE_CURRENT_SOURCE_DIR}/vedet.fbs
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/vedet.fbs
  COMMENT "flatc: the vedet model schema"
  VERBATIM)
add_custom_target(vedet_schema_header DEPENDS ${schema_out}/vedet_generated.h)

add_library(vedet_schema INTERFACE)
add_dependencies(vedet_schema vedet_schema_header)
target_include_directories(vedet_schema INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_include_directories(vedet_schema SYSTEM INTERFACE
  $<BUILD_INTERFACE:${VEDET_FLATBUFFERS_INCLUDE}>)
# Tensor payloads are 64-byte aligned in the file (ForceVectorAlignment(..., 64)): above the
# flatbuffers default limit of 32, which its builder asserts in builds with assertions on. Every
# user of the schema sees the same limit.
target_compile_definitions(vedet_schema INTERFACE FLATBUFFERS_MAX_ALIGNMENT=64)
install(TARGETS vedet_schema EXPORT vedetRuntimeTargets COMPONENT runtime)
install(FILES ${schema_out}/vedet_generated.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/vedet/schema
  COMPONENT runtime)
