find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(spdlog REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)  # the CLI's client
find_package(Boost 1.74 REQUIRED)  # Beast and Asio, header-only: the REST server
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
# The version and the git commit, checked at every build (cmake/build_info.cmake).
set(build_info ${CMAKE_CURRENT_BINARY_DIR}/build_info.cpp)
add_custom_target(tiltbench_build_info
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DOUT=${build_info} -DVERSION=${PROJECT_VERSION}
          -P ${PROJECT_SOURCE_DIR}/cmake/build_info.cmake
  BYPRODUCTS ${build_info}
  COMMENT "build info: version ${PROJECT_VERSION} and the git commit")
add_library(tiltbench_daemon STATIC
  ${build_info}
  analysis/analysis.cpp
  api/api.cpp
  api/http.cpp
  api/audit_log.cpp
  api/central_api.cpp
  api/figures.cpp
  api/web_page.cpp
  api/requests.cpp
  api/mappers.cpp
  api/certificate.cpp
  api/metrics.cpp
  api/server.cpp
  api/json_writer.cpp
  analysis/csv.cpp
  cli/commands.cpp
  cli/remote.cpp
  cli/follow.cpp
  cli/campaign.cpp
  cli/spawn.cpp
  cli/db.cpp
  engine/engine.cpp
  engine/analyse.cpp
  engine/campaign.cpp
  engine/results.cpp
  engine/gravity.cpp
  engine/determination.cpp
  engine/log.cpp
)
add_dependencies(tiltbench_daemon tiltbench_build_info)
target_include_directories(tiltbench_daemon PUBLIC include)
target_link_libraries(tiltbench_daemon
  PUBLIC tiltbench_estimators tiltbench_plots tiltbench_web tiltbench_config tiltbench_drivers tiltbench_db tiltbench_central nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE PkgConfig::HTTPLIB Boost::headers spdlog::spdlog PkgConfig::SYSTEMD)

add_executable(tiltbench cli/main.cpp)
target_link_libraries(tiltbench PRIVATE tiltbench_daemon CLI11::CLI11)

add_executable(tiltbenchd tiltbenchd.cpp)
target_link_libraries(tiltbenchd PRIVATE tiltbench_daemon CLI11::CLI11 spdlog::spdlog PkgConfig::SYSTEMD)
