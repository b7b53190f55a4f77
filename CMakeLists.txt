cmake_minimum_required(VERSION 3.25)
project(tiltbench VERSION 0.1.0 DESCRIPTION "MEMS accelerometer tilt-misalignment test station" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(TILTBENCH_WERROR "Treat compiler warnings as errors (on in CI)" OFF)
option(TILTBENCH_TESTS "Build the tests" ON)
option(TILTBENCH_BENCH "Build the benchmarks" ON)
option(TILTBENCH_FUZZ "Build the libFuzzer targets (clang; with ASan and UBSan on everything)" OFF)
option(TILTBENCH_SANITIZE "Build everything with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

add_compile_options(-Wall -Wextra -Wpedantic)
# Clang checks the locking of what is marked (core/mutex.hpp: TB_GUARDED_BY):
# the sanitizer build, with -Werror, refuses a guarded member read unlocked.
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options(-Wthread-safety)
endif()
if(TILTBENCH_WERROR)
  add_compile_options(-Werror)
endif()

# Debian's hardening flags (dpkg-buildflags), but for the sanitizer builds.
if(NOT TILTBENCH_SANITIZE AND NOT TILTBENCH_FUZZ)
  add_compile_options(-D_FORTIFY_SOURCE=2 -fstack-protector-strong)
  add_link_options(-Wl,-z,relro -Wl,-z,now)
endif()

if(TILTBENCH_SANITIZE OR TILTBENCH_FUZZ)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(TILTBENCH_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 2.1 REQUIRED)

# One library per top-level folder; arrows point down DESIGN.md's table.
add_subdirectory(core)         # tiltbench_core: strformat and the JSON object reader, below everything
add_subdirectory(estimators)   # tiltbench_estimators: pure math
add_subdirectory(drivers)      # tiltbench_drivers: sim, Modbus RTU/TCP, HID, operator prompt
add_subdirectory(db)           # tiltbench_db: the SQLite store
add_subdirectory(config)       # tiltbench_config: JSON -> types, validation
add_subdirectory(plots)        # tiltbench_plots: SVG figures of sweeps, lots, devices
add_subdirectory(web)          # tiltbench_web: the station web page, compiled in
add_subdirectory(central)      # tiltbench_central: the lab database on PostgreSQL, the replicator
add_subdirectory(publish)      # tiltbench_publish: the events to the factory (webhooks, MQTT)
add_subdirectory(daemon)       # analysis, engine, api, cli; tiltbenchd and the tiltbench CLI

# The tests and benchmarks need GoogleTest and Google Benchmark (bash .ci/setup
# test): without them the programs still build, so the demo's packages are
# the build's alone and its build tree is the tests' (one configuration).
if(TILTBENCH_TESTS)
  find_package(GTest QUIET)
  if(GTest_FOUND)
    enable_testing()
    add_subdirectory(tests)
  else()
    message(STATUS "GoogleTest not found: the tests are not built (bash .ci/setup test)")
  endif()
endif()
if(TILTBENCH_BENCH)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  else()
    message(STATUS "Google Benchmark not found: the benchmarks are not built (bash .ci/setup test)")
  endif()
endif()
if(TILTBENCH_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

# cmake --install, and the Debian package (cpack).
include(cmake/package.cmake)
