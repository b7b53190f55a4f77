// Test helper: the embedded sim station with a truth to check against —
// three DUTs with misalignment vectors (E_x, E_y), the inclinometer mounted
// δ = 0.15 deg off the plate (fixture offset f = −δ; docs/metrology.md).
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "tiltbench/config/config.hpp"

namespace tiltbench::testing_support {

struct MountedTruth {
    const char* serial;
    double ex_deg, ey_deg;
};
inline const MountedTruth kMountedDuts[] = {{"MA6-001", 0.42, 0.30}, {"MA7-001", 0.74, -0.20}, {"MA8-001", 0.46, 0.00}};
inline constexpr double kInclinometerMountDeg = 0.15;                // δ
inline constexpr double kFixtureOffsetDeg = -kInclinometerMountDeg;  // f = −δ

// Seeds for the inclinometer (seed) and the DUT board (seed + 1000); `edit`
// changes the config before it loads.
inline config::Station mounted_station(unsigned seed, const std::function<void(nlohmann::json&)>& edit = {}) {
    auto j = nlohmann::json::parse(config::default_station_json());
    j["drivers"]["inclinometer"]["zero_offset_deg"] = kInclinometerMountDeg;
    j["drivers"]["inclinometer"]["seed"] = seed;
    j["drivers"]["accelerometer"]["seed"] = seed + 1000;
    for (int i = 0; i < 3; ++i) {
        j["drivers"]["accelerometer"]["duts"][i]["misalignment_deg"] = kMountedDuts[i].ex_deg;
        j["drivers"]["accelerometer"]["duts"][i]["misalignment_y_deg"] = kMountedDuts[i].ey_deg;
    }
    if (edit) edit(j);
    auto loaded = config::load_station(j.dump(), "mounted");
    if (!loaded.station) throw std::runtime_error(loaded.errors.front());
    return std::move(*loaded.station);
}

}  // namespace tiltbench::testing_support
