cmake_minimum_required(VERSION 3.25)
project(skill_server VERSION 0.1.0 LANGUAGES CXX)

option(SKILL_BUILD_TESTS "Build the test suite" ON)
option(SKILL_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(SKILL_ENABLE_ASAN "Build with AddressSanitizer and UBSan" OFF)
option(SKILL_FUZZ "Build the libFuzzer targets in fuzz/ (clang only; see fuzz/run.sh)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# Project-wide settings live on one interface target that every project target links,
# so that nothing is set directory-wide.
add_library(skill_options INTERFACE)
add_library(skill::options ALIAS skill_options)
target_compile_features(skill_options INTERFACE cxx_std_17)
target_compile_options(skill_options INTERFACE -Wall -Wextra -Wpedantic)
# A program records only the shared libraries it calls: start-up cost is paid per library loaded.
target_link_options(skill_options INTERFACE -Wl,--as-needed)
if(SKILL_ENABLE_ASAN)
  target_compile_options(skill_options INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer)
  target_link_options(skill_options INTERFACE -fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Protobuf REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(spdlog REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core calib3d imgproc imgcodecs features2d flann videoio)
# MuJoCo 2.2.2 (physics mode of scara-sim). Its CMake config names /usr/include/libqhull_r, which only
# libqhull-dev provides (deploy/setup.sh installs it).
find_package(mujoco REQUIRED)

include(GNUInstallDirs)
add_subdirectory(cli)
add_subdirectory(core)
add_subdirectory(learning)
add_subdirectory(vision)
add_subdirectory(robot)
add_subdirectory(planning)
add_subdirectory(proto)
add_subdirectory(codec)
add_subdirectory(storage)
add_subdirectory(sim)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(deploy)
if(SKILL_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
# The libFuzzer programs (SKILL_FUZZ), or else each fuzz target's regression mode as a ctest entry.
if(SKILL_FUZZ OR SKILL_BUILD_TESTS)
  add_subdirectory(fuzz)
endif()

if(SKILL_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
