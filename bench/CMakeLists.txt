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
