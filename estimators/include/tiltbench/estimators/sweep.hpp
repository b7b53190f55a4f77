// One channel of a tilt sweep: the data every estimator works on.
//
// The model (DESIGN.md, the contract every part shares):
//
//     V(θ) = A + B · sin(θ + φ0 + E)
//
// θ the inclinometer angle (deg), A the zero-g offset (V), B the sensitivity
// (V/g, > 0), φ0 the channel's nominal phase (deg), E the misalignment (deg).
// Positive E moves the minimum from −90° − φ0 to −90° − φ0 − E.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

namespace tiltbench::est {

// Raw input, in any order, as read from a file or a driver.
struct Channel {
    std::vector<double> angle_deg;
    std::vector<double> output_v;
    // Optional, empty or one per point: the standard deviation of the samples
    // averaged into the point, and how many samples were averaged.
    std::vector<double> output_std_v;
    std::vector<double> sample_count;
    // Optional, empty or one per point: the standard deviation of the angle
    // readings averaged into the point (deg; over sample_count readings when
    // given). Errors in the variable θ: see analyze_channel.
    std::vector<double> angle_std_deg;
    // The inclinometer's stated reading noise σθ (deg, one reading), used for
    // every point with no deviation of its own (angle_std_deg absent, or 0:
    // one reading, or all alike); 0: none stated.
    double stated_angle_noise_deg = 0.0;
    double nominal_phase_deg = 0.0;
};

// A validated channel: sorted by angle, exact duplicate angles averaged,
// every value finite. Only prepare_sweep() makes one.
struct Sweep {
    std::vector<double> angle_deg;
    std::vector<double> output_v;
    // Empty, or the standard deviation of each point's mean (std/sqrt(n)):
    // the fits weight by 1/sigma^2 when it is present.
    std::vector<double> sigma_v;
    // Empty, or the standard deviation of each point's mean angle (deg).
    std::vector<double> sigma_angle_deg;
    double nominal_phase_deg = 0.0;
    // The relative standard deviation of sigma_v's common scale where the
    // suite estimated it (errors in variables: the output's own variance is
    // the residuals' less the angle part); 0: the residuals' own, 1/√(2 dof).
    double sigma_v_rel_sd = 0.0;
    std::size_t input_points = 0;
    std::vector<std::string> notes;  // what preparation did (sorted, averaged)

    std::size_t size() const { return angle_deg.size(); }
    bool weighted() const { return !sigma_v.empty(); }
    double arc_deg() const { return angle_deg.empty() ? 0.0 : angle_deg.back() - angle_deg.front(); }
};

// The reason a channel cannot be analysed; `point` is the index in the
// caller's input order when one point is to blame.
struct InputError {
    std::string message;
    std::optional<std::size_t> point;
};

struct PreparedSweep {
    std::optional<Sweep> sweep;  // set when valid
    InputError error;            // set when not
};

inline constexpr std::size_t kMinPoints = 5;
// Bounds on what a sweep may hold, so that nothing in analysis grows with a
// value rather than with the number of points (a feature every 360 deg, a
// grid over the arc): an inclinometer reads within one turn either way, an
// analog output within a kilovolt-scale range (anything beyond is a wrong
// unit or a glitch), and no point averages more than a billion samples.
inline constexpr double kMaxAbsAngleDeg = 360.0;
inline constexpr double kMaxAbsOutputV = 1e6;
inline constexpr double kMaxSampleCount = 1e9;
// A deviation from fewer samples is itself too noisy to weight by
// (E[σ²/s²] = ν/(ν−2) with ν = n−1): such sweeps are fitted unweighted.
inline constexpr double kMinSamplesForWeights = 10.0;
// Estimated weights cost variance: with ν = 15 the weighted fit's scatter is
// ~8 % above its stated u(E), and the F test of the harmonics fires twice as
// often as its level (measured over the engine path). So deviations with
// sample counts weight the fits only when Bartlett's test says the points'
// noise levels differ, at this significance level.
inline constexpr double kHomogeneityLevel = 0.01;

// Validate and normalise: at least kMinPoints distinct angles, no NaN/Inf,
// positive deviations and counts, a signal that is not flat. Unsorted input
// is sorted; exact duplicate angles are averaged (their deviations combined).
// Deviations without counts (deviations of the means, taken as exact) weight
// the fits; with counts, they weight only when every point averages at least
// kMinSamplesForWeights samples and the deviations differ (bartlett_p below
// kHomogeneityLevel). A note says which and why.
PreparedSweep prepare_sweep(const Channel& channel);

// Bartlett's test that standard deviations `std_v`, each of `count` samples,
// share one σ: the p-value (1 when fewer than two points or a count below 2).
double bartlett_p(const std::vector<double>& std_v, const std::vector<double>& count);

// P(χ² ≥ chi2) on `dof` degrees of freedom: the upper tail, Q(dof/2, chi2/2).
double chi2_upper_p(double chi2, double dof);

// The sweep averaged in bins of `per_bin` consecutive points (the last bin
// what is left): each bin the mean angle and mean output of its points
// (weighted by 1/σ² on a weighted sweep, σ of the mean 1/√Σσ⁻²; the angle
// deviation the rms over √m). Bins of equal counts keep every bin's noise
// alike, so an unweighted smoother stays efficient. Linear in the points.
// What the derivative methods see of data denser than their window needs
// (docs/metrology.md, "Dense data").
Sweep binned(const Sweep& sweep, std::size_t per_bin);

// The most points any span of `span_deg` holds (two pointers, linear).
std::size_t most_points_within(const Sweep& sweep, double span_deg);

// Wrap an angle to (−180, 180].
double wrap180_deg(double angle_deg);

}  // namespace tiltbench::est
