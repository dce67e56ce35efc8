cmake_minimum_required(VERSION 3.25)
project(hilumi VERSION 0.1.0 DESCRIPTION "Distributed human-in-the-loop UMI data collection"
        LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(HILUMI_BUILD_TESTS "Build unit, integration and interop tests" ON)
option(HILUMI_BUILD_BENCHMARKS "Build Google Benchmark programs in tests/bench" ON)
option(HILUMI_BUILD_TRANSPORT "Build the generated types and the DDS transport layer" ON)
option(HILUMI_FUZZ "Build the libFuzzer targets in tests/fuzz (needs clang)" OFF)
set(HILUMI_SANITIZE "" CACHE STRING "Sanitizers for project code: '', 'address,undefined' or 'thread'")

# Third-party libraries, all from Debian 12 packages (deploy/setup.sh installs them).
if(HILUMI_BUILD_TRANSPORT)
  find_package(fastcdr REQUIRED)
  find_package(fastrtps REQUIRED)
  find_package(CycloneDDS REQUIRED)
endif()
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenSSL REQUIRED)

if(HILUMI_SANITIZE)
  add_compile_options(-fsanitize=${HILUMI_SANITIZE} -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${HILUMI_SANITIZE})
endif()

# Fuzzing: all project code gets libFuzzer's coverage instrumentation plus ASan and UBSan
# (UBSan findings abort, so the fuzzer sees them); tests/fuzz links the fuzzer itself.
if(HILUMI_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "HILUMI_FUZZ needs clang (cmake --preset fuzz)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# Strict warnings for code we own; generated code and third-party headers are exempt.
function(hilumi_strict_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow -Werror)
endfunction()

if(HILUMI_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# Adds a GoogleTest executable from sources and registers its tests with ctest
# under the one label `unit:<executable>`. ctest's -L takes a regular
# expression, so `-L unit` selects every unit test and `-L unit:hilumi_math_test`
# one library's (as the sanitizer runs in .ci/run do). (gtest_discover_tests
# cannot give a test two labels: it splits the list into property names.)
function(hilumi_add_gtest name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "SOURCES;LIBS" ${ARGN})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 120)
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main)
  # hilumi/testing/temp_dir.h: per-process temporary paths (ctest runs cases in parallel).
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/common/base/testing)
  hilumi_strict_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${ARG_TIMEOUT}
                       LABELS "unit:${name}")
endfunction()

add_subdirectory(common/base)
add_subdirectory(common/config)
add_subdirectory(common/metrics)
add_subdirectory(common/math)
if(HILUMI_BUILD_TRANSPORT)
  include(cmake/HilumiIdl.cmake)
  add_subdirectory(common/msg)
  add_subdirectory(common/transport)
endif()
add_subdirectory(common/dataset)
add_subdirectory(common/sim)
add_subdirectory(common/models)
if(HILUMI_BUILD_TRANSPORT)
  add_subdirectory(inference_server)
  add_subdirectory(stations)
endif()
add_subdirectory(coordinator)
add_subdirectory(trainer_bridge)
add_subdirectory(cli)
add_subdirectory(tests)
