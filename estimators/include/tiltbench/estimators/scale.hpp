// The inclinometer against gravity: does the DUT's sine turn through as many
// degrees as the inclinometer says? Fit
//
//     V = A + P sin φ + Q cos φ + P₂ sin 2φ + Q₂ cos 2φ,   φ = (1 + κ)θ,
//
// by Gauss–Newton from the sine fit (κ = 0), θ the inclinometer's readings.
// An inclinometer reading s long (θ_read = (1 + s)θ_true) gives κ = −s/(1 + s);
// a sound one κ = 0 within u(κ) = σ̂ √[(JᵀWJ)⁻¹]_κκ, J = ∂V/∂(A, P, Q, κ).
// The origin of θ does not matter (it moves the phase, not κ). The 2nd
// harmonic is fitted with it: a 2nd-order nonlinearity, not a chirp, which
// on a partial arc would pass for one: it needs an arc of 300° or more (a
// full circle), where they separate.
#pragma once

#include <string>

#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

struct ScaleFit {
    bool ok = false;
    std::string error;
    double kappa = kNaN, kappa_u = kNaN;  // (1 + κ)θ: the DUT's turn per inclinometer degree, less 1
    double inclinometer_scale_error = kNaN, inclinometer_scale_error_u = kNaN;  // s = −κ/(1 + κ): reads s long
};

ScaleFit inclinometer_scale(const Sweep& sweep);

}  // namespace tiltbench::est
