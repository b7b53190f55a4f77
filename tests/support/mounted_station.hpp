// Test helper: the embedded sim station with a truth to check against —
// three DUTs with misalignment vectors (E_x, E_y), the inclinometer mounted
// δ = 0.15 deg off the plate (fixture offset f = −δ; docs/metrology.md).
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "tiltbench/config/config.hpp"

namespace tiltbench::testing_support {

struct MountedTruth {
    const char* serial;
    double ex_deg, ey_deg;
};
inline const MountedTruth kMountedDuts[] = {{"MA6-001", 0.42, 0.30}, {"MA7-001", 0.74, -0.20}, {"MA8-001", 0.46, 0.00}};
inline constexpr double kInclinometerMountDeg = 0.15;                // δ
inline constexpr double kFixtureOffsetDeg = -kInclinometerMountDeg;  // f = −δ

// The "quick" profile as it was before it became symmetric (issue 28): −110…+90° in 5° steps, dense at 1° over
// −110…−70°. The reversal and campaign Monte Carlo studies were calibrated on it (a reversal cancels a 2nd
// harmonic's bias, so its judging method is the same on either arc); on the symmetric arc the same seeds gave
// 72.9 % (campaign E_x, 399) and 60.5 % (pair offsets, 200): an open question in the notes.
inline void quick_on_the_papers_arc(nlohmann::json& j) {
    for (auto& p : j["profiles"])
        if (p["name"] == "quick") p["ranges"] = {{{"from_deg", -110}, {"to_deg", 90}, {"step_deg", 5}}};
}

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

// Eight DUTs (slot A..H on channels 0..7) of E_x `ex[k]`, the one in slot `shimmed` remounted `shim_deg` off (it
// exposes E_x − shim at 0 deg, −E_x + shim at 180), the inclinometer mounted δ off the plate; `edit` as above.
inline config::Station eight_dut_station(unsigned seed, const std::vector<double>& ex, int shimmed = -1, double shim_deg = 0.0,
                                         const std::function<void(nlohmann::json&)>& edit = {}) {
    auto j = nlohmann::json::parse(config::default_station_json());
    j["drivers"]["inclinometer"]["zero_offset_deg"] = kInclinometerMountDeg;
    j["drivers"]["inclinometer"]["seed"] = seed;
    j["drivers"]["accelerometer"]["seed"] = seed + 1000;
    nlohmann::json duts = nlohmann::json::array(), slots = nlohmann::json::array();
    for (int k = 0; k < 8; ++k) {
        duts.push_back({{"name", "D" + std::to_string(k)}, {"offset_v", 2.0 + 0.05 * k}, {"sensitivity_v_per_g", 0.1},
                        {"misalignment_deg", ex.at(k) - (k == shimmed ? shim_deg : 0.0)}, {"noise_v", 0.002}});
        slots.push_back({{"slot", std::string(1, static_cast<char>('A' + k))}, {"channel", k}});
    }
    j["drivers"]["accelerometer"]["duts"] = duts;
    j["duts"] = slots;
    if (edit) edit(j);
    auto loaded = config::load_station(j.dump(), "eight");
    if (!loaded.station) throw std::runtime_error(loaded.errors.front());
    return std::move(*loaded.station);
}

}  // namespace tiltbench::testing_support
