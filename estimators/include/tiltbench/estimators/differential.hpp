// differential: the paper's dV/dθ method.
//
// dV/dθ = B cos(θ + φ0 + E) is zero at the extrema, θ = ±90° − φ0 − E, and
// extreme at the slope peaks, θ = −φ0 − E and 180° − φ0 − E. Each feature
// inside the sweep is located and E = (nominal angle) − (found angle).
//
// The derivative is a Savitzky–Golay one: at each sample a polynomial of
// order p is fitted by least squares to the samples within ±window_deg/2 of
// it (in the actual angles: a window in degrees spans the same arc whatever
// the step, dense zones and coarse ones alike, 0.01 deg steps or 5); its first
// coefficient is dV/dθ and twice its second d²V/dθ². The zero of dV/dθ (for an
// extremum) or of d²V/dθ² (for a slope peak) is interpolated between the
// bracketing samples by the cubic through the four nearest ones. More than
// one sign change within the search zone is reported, not resolved.
//
// Uncertainty per position from the residual bootstrap; the headline is the
// position with the smallest uncertainty.
#pragma once

#include "tiltbench/estimators/bootstrap.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

struct DerivativeOptions {
    double window_deg = 20.0;         // the Savitzky–Golay window's full span
    int min_window_points = 5;        // fewer samples in a window: no derivative there
    int polynomial_order = 2;
    double search_half_width_deg = 10.0;  // the feature is looked for within ± this of nominal
    // Denser data are binned first so that a window holds at most this many
    // (est::binned; docs/metrology.md, "Dense data"): the cost stays linear
    // in the points, u moves by less than 1 %.
    int max_window_points = 200;
};

// Empty when valid, else what is wrong with the options.
std::string check_options(const DerivativeOptions& options);

// dV/dθ (V/deg) as the method computes it, at every sample with a whole
// window of at least min_window_points around it: the paper's figure.
struct DerivativeSeries {
    std::vector<double> angle_deg, dv_v_per_deg;
};
DerivativeSeries derivative_series(const Sweep& sweep, const DerivativeOptions& options = {});

Estimate differential(const Sweep& sweep, const DerivativeOptions& options = {},
                      const BootstrapOptions& bootstrap = {});

}  // namespace tiltbench::est
