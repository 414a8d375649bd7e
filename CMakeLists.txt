cmake_minimum_required(VERSION 3.22)
project(mneu VERSION 0.1.0 LANGUAGES CXX)

# mneu: mesh-guided neural implicit field editing on the CPU.
# One static library per layer; a layer links only the layers to its left (README "Layout"):
#   core -> autodiff -> mesh -> octree -> field -> extract -> optim -> tools
# mesh and octree are geometry that never touches a field; extract is the mesh work that needs one.
# Every header is included as <mneu/LAYER/NAME.hpp>, inside the tree as by a user of the installed
# package: the build tree's include/mneu/LAYER are links to the layer folders.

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
option(MNEU_FUZZ "Build the libFuzzer targets of tests/fuzz (needs clang; tools/fuzz.sh)" OFF)
# A unity build compiles each target's sources in batches of MNEU_UNITY_BATCH files, so the headers
# (Eigen, nlohmann-json, CLI11, doctest) and the templates they share are compiled once per batch. On 2
# cores, compile CPU time of a clean build: gcc Release 1200 s one file at a time, 529 s in batches;
# clang with the sanitizers (six suites and the fuzz targets) 904 s, 568 s. CI builds both. OFF
# rebuilds only the file touched, when editing. So that batches compile, file-local names in a target's
# sources must not collide (the CLI's commands and each test file use named namespaces for that).
option(MNEU_UNITY_BUILD "Compile each target's sources in batches (unity build)" ON)
set(MNEU_UNITY_BATCH 8 CACHE STRING "source files per unity batch")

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
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)  # `mneu view`'s server (libcpp-httplib-dev)

add_library(mneu_options INTERFACE)
# Eigen's alignment is part of the ABI of mneu's headers (fixed-size members such as ModelConfig's
# scale_mat, and how Eigen allocates and frees heap arrays), and by default it follows the instruction
# set (16 bytes for SSE, 32 for AVX, 64 for AVX-512). Fixing both bounds at 64 (Eigen's documented knobs
# EIGEN_MAX_ALIGN_BYTES and EIGEN_MAX_STATIC_ALIGN_BYTES) gives the same layout for any -march, so a
# program built with its own flags links a native mneu safely; on AVX-512 it is Eigen's own choice, so
# the native build computes exactly what it did before. Exported with the package.
target_compile_definitions(mneu_options INTERFACE EIGEN_DONT_PARALLELIZE EIGEN_MAX_ALIGN_BYTES=64
                           EIGEN_MAX_STATIC_ALIGN_BYTES=64)
# Warnings, -O3 and -march=native are this build's own (BUILD_INTERFACE): a project using the installed
# package keeps its flags (tools/test_install.sh builds the example without -march=native).
target_compile_options(mneu_options INTERFACE
  "$<BUILD_INTERFACE:-Wall;-Wextra;-Wno-unused-parameter;$<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>>")
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  target_compile_options(mneu_options INTERFACE $<BUILD_INTERFACE:-O3>)
endif()
if(MNEU_NATIVE)
  target_compile_options(mneu_options INTERFACE $<BUILD_INTERFACE:-march=native>)
endif()
if(MNEU_SANITIZE OR MNEU_FUZZ)
  # -O1 after the build type's -O3: sanitized code stays debuggable and the suite fast enough for CI
  # (tools/test_sanitize.sh). Every UB report is fatal, so a clean run means no report at all.
  set(MNEU_SANITIZE_OPT "-O1" CACHE STRING "optimisation level of the sanitizer build")
  target_compile_options(mneu_options INTERFACE ${MNEU_SANITIZE_OPT} -g1 -fsanitize=address,undefined -fno-omit-frame-pointer
                         -fno-sanitize-recover=undefined)
  target_link_options(mneu_options INTERFACE -fsanitize=address,undefined)
