add_executable(vedet-run vedet_run.cc)
target_link_libraries(vedet-run PRIVATE vedet_host)
vedet_warnings(vedet-run)
install(TARGETS vedet-run)
