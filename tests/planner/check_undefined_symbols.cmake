# cmake -DNM=<nm> -DOBJECTS=<objects> -P check_undefined_symbols.cmake
# Fails if the objects reference the heap, exception throwing or RTTI.
cmake_minimum_required(VERSION 3.25)
set(forbidden
  malloc calloc realloc free aligned_alloc posix_memalign
  __cxa_allocate_exception __cxa_throw __cxa_rethrow __gxx_personality_v0)
# operator new/delete in every form, typeinfo and typeinfo names.
set(forbidden_patterns "^_Znw" "^_Zna" "^_Zdl" "^_Zda" "^_ZTI" "^_ZTS")
foreach(object IN LISTS OBJECTS)
  execute_process(COMMAND ${NM} -u ${object} OUTPUT_VARIABLE undefined RESULT_VARIABLE status)
  if(NOT status EQUAL 0)
    message(FATAL_ERROR "${NM} -u ${object} failed")
  endif()
  string(REPLACE "\n" ";" lines "${undefined}")
  foreach(line IN LISTS lines)
    string(REGEX REPLACE "^.*[ \t]" "" symbol "${line}")  # "   U name" -> "name"
    if(symbol STREQUAL "")
      continue()
    endif()
    if(symbol IN_LIST forbidden)
      message(FATAL_ERROR "${object} references ${symbol}")
    endif()
    foreach(pattern IN LISTS forbidden_patterns)
      if(symbol MATCHES "${pattern}")
        message(FATAL_ERROR "${object} references ${symbol}")
      endif()
    endforeach()
  endforeach()
  message(STATUS "${object}: no heap, throw or RTTI references")
endforeach()
