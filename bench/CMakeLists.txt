find_package(benchmark REQUIRED)
add_executable(bench_estimators bench_estimators.cpp)
target_include_directories(bench_estimators PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_estimators PRIVATE tiltbench_estimators benchmark::benchmark)

add_executable(bench_modbus bench_modbus.cpp)
target_include_directories(bench_modbus PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_modbus PRIVATE tiltbench_drivers benchmark::benchmark)
target_compile_definitions(bench_modbus PRIVATE TILTBENCH_SIM="$<TARGET_FILE:tiltbench-sim>")
add_dependencies(bench_modbus tiltbench-sim)

add_executable(bench_store bench_store.cpp)
target_link_libraries(bench_store PRIVATE tiltbench_db benchmark::benchmark)

find_package(PkgConfig REQUIRED)
pkg_check_modules(BENCH_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_executable(bench_http bench_http.cpp)
target_include_directories(bench_http PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_http PRIVATE tiltbench_db PkgConfig::BENCH_HTTPLIB nlohmann_json::nlohmann_json Threads::Threads)
target_compile_definitions(bench_http PRIVATE TILTBENCHD="$<TARGET_FILE:tiltbenchd>")
add_dependencies(bench_http tiltbenchd)

add_executable(bench_plots bench_plots.cpp)
target_include_directories(bench_plots PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_plots PRIVATE tiltbench_plots benchmark::benchmark)

# Replication to a PostgreSQL of its own (initdb, pg_ctl): drain rate and point commits beside it.
pkg_check_modules(BENCH_PQ REQUIRED IMPORTED_TARGET libpq)
add_executable(bench_replication bench_replication.cpp)
target_include_directories(bench_replication PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_replication PRIVATE tiltbench_central tiltbench_db PkgConfig::BENCH_PQ Threads::Threads)

# The lab's read API at lab scale (20 stations x 5,000 runs) on a PostgreSQL of its own.
add_executable(bench_central bench_central.cpp)
target_include_directories(bench_central PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_central PRIVATE tiltbench_central tiltbench_db PkgConfig::BENCH_PQ)

# `tiltbench analyze` on 10^2..10^6 rows beside a bare fit of the same file (issue 29: linear in the points).
add_executable(bench_analyze bench_analyze.cpp)
target_compile_definitions(bench_analyze PRIVATE TILTBENCH_CLI="$<TARGET_FILE:tiltbench>")
add_dependencies(bench_analyze tiltbench)

# Publishing to a webhook (issue 33): drain rate and point commits beside it, a bare client as the peer.
add_executable(bench_publish bench_publish.cpp)
target_include_directories(bench_publish PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_publish PRIVATE tiltbench_publish tiltbench_db PkgConfig::BENCH_HTTPLIB Threads::Threads)
