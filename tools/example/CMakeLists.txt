# An application of the installed mneu package (tools/test_install.sh builds it; see CMakeLists.txt,
# "Installation"):  cmake -S tools/example -B ex -DCMAKE_PREFIX_PATH=<prefix> && cmake --build ex
cmake_minimum_required(VERSION 3.22)
project(mneu_example LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_package(mneu 0.1 REQUIRED)
add_executable(mneu_example main.cpp)
target_link_libraries(mneu_example PRIVATE mneu::mneu)
