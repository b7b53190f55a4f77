find_package(benchmark REQUIRED)
add_executable(bench_estimators bench_estimators.cpp)
target_include_directories(bench_estimators PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_link_libraries(bench_estimators PRIVATE tiltbench_estimators benchmark::benchmark)
