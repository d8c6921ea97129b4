# A project outside the tree that uses an installed vedet-rt through find_package.
cmake_minimum_required(VERSION 3.25)
project(vedet_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(vedet REQUIRED)
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE vedet::vedet_host)
