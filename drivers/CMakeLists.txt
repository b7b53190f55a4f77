find_package(PkgConfig REQUIRED)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)
pkg_check_modules(HIDAPI REQUIRED IMPORTED_TARGET hidapi-hidraw)

add_library(tiltbench_drivers STATIC
  core/core.cpp
  core/registry.cpp
  hid/accelerometer.cpp
  hid/mcp2221.cpp
  modbus/checks.cpp
  modbus/devices.cpp
  modbus/link.cpp
  modbus/register_map.cpp
  prompt/prompt.cpp
  sim/sim.cpp
)
target_include_directories(tiltbench_drivers PUBLIC include)
# nlohmann-json: every driver validates its own config block (see registry.hpp).
target_link_libraries(tiltbench_drivers
  PUBLIC nlohmann_json::nlohmann_json tiltbench_core
  PRIVATE tiltbench_estimators PkgConfig::MODBUS PkgConfig::HIDAPI)

# The simulated bench served as real Modbus TCP / RTU devices.
add_executable(tiltbench-sim sim/tiltbench_sim.cpp sim/sim_layout.cpp)
target_compile_definitions(tiltbench-sim PRIVATE TILTBENCH_PRESETS_SOURCE_DIR="${PROJECT_SOURCE_DIR}/config/devices"
  TILTBENCH_VERSION="${PROJECT_VERSION}")
target_link_libraries(tiltbench-sim PRIVATE tiltbench_drivers tiltbench_estimators PkgConfig::MODBUS CLI11::CLI11 util)
