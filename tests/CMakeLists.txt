include(GoogleTest)
add_subdirectory(checkpoint)
add_subdirectory(unit)
add_subdirectory(e2e)
