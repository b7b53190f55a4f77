# The station's programs in their rooms, each a library with its own header
# folder (include/tiltbench/daemon/): a library sees only the headers of
# the ones it links, so a wrong include does not build.
#   analysis  the offline analysis of a CSV or a stored sweep (below the engine)
#   engine    the sweep engine, campaigns, determinations, the journal log
#   api       the REST services: the station's and the lab's, one route table
#   cli       the `tiltbench` commands, linked only into `tiltbench`
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(spdlog REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)  # the CLI's client
find_package(Boost 1.74 REQUIRED)  # Beast and Asio, header-only: the REST server
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)  # Argon2id, SHA-256, random tokens

# The version and the git commit, checked at every build (cmake/build_info.cmake).
set(build_info ${CMAKE_CURRENT_BINARY_DIR}/build_info.cpp)
add_custom_target(tiltbench_build_info_text
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DOUT=${build_info} -DVERSION=${PROJECT_VERSION}
          -P ${PROJECT_SOURCE_DIR}/cmake/build_info.cmake
  BYPRODUCTS ${build_info}
  COMMENT "build info: version ${PROJECT_VERSION} and the git commit")
add_library(tiltbench_build_info STATIC ${build_info})
add_dependencies(tiltbench_build_info tiltbench_build_info_text)
target_include_directories(tiltbench_build_info PUBLIC include)

add_library(tiltbench_analysis STATIC analysis/analysis.cpp analysis/csv.cpp)
target_include_directories(tiltbench_analysis PUBLIC analysis/include)
target_link_libraries(tiltbench_analysis PUBLIC tiltbench_estimators tiltbench_core nlohmann_json::nlohmann_json
                      PRIVATE tiltbench_db)

add_library(tiltbench_engine STATIC
  engine/engine.cpp engine/bench.cpp engine/point.cpp engine/analyse.cpp engine/campaign.cpp engine/results.cpp engine/gravity.cpp
  engine/determination.cpp engine/log.cpp)
target_include_directories(tiltbench_engine PUBLIC engine/include)
target_link_libraries(tiltbench_engine
  PUBLIC tiltbench_analysis tiltbench_config tiltbench_drivers tiltbench_db tiltbench_build_info Threads::Threads
  PRIVATE spdlog::spdlog PkgConfig::SYSTEMD)

add_library(tiltbench_api STATIC
  api/api.cpp api/token.cpp api/events.cpp api/central_api.cpp api/reads.cpp api/routes.cpp api/http.cpp api/audit_log.cpp api/figures.cpp
  api/web_page.cpp api/requests.cpp api/mappers.cpp api/answers.cpp api/exports.cpp api/certificate.cpp api/metrics.cpp api/server.cpp
  api/json_writer.cpp api/people.cpp api/signing.cpp api/chain_watch.cpp api/config_changes.cpp api/publishing.cpp)
target_include_directories(tiltbench_api PUBLIC api/include)
target_link_libraries(tiltbench_api
  PUBLIC tiltbench_engine tiltbench_central tiltbench_publish
  PRIVATE tiltbench_plots tiltbench_web Boost::headers spdlog::spdlog PkgConfig::SODIUM)

# tiltbench db backup / db check: tiltbenchd --check-db runs the same, without the CLI.
add_library(tiltbench_db_commands STATIC cli/db.cpp)
target_include_directories(tiltbench_db_commands PUBLIC cli/include)
target_link_libraries(tiltbench_db_commands PRIVATE tiltbench_db)

add_library(tiltbench_cli STATIC cli/commands.cpp cli/remote.cpp cli/print.cpp cli/follow.cpp cli/campaign.cpp cli/spawn.cpp cli/users.cpp cli/config.cpp cli/publish.cpp)
target_include_directories(tiltbench_cli PUBLIC cli/include)
target_link_libraries(tiltbench_cli
  PUBLIC tiltbench_analysis tiltbench_db_commands
  PRIVATE tiltbench_config tiltbench_plots tiltbench_build_info tiltbench_db PkgConfig::HTTPLIB)

add_executable(tiltbench cli/main.cpp)
target_link_libraries(tiltbench PRIVATE tiltbench_cli tiltbench_config tiltbench_build_info CLI11::CLI11)

add_executable(tiltbenchd tiltbenchd.cpp)
target_link_libraries(tiltbenchd PRIVATE tiltbench_api tiltbench_db_commands CLI11::CLI11 spdlog::spdlog PkgConfig::SYSTEMD)

# Every room at once: for the tests and fuzzers, which reach into all of them.
add_library(tiltbench_daemon INTERFACE)
target_link_libraries(tiltbench_daemon INTERFACE tiltbench_api tiltbench_cli)
