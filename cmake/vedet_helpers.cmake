# Warning flags shared by every target of the project.
function(vedet_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow -Wnon-virtual-dtor
    -Wcast-align -Wunused -Woverloaded-virtual)
  if(VEDET_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
