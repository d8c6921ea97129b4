# A C-only project (no C++ compiler enabled) using an installed vedet-rt: libvedet.so through
# find_package(vedet COMPONENTS runtime) and the target vedet::vedet.
cmake_minimum_required(VERSION 3.25)
project(vedet_c_consumer LANGUAGES C)
find_package(vedet REQUIRED COMPONENTS runtime)
add_executable(detect detect.c)
target_link_libraries(detect PRIVATE vedet::vedet)
set_target_properties(detect PROPERTIES C_STANDARD 11)
