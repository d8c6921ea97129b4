# The Python module `vedet` (pybind11 from Debian's pybind11-dev, for Debian's /usr/bin/python3):
# the native part _vedet and the package vedet/__init__.py with the typed, documented API.
# Importable from the build tree (PYTHONPATH=build/python) and installed into the interpreter's
# dist-packages under the install prefix (component host).
# Not in sanitizer builds either: an instrumented extension cannot load into Debian's
# uninstrumented interpreter (the sanitizer runtime must come first).
if(CMAKE_CROSSCOMPILING OR VEDET_SANITIZE)
  return()
endif()
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)  # the python3 first on PATH may be another interpreter
endif()
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.10 CONFIG QUIET)
if(NOT pybind11_FOUND)
  message(STATUS "Python module: skipped (no pybind11; scripts/setup.sh installs pybind11-dev)")
  return()
endif()
set(VEDET_PY_DIR ${CMAKE_BINARY_DIR}/python/vedet)
# NO_EXTRAS: no link-time optimisation (the bindings are thin; the build stays fast).
pybind11_add_module(_vedet NO_EXTRAS vedet_module.cc)
target_link_libraries(_vedet PRIVATE vedet_host)
set_target_properties(_vedet PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${VEDET_PY_DIR})
vedet_warnings(_vedet)
add_custom_command(TARGET _vedet POST_BUILD
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/vedet/__init__.py
    ${VEDET_PY_DIR}/__init__.py
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/vedet/py.typed
    ${VEDET_PY_DIR}/py.typed
  VERBATIM)
# Debian's layout: PREFIX/lib/python3.X/dist-packages is on the interpreter's path for the
# prefixes /usr and /usr/local; elsewhere (e.g. /opt/vedet) add it to PYTHONPATH.
set(VEDET_PY_SITE lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/dist-packages)
install(TARGETS _vedet LIBRARY DESTINATION ${VEDET_PY_SITE}/vedet COMPONENT host)
install(FILES vedet/__init__.py vedet/py.typed DESTINATION ${VEDET_PY_SITE}/vedet COMPONENT host)
set(VEDET_PYTHON_MODULE_DIR ${CMAKE_BINARY_DIR}/python PARENT_SCOPE)
