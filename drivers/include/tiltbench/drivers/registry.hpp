// One table from a config block's "type" to a factory, as gpsd does it: a new
// device is one new file (its class and its factory) and one row in
// core/registry.cpp.
//
//   {"type": "modbus_rtu", "device": "/dev/ttyUSB0", "baud": 9600, ...}
//
// Factories validate their block and report every problem with its JSON
// path; they connect to nothing (open() does), so building is also how a
// config is checked.
#pragma once

#include <map>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <span>
#include <string>
#include <vector>

#include "tiltbench/drivers/device.hpp"

namespace tiltbench::drv {

enum class Role { accelerometer, inclinometer, fixture, environment };
const char* to_string(Role role);

// What factories share: the clock, the objects several devices of one
// family hold together (the simulated world, a serial bus), and the presets.
struct BuildContext {
    Clock& clock;
    std::string presets_dir;  // config/devices: {"preset": "NAME"} loads NAME.json from here
    std::map<std::string, std::shared_ptr<void>> shared;
    // Blocks that named a preset, by JSON path ("drivers.accelerometer"): the
    // preset's name and the block as built, its keys filled in (JSON text).
    // The effective config stores these, so a changed preset file changes it.
    struct Expanded {
        std::string preset, block_json;
    };
    std::map<std::string, Expanded> expanded;
    // Each Modbus bus's request latency, by its address ("127.0.0.1:1502",
    // "/dev/ttyUSB0 9600 8N1"): the links fill them, GET /metrics reads them.
    std::map<std::string, std::shared_ptr<LatencyHistogram>> request_latency;
};

using Factory = std::unique_ptr<Device> (*)(const nlohmann::json& block, const std::string& path, BuildContext& ctx,
                                            std::vector<std::string>& errors);

struct DriverEntry {
    Role role;
    const char* type;
    Factory make;
    const char* summary;
};

std::span<const DriverEntry> driver_table();

// The device for `role` from its block; nullptr with `errors` filled when the
// block is invalid (unknown type, unknown key, wrong type, out of range).
std::unique_ptr<Device> build_device(Role role, const nlohmann::json& block, const std::string& path,
                                     BuildContext& ctx, std::vector<std::string>& errors);

template <class T>
std::unique_ptr<T> build(Role role, const nlohmann::json& block, const std::string& path, BuildContext& ctx,
                         std::vector<std::string>& errors) {
    auto d = build_device(role, block, path, ctx, errors);
    return std::unique_ptr<T>(static_cast<T*>(d.release()));  // the table guarantees the role's type
}

}  // namespace tiltbench::drv
