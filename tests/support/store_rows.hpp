// Test helper: rows for the store, built in one line.
#pragma once

#include <cstdint>
#include <string>

#include "tiltbench/db/store.hpp"

namespace tiltbench::testing_support {

// A fixture offset as a pair of sweeps measured it (no pair test: untested).
inline db::FixtureOffset offset_of(std::int64_t fixture_id, double offset_deg, double uncertainty_deg, std::int64_t sweep_id,
                                   std::int64_t partner_sweep_id, const std::string& measured_utc = "") {
    db::FixtureOffset o;
    o.fixture_id = fixture_id;
    o.offset_deg = offset_deg;
    o.uncertainty_deg = uncertainty_deg;
    o.sweep_id = sweep_id;
    o.partner_sweep_id = partner_sweep_id;
    o.measured_utc = measured_utc;
    return o;
}

}  // namespace tiltbench::testing_support
