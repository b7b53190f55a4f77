find_package(Threads REQUIRED)
add_library(tiltbench_daemon STATIC
  analysis/analysis.cpp
  analysis/csv.cpp
  cli/commands.cpp
  engine/engine.cpp
)
target_include_directories(tiltbench_daemon PUBLIC include)
target_link_libraries(tiltbench_daemon
  PUBLIC tiltbench_estimators tiltbench_config tiltbench_drivers tiltbench_db nlohmann_json::nlohmann_json Threads::Threads)

add_executable(tiltbench cli/main.cpp)
target_link_libraries(tiltbench PRIVATE tiltbench_daemon CLI11::CLI11)
