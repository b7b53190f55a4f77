add_library(tiltbench_config STATIC
  src/stackup.cpp
  src/station.cpp
  src/changes.cpp
)
target_include_directories(tiltbench_config PUBLIC include)
target_link_libraries(tiltbench_config PUBLIC tiltbench_estimators tiltbench_drivers nlohmann_json::nlohmann_json
  PRIVATE tiltbench_text)
