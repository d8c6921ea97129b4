# A board application in C++ using only the runtime component of an installed vedet-rt: the
# static int8 runtime (vedet::vedet_int8), without Eigen, nlohmann-json or libzip (run.sh
# configures it with those packages disabled).
cmake_minimum_required(VERSION 3.25)
project(vedet_runtime_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(vedet REQUIRED COMPONENTS runtime)
add_executable(detect_cpp main.cc)
target_link_libraries(detect_cpp PRIVATE vedet::vedet_int8)
