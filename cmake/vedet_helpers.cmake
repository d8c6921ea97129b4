# Warning flags shared by every target of the project.
function(vedet_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow -Wnon-virtual-dtor
    -Wcast-align -Wunused -Woverloaded-virtual)
  if(VEDET_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# gtest_discover_tests with several labels. gtest_discover_tests keeps only the first label of
# a list-valued property (CMake issue 17812), so the labels are set again from a ctest include
# file that runs after the discovered tests are defined (their names are in <target>_TESTS).
#   vedet_discover_gtests(target LABELS a b c [TIMEOUT seconds])
function(vedet_discover_gtests target)
  cmake_parse_arguments(ARG "" "TIMEOUT" "LABELS" ${ARGN})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  gtest_discover_tests(${target} DISCOVERY_TIMEOUT ${ARG_TIMEOUT})
  set(include_file ${CMAKE_CURRENT_BINARY_DIR}/${target}_labels.cmake)
  file(WRITE ${include_file} "if(${target}_TESTS)
  set_tests_properties(\${${target}_TESTS} PROPERTIES LABELS \"${ARG_LABELS}\")
endif()
")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${include_file})
endfunction()
