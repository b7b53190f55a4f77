// The station watches its own physics (docs/metrology.md, "Gravity
// consistency"): pure checks of one sweep's analysis against what gravity
// makes of it. Each returns the numbers and what to check, or "" when the
// sweep is consistent (or the check cannot run on it).
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include <vector>

#include "tiltbench/config/config.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::daemon::gravity {

// A device's sensitivity as its latest previous determination's sweep
// measured it: the sine fit's and the harmonic fit's B, and whether that
// sweep found a 2nd harmonic.
struct Reference {
    struct B {
        double v_per_g = 0, u_v_per_g = 0;
    };
    std::optional<B> sine, harmonic;
    bool second_harmonic = false;
    std::int64_t run_id = 0;
};
Reference reference_from(const std::vector<db::EstimateRow>& estimates, std::int64_t run_id);

// B against the reference's: inconsistent when they differ by more than
// sigmas·√(u² + u_ref²) and by more than sensitivity_tolerance·B_ref. A DUT
// swapped for another, a loose or tilted mount, the wrong channel. Compared
// by the sine fit, the sharpest, unless either sweep found a 2nd harmonic:
// then by the harmonic fit's fundamental, which is B whatever K2 is, where
// the sine fit's amplitude takes part of the harmonic on any arc short of a
// full circle (a K2 = 0.02 device: 2.2 % apart on the paper's arc and on
// −180…0°, where the harmonic itself is too weakly determined to be found).
std::string sensitivity_check(const std::string& serial, const est::ChannelAnalysis& a, const Reference& ref,
                              const config::GravityCheck& g);

// The inclinometer against gravity at the ±90° flip points: the DUT turns
// through 180° between its +1 g and −1 g whatever its E and φ0, so a scale
// error s of the inclinometer (est::inclinometer_scale, fitted over the
// sweep) misreads them by ±90°·s. Inconsistent when 90°·|ŝ| exceeds
// sigmas·90°·u(ŝ) plus the certificate's expanded U (calibration_u_deg):
// beyond its noise and its stated accuracy. Runs on a full circle (the
// scale fit needs 300° or more; elsewhere it says so and nothing is checked).
std::string flip_check(const std::string& serial, const est::Sweep& sweep, const config::Identity& inclinometer,
                       const config::GravityCheck& g);

}  // namespace tiltbench::daemon::gravity
