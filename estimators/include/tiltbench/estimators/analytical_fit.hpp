// analytical_fit: the paper's conventional method. Fit
//
//     V = A + B · sin(θ + φ0 + E)
//
// with B known, for A and E by least squares: A eliminated in closed form,
// the phase by a scan and Newton on the sums of the sine fit's normal
// equations (see analytical_fit.cpp). u(E) from σ̂²(JᵀWJ)⁻¹, J = [1, B cos(θ+φ0+E)], σ̂² from the free
// sine fit's residuals; when B came from the sweep's flip points, the first-
// order propagation through both the fit and B, with
// dE/dB = −[(JᵀWJ)⁻¹ JᵀW s]_E, sᵢ = sin(θᵢ+φ0+E).
//
// B is given, or taken from the ±1 g flip points: half the difference of the
// outputs nearest θ+φ0 = +90° and −90°, each within kFlipToleranceDeg.
#pragma once

#include <optional>

#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

struct AnalyticalOptions {
    std::optional<double> sensitivity_v_per_g;  // empty: from the flip points
};

inline constexpr double kFlipToleranceDeg = 2.0;
inline constexpr double kAnalyticalMinArcDeg = 20.0;
// B from the flip points: its noise's second-order bias of E is corrected
// while it is at most this fraction of u, and the estimate is uninformative
// (Estimate::noise_limited) beyond.
inline constexpr double kNoiseBiasLimit = 1.0 / 3.0;

struct FlipSensitivity {
    bool ok = false;
    std::string error;
    double sensitivity_v_per_g = kNaN;
    double plus_1g_angle_deg = kNaN;
    double minus_1g_angle_deg = kNaN;
    std::size_t plus_index = 0, minus_index = 0;  // into the sweep
};
FlipSensitivity flip_sensitivity(const Sweep& sweep);

// values: sensitivity_source (0 given, 1 flip points), offset_uncertainty_v,
// sine_fit_sensitivity_v_per_g (the data's own amplitude, for comparison).
Estimate analytical_fit(const Sweep& sweep, const AnalyticalOptions& options = {});

}  // namespace tiltbench::est
