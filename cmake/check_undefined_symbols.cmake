# cmake -DNM=<nm> -DOBJECTS=<objects> [-DFORBID_LIBM=ON] -P check_undefined_symbols.cmake
# Fails if the objects reference the heap, exception throwing or RTTI (and, with FORBID_LIBM,
# the floating-point math library): run-time code compiled -fno-exceptions -fno-rtti is
# checked at the symbol level.
cmake_minimum_required(VERSION 3.25)
set(forbidden
  malloc calloc realloc free aligned_alloc posix_memalign
  __cxa_allocate_exception __cxa_throw __cxa_rethrow __gxx_personality_v0)
if(FORBID_LIBM)
  list(APPEND forbidden
    exp exp2 log log2 pow sqrt erf frexp ldexp floor exp2f expf logf sqrtf floorf)
endif()
# operator new/delete in every form, typeinfo and typeinfo names.
set(forbidden_patterns "^_Znw" "^_Zna" "^_Zdl" "^_Zda" "^_ZTI" "^_ZTS")
if(NOT OBJECTS)
  message(FATAL_ERROR "no objects given")
endif()
foreach(object IN LISTS OBJECTS)
  execute_process(COMMAND ${NM} -u ${object} OUTPUT_VARIABLE undefined RESULT_VARIABLE status)
  if(NOT status EQUAL 0)
    message(FATAL_ERROR "${NM} -u ${object} failed")
  endif()
  string(REPLACE "\n" ";" lines "${undefined}")
  foreach(line IN LISTS lines)
    string(REGEX REPLACE "^.*[ \t]" "" symbol "${line}")  # "   U name" -> "name"
    string(REGEX REPLACE "@.*$" "" symbol "${symbol}")    # drop symbol versions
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
