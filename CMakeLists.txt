cmake_minimum_required(VERSION 3.22)
project(mneu VERSION 0.1.0 LANGUAGES CXX)

# mneu: mesh-guided neural implicit field editing on the CPU.
# One static library per layer; a layer links only the layers to its left (DESIGN.md):
#   core -> autodiff -> field -> mesh -> octree -> optim -> tools

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(MNEU_NATIVE "Optimise for this machine's CPU (-march=native); OFF for portable binaries" ON)
option(MNEU_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(MNEU_BUILD_TESTS "Build the test suite" ON)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(TBB REQUIRED)
find_package(Threads REQUIRED)
find_package(nanoflann REQUIRED PATHS /usr/share/nanoflann/cmake)
find_package(tinyobjloader REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(PNG REQUIRED)
find_package(ZLIB REQUIRED)
find_package(OpenEXR REQUIRED)

add_library(mneu_options INTERFACE)
target_compile_definitions(mneu_options INTERFACE EIGEN_DONT_PARALLELIZE)
target_compile_options(mneu_options INTERFACE -Wall -Wextra -Wno-unused-parameter)
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  target_compile_options(mneu_options INTERFACE -O3)
endif()
if(MNEU_NATIVE)
  target_compile_options(mneu_options INTERFACE -march=native)
endif()
if(MNEU_SANITIZE)
  target_compile_options(mneu_options INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  target_link_options(mneu_options INTERFACE -fsanitize=address,undefined)
endif()

# mneu_layer(NAME DEPS...): a static library of every .cpp in the folder NAME.
function(mneu_layer name)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${name}/*.cpp)
  if(srcs)
    add_library(mneu_${name} STATIC ${srcs})
  else()
    add_library(mneu_${name} INTERFACE)
  endif()
  get_target_property(type mneu_${name} TYPE)
  if(type STREQUAL "INTERFACE_LIBRARY")
    set(vis INTERFACE)
  else()
    set(vis PUBLIC)
  endif()
  target_include_directories(mneu_${name} ${vis}
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}> $<INSTALL_INTERFACE:include/mneu>)
  target_link_libraries(mneu_${name} ${vis} mneu_options ${ARGN})
endfunction()

mneu_layer(core Eigen3::Eigen TBB::tbb Threads::Threads nlohmann_json::nlohmann_json PNG::PNG ZLIB::ZLIB OpenEXR::OpenEXR)
mneu_layer(autodiff mneu_core)
mneu_layer(field mneu_autodiff)
mneu_layer(mesh mneu_field tinyobjloader::tinyobjloader nanoflann::nanoflann)
mneu_layer(octree mneu_mesh)
mneu_layer(optim mneu_octree)

add_library(mneu INTERFACE)
target_link_libraries(mneu INTERFACE mneu_optim)

# The CLI.
file(GLOB tool_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tools/cli/*.cpp)
add_executable(mneu_cli ${tool_srcs})
set_target_properties(mneu_cli PROPERTIES OUTPUT_NAME mneu)
target_link_libraries(mneu_cli PRIVATE mneu CLI11::CLI11)

if(MNEU_BUILD_TESTS)
  enable_testing()
  find_path(DOCTEST_INCLUDE doctest/doctest.h REQUIRED)
  foreach(layer core autodiff field mesh octree optim tools)
    file(GLOB tsrcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/${layer}/*.cpp)
    if(tsrcs)
      add_executable(test_${layer} ${CMAKE_CURRENT_SOURCE_DIR}/tests/main.cpp ${tsrcs})
      target_include_directories(test_${layer} PRIVATE ${DOCTEST_INCLUDE} ${CMAKE_CURRENT_SOURCE_DIR}/tests)
      target_link_libraries(test_${layer} PRIVATE mneu)
      target_compile_definitions(test_${layer} PRIVATE
        MNEU_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/tests/data"
        MNEU_CLI="$<TARGET_FILE:mneu_cli>")
      add_dependencies(test_${layer} mneu_cli)
      add_test(NAME ${layer} COMMAND test_${layer})
    endif()
  endforeach()
endif()
