// sine_fit: linear least squares of V = A + P·sin θ + Q·cos θ.
//
//     B = hypot(P, Q),   E = atan2(Q, P) − φ0
//
// Weighted by 1/σᵢ² when the sweep has per-point deviations. Covariance
// σ̂²(DᵀWD)⁻¹ with σ̂² = rᵀWr / (N − 3), propagated to E and B.
// Needs no prior sensitivity.
#pragma once

#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

inline constexpr double kSineFitMinArcDeg = 45.0;
// An amplitude below this many standard uncertainties is no signal at all.
inline constexpr double kMinAmplitudeSnr = 3.0;

// values: offset_uncertainty_v, sensitivity_uncertainty_v_per_g
Estimate sine_fit(const Sweep& sweep);

}  // namespace tiltbench::est