endif()
if(MNEU_SANITIZE OR MNEU_FUZZ)
  # The GEMM micro-kernel (autodiff/kernel.cpp) is compiled without instrumentation and at -O3: at -O1 its
  # register accumulators become an instrumented stack array and every network evaluation runs 30x
  # slower than Release, which made the instrumented suites far too slow for CI. Its reads and writes are
  # checked in every build by tests/autodiff/test_kernel.cpp (guard values around each block it is given);
  # everything that calls it stays instrumented.
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/autodiff/kernel.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON
                              COMPILE_OPTIONS "-O3;-fno-sanitize=all")
endif()
if(MNEU_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "MNEU_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  # Coverage instrumentation for every layer; the fuzz executables link libFuzzer's main.
  target_compile_options(mneu_options INTERFACE -fsanitize=fuzzer-no-link)
endif()

# gcc's -Wsubobject-linkage takes a source file included by a unity batch for a header, and warns where a
# class keeps a member of a type from that file's anonymous namespace (each file is still compiled once).
if(MNEU_UNITY_BUILD AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(mneu_options INTERFACE $<BUILD_INTERFACE:-Wno-subobject-linkage>)
endif()
function(mneu_unity target)
  if(MNEU_UNITY_BUILD)
    set_target_properties(${target} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${MNEU_UNITY_BATCH})
  endif()
endfunction()

set(mneu_layers core autodiff mesh octree field extract optim)
set(MNEU_INCLUDE_ROOT ${CMAKE_BINARY_DIR}/include)
file(MAKE_DIRECTORY ${MNEU_INCLUDE_ROOT}/mneu)
foreach(layer ${mneu_layers})
  if(NOT EXISTS ${MNEU_INCLUDE_ROOT}/mneu/${layer})
    file(CREATE_LINK ${CMAKE_CURRENT_SOURCE_DIR}/${layer} ${MNEU_INCLUDE_ROOT}/mneu/${layer} SYMBOLIC)
  endif()
endforeach()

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
    $<BUILD_INTERFACE:${MNEU_INCLUDE_ROOT}> $<INSTALL_INTERFACE:include>)
  target_link_libraries(mneu_${name} ${vis} mneu_options ${ARGN})
  mneu_unity(mneu_${name})
endfunction()

mneu_layer(core Eigen3::Eigen TBB::tbb Threads::Threads nlohmann_json::nlohmann_json PNG::PNG ZLIB::ZLIB OpenEXR::OpenEXR)
mneu_layer(autodiff mneu_core)
mneu_layer(mesh mneu_autodiff tinyobjloader::tinyobjloader nanoflann::nanoflann)
mneu_layer(octree mneu_mesh)
mneu_layer(field mneu_octree)
mneu_layer(extract mneu_field)
mneu_layer(optim mneu_extract)

add_library(mneu INTERFACE)
target_link_libraries(mneu INTERFACE mneu_optim)

# libFuzzer targets: one executable per reader (tests/fuzz/fuzz_<name>.cpp).
if(MNEU_FUZZ)
  file(GLOB fuzz_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/fuzz/fuzz_*.cpp)
  foreach(src ${fuzz_srcs})
    get_filename_component(fname ${src} NAME_WE)
    add_executable(${fname} ${src})
    # Each target links only the layer its reader lives in (core readers build first).
    if(fname MATCHES "^fuzz_(ply|obj)$")
      target_link_libraries(${fname} PRIVATE mneu_mesh)
    elseif(fname MATCHES "^fuzz_(pth|json|safetensors)$")
      target_link_libraries(${fname} PRIVATE mneu_field)
    else()
      target_link_libraries(${fname} PRIVATE mneu_core)
    endif()
    target_link_options(${fname} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()

# The CLI; the benchmarks (`mneu bench ...`) are compiled into it from their own folder.
file(GLOB tool_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tools/cli/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/tools/bench/*.cpp)
add_executable(mneu_cli ${tool_srcs})
set_target_properties(mneu_cli PROPERTIES OUTPUT_NAME mneu)
mneu_unity(mneu_cli)
target_link_libraries(mneu_cli PRIVATE mneu CLI11::CLI11)
# `mneu view`'s page (tools/view/), embedded in the binary; three.js is read at run time from Debian's
# libjs-three. httplib's compile definitions (pkg-config) must match the library's.
set(view_assets index.html viewer.js viewer.css)
set(view_assets_cpp ${CMAKE_BINARY_DIR}/generated/view_assets.cpp)
list(TRANSFORM view_assets PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/tools/view/ OUTPUT_VARIABLE view_asset_paths)
list(JOIN view_assets "|" view_assets_arg)
add_custom_command(OUTPUT ${view_assets_cpp}
  COMMAND ${CMAKE_COMMAND} -DOUT=${view_assets_cpp} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/tools/view
          -DFILES=${view_assets_arg} -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_assets.cmake
  DEPENDS ${view_asset_paths} ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_assets.cmake
  COMMENT "Embedding the viewer's page (tools/view/)" VERBATIM)
target_sources(mneu_cli PRIVATE ${view_assets_cpp})
target_link_libraries(mneu_cli PRIVATE PkgConfig::HTTPLIB)
# The demo's shipped model (tests/data/models/README.md says how it was made): installed under
# share/mneu and found there relative to the binary; a binary in the build tree falls back to the source
# tree's copy.
include(GNUInstallDirs)
file(RELATIVE_PATH MNEU_DATA_FROM_BIN ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_DATADIR}/mneu)
set(MNEU_DEMO_MODEL_FILE scene_small.safetensors)
target_compile_definitions(mneu_cli PRIVATE
  MNEU_DEMO_MODEL="${CMAKE_CURRENT_SOURCE_DIR}/tests/data/models/${MNEU_DEMO_MODEL_FILE}"
  MNEU_DEMO_MODEL_FILE="${MNEU_DEMO_MODEL_FILE}" MNEU_DATA_FROM_BIN="${MNEU_DATA_FROM_BIN}"
  MNEU_VERSION="${PROJECT_VERSION}")
# `mneu --version` names the commit: a header regenerated at every build (rewritten only when the commit
# changes; cmake/git_commit.cmake), included by tools/cli/version.cpp alone. MNEU_GIT_COMMIT overrides it
# (a build outside git).
set(MNEU_GIT_COMMIT "" CACHE STRING "commit id for mneu --version (empty: ask git)")
set(MNEU_COMMIT_HEADER ${CMAKE_BINARY_DIR}/generated/mneu_commit.hpp)
add_custom_target(mneu_commit
  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_CURRENT_SOURCE_DIR} -DOUT=${MNEU_COMMIT_HEADER} -DCOMMIT=${MNEU_GIT_COMMIT}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/git_commit.cmake
  BYPRODUCTS ${MNEU_COMMIT_HEADER} COMMENT "" VERBATIM)
add_dependencies(mneu_cli mneu_commit)
target_include_directories(mneu_cli PRIVATE ${CMAKE_BINARY_DIR}/generated)
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/tools/cli/version.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)

if(MNEU_BUILD_TESTS)
  enable_testing()
  find_path(DOCTEST_INCLUDE doctest/doctest.h REQUIRED)
  # The suites' main (doctest's implementation, tests/main.cpp), compiled once for all eight.
  add_library(mneu_test_main OBJECT ${CMAKE_CURRENT_SOURCE_DIR}/tests/main.cpp)
  target_include_directories(mneu_test_main PRIVATE ${DOCTEST_INCLUDE})
  target_link_libraries(mneu_test_main PRIVATE mneu_options)
  foreach(layer ${mneu_layers} tools)
    file(GLOB tsrcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/${layer}/*.cpp)
    if(tsrcs)
      add_executable(test_${layer} ${tsrcs})
      target_link_libraries(test_${layer} PRIVATE mneu_test_main)
      target_include_directories(test_${layer} PRIVATE ${DOCTEST_INCLUDE} ${CMAKE_CURRENT_SOURCE_DIR}/tests)
      target_compile_definitions(test_${layer} PRIVATE MNEU_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/tests/data")
      if(layer STREQUAL "tools")
        # CLI tests run the built binary.
        target_link_libraries(test_${layer} PRIVATE mneu)
        target_compile_definitions(test_${layer} PRIVATE MNEU_CLI="$<TARGET_FILE:mneu_cli>")
        add_dependencies(test_${layer} mneu_cli)
      else()
        # A layer's tests link only that layer (and so what lies to its left).
        target_link_libraries(test_${layer} PRIVATE mneu_${layer})
      endif()
      mneu_unity(test_${layer})
      add_test(NAME ${layer} COMMAND test_${layer})
    endif()
  endforeach()
  # ctest -j starts the costliest first: the longest suites under the sanitizers (tools/test_sanitize.sh,
  # in seconds there) would otherwise start last and leave a core idle at the end.
  set_tests_properties(tools PROPERTIES COST 300)
  set_tests_properties(optim PROPERTIES COST 110)
  set_tests_properties(field extract mesh PROPERTIES COST 60)
  set_tests_properties(octree PROPERTIES COST 45)
endif()

# ---- Installation: headers, static libraries, the CLI and a CMake package --------------------------
# `cmake --install build --prefix P` gives P/include/mneu/<layer>/*.hpp, P/lib/libmneu_<layer>.a,
# P/bin/mneu and P/lib/cmake/mneu/ (mneuConfig.cmake, mneuTargets.cmake), so another project can
#   find_package(mneu REQUIRED)  target_link_libraries(app PRIVATE mneu::mneu)
# (tools/example, tools/test_install.sh). The headers of the seven layers are installed as they are
# included inside the tree (<mneu/field/model.hpp>); none of them includes the CLI (tools/ is not installed).
# mneu::mneu carries the compile definitions its headers need (EIGEN_DONT_PARALLELIZE and Eigen's alignment
# bounds, which make the layout independent of -march) and no optimisation or architecture flag.
# A pkg-config file (P/lib/pkgconfig/mneu.pc, relocatable) serves builds without CMake, and the demo's
# model goes to P/share/mneu, where the installed `mneu demo` finds it.
include(CMakePackageConfigHelpers)
foreach(layer ${mneu_layers})
  install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/mneu/${layer}
          FILES_MATCHING PATTERN "*.hpp")
  list(APPEND mneu_layer_targets mneu_${layer})
endforeach()
install(TARGETS mneu mneu_options ${mneu_layer_targets} EXPORT mneuTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS mneu_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(EXPORT mneuTargets NAMESPACE mneu:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mneu)
configure_package_config_file(${CMAKE_CURRENT_SOURCE_DIR}/cmake/mneuConfig.cmake.in
                              ${CMAKE_CURRENT_BINARY_DIR}/mneuConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mneu)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/mneuConfigVersion.cmake
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/mneuConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/mneuConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mneu)
install(FILES ${CMAKE_CURRENT_SOURCE_DIR}/tests/data/models/${MNEU_DEMO_MODEL_FILE} DESTINATION ${CMAKE_INSTALL_DATADIR}/mneu)
# pkg-config: the layers in link order (each after the ones that use it), then the dependencies.
set(MNEU_PC_LIBS "")
foreach(layer optim extract field octree mesh autodiff core)
  string(APPEND MNEU_PC_LIBS " -lmneu_${layer}")
endforeach()
file(RELATIVE_PATH MNEU_PC_PREFIX_FROM_PC ${CMAKE_INSTALL_FULL_LIBDIR}/pkgconfig ${CMAKE_INSTALL_PREFIX})
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/cmake/mneu.pc.in ${CMAKE_CURRENT_BINARY_DIR}/mneu.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/mneu.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
