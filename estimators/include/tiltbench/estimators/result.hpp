// What every estimator returns. Results that cannot be computed say why;
// their numbers are NaN, never a silent zero.
#pragma once

#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace tiltbench::est {

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The estimator names of DESIGN.md: JSON keys, DB values, CLI flags.
inline constexpr const char* kSineFit = "sine_fit";
inline constexpr const char* kHarmonicFit = "harmonic_fit";
inline constexpr const char* kAnalyticalFit = "analytical_fit";
inline constexpr const char* kDifferential = "differential";
inline constexpr const char* kReciprocalDifferential = "reciprocal_differential";
// The one list of them, in the order results are shown.
inline constexpr const char* kEstimatorNames[] = {kSineFit, kHarmonicFit, kAnalyticalFit, kDifferential,
                                                  kReciprocalDifferential};

enum class Failure {
    none,
    invalid_input,   // the data itself is unusable (flat signal, ...)
    not_applicable,  // the method cannot run on this sweep (arc, extremum not reached, no B)
    numerical,       // ill-conditioned or did not converge
};

// A named number of one method; the unit is in the name (_deg, _v, _per_g, ...).
struct Value {
    std::string name;
    double value = kNaN;
};

// One place on the curve where a derivative method measured E
// (the zero of dV/dθ near −90°, the slope peak near 0°, ...).
struct Position {
    double near_deg = kNaN;      // the nominal angle of the feature for E = 0
    std::string feature;         // "extremum" or "slope_peak"
    bool ok = false;
    std::string error;
    double found_deg = kNaN;     // where the feature was found
    double misalignment_deg = kNaN;
    double uncertainty_deg = kNaN;
    std::vector<Value> values;   // method-specific (peak positions, ...)
};

struct Estimate {
    std::string estimator;
    bool ok = false;
    Failure failure = Failure::none;
    std::string error;  // why it could not run, naming the input and the problem

    double misalignment_deg = kNaN;
    double uncertainty_deg = kNaN;  // 1σ standard uncertainty
    std::optional<double> offset_v;
    std::optional<double> sensitivity_v_per_g;
    std::optional<double> efficiency;  // (crb / uncertainty)^2, set by the suite

    std::size_t points_used = 0;
    std::optional<double> residual_rms_v;
    std::vector<Position> positions;
    std::vector<Value> values;
    std::vector<std::string> notes;

    static Estimate failed(std::string name, Failure why, std::string message) {
        Estimate e;
        e.estimator = std::move(name);
        e.failure = why;
        e.error = std::move(message);
        return e;
    }
    const Value* value(const std::string& key) const {
        for (const auto& v : values)
            if (v.name == key) return &v;
        return nullptr;
    }
};

}  // namespace tiltbench::est
