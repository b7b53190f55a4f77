// reciprocal_differential: the paper's (dV/dθ)⁻¹ method (its Table 1b).
//
// Raw differences dᵢ = (Vᵢ₊₁ − Vᵢ)/(θᵢ₊₁ − θᵢ) at the midpoints mᵢ, their
// reciprocals rᵢ = 1/dᵢ, and within the search zone around each extremum the
// largest positive and most negative rᵢ: the two sides of the asymptote.
// The asymptote is their midpoint, θa = (m₊ + m₋)/2, and E = nominal − θa.
// Resolution is half a step on noiseless data; uncertainty from the
// residual bootstrap.
#pragma once

#include "tiltbench/estimators/bootstrap.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

// Uses options.search_half_width_deg only.
Estimate reciprocal_differential(const Sweep& sweep, const DerivativeOptions& options = {},
                                 const BootstrapOptions& bootstrap = {});

}  // namespace tiltbench::est
