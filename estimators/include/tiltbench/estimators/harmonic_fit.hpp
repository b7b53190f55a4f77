// harmonic_fit: sine_fit plus harmonics, the IEEE 1293 tumble model
//
//     V = A + P1 sin θ + Q1 cos θ + P2 sin 2θ + Q2 cos 2θ [+ P3 sin 3θ + Q3 cos 3θ]
//     E = atan2(Q1, P1) − φ0
//
// A sensor V = A + B(g + K2 g² + K3 g³) with g = sin(θ+φ0+E) puts −B·K2/2 on
// cos(2(θ+φ0+E)) and −B·K3/4 on sin(3(θ+φ0+E)), so the harmonics are
// reported as K2 (1/g) and K3 (1/g²) along those phases.
//
// On a partial arc the harmonics are not orthogonal to the fundamental:
// fitting them removes their bias on E at the price of a larger u(E). An
// F-test of the residuals with and without the 2nd harmonic says whether it
// is there (values second_harmonic_f, second_harmonic_p) and so which of
// sine_fit and harmonic_fit to trust.
#pragma once

#include <vector>

#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

struct HarmonicOptions {
    int highest_harmonic = 2;           // 2 or 3
    double significance_level = 0.01;   // p below this: the harmonic is there
};

inline constexpr double kHarmonicMinArcDeg = 90.0;

// values: k2_per_g, second_harmonic_v, second_harmonic_f, second_harmonic_p,
// second_harmonic_significant (0/1), uncertainty_inflation (u(E)/u_sine(E)),
// and with 3rd: k3_per_g2, third_harmonic_v, third_harmonic_p.
Estimate harmonic_fit(const Sweep& sweep, const HarmonicOptions& options = {});

// The curve harmonic_fit fits, at the sweep's own angles: the least-squares
// V̂(θᵢ) = c₀ + Σₖ (aₖ sin kθᵢ + bₖ cos kθᵢ), k up to the highest harmonic.
// Empty when harmonic_fit cannot run on the sweep (its error says why).
std::vector<double> harmonic_fit_curve_v(const Sweep& sweep, const HarmonicOptions& options = {});

}  // namespace tiltbench::est
