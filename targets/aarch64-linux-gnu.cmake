# CMake toolchain file for aarch64 Linux boards, cross-compiled on a Debian x86-64 host:
#   cmake -S . -B build-aarch64 -DCMAKE_TOOLCHAIN_FILE=targets/aarch64-linux-gnu.cmake
# Compilers: Debian's g++-aarch64-linux-gnu. Libraries: the arm64 multiarch packages
# (libzip-dev:arm64, libgtest-dev:arm64); Eigen and nlohmann-json are header-only and come
# from the host's packages. ctest runs the tests under qemu-aarch64 (CMAKE_CROSSCOMPILING_EMULATOR).
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)

# The baseline every armv8 core runs (Cortex-A53 included); faster kernels are selected at run
# time from HWCAP, never assumed at compile time.
set(CMAKE_C_FLAGS_INIT "-march=armv8-a")
set(CMAKE_CXX_FLAGS_INIT "-march=armv8-a")

# Search target libraries in the arm64 multiarch locations, programs on the host.
set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu /usr/lib/aarch64-linux-gnu)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY BOTH)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE BOTH)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)
set(CMAKE_PREFIX_PATH /usr/lib/aarch64-linux-gnu/cmake /usr/share/cmake /usr/share/eigen3/cmake)

# Run target binaries (tests, gtest discovery) under user-mode emulation, through the runner
# that pins the sysroot and its glibc (targets/qemu-aarch64-run says why). QEMU_CPU picks the
# emulated core (max: dotprod and i8mm; cortex-a76: dotprod; cortex-a53: plain NEON).
set(CMAKE_CROSSCOMPILING_EMULATOR ${CMAKE_CURRENT_LIST_DIR}/qemu-aarch64-run)
