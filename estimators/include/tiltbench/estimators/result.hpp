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
inline constexpr double kSqrt3 = 1.7320508075688772;

// The estimator names of DESIGN.md: JSON keys, DB values, CLI flags.
inline constexpr const char* kSineFit = "sine_fit";
inline constexpr const char* kHarmonicFit = "harmonic_fit";
inline constexpr const char* kAnalyticalFit = "analytical_fit";
inline constexpr const char* kDifferential = "differential";
inline constexpr const char* kReciprocalDifferential = "reciprocal_differential";
// The one list of them, in the order results are shown: the methods that
// each analyse one sweep.
inline constexpr const char* kEstimatorNames[] = {kSineFit, kHarmonicFit, kAnalyticalFit, kDifferential,
                                                  kReciprocalDifferential};
// A device's result from a reversal pair (two sweeps 180 deg apart), made
// from the judging method's estimates of both sweeps.
inline constexpr const char* kReversal = "reversal";
// Every name a stored result can have: the methods, then reversal. What
// lot statistics, history, exports and spec limits accept.
inline constexpr const char* kResultNames[] = {kSineFit, kHarmonicFit, kAnalyticalFit, kDifferential,
                                               kReciprocalDifferential, kReversal};

enum class Failure {
    none,            // it ran: E and u are its answer
    not_run,         // nothing has filled it in yet (a default Estimate)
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

// What a least-squares fit says of its residuals (sine_fit, harmonic_fit).
struct FitDiagnostics {
    double residual_sigma_v = kNaN;       // √(RSS / dof), V
    std::optional<double> chi2_per_dof;   // weighted fits: Σ wᵢrᵢ² / dof
    int residual_dof = 0;
    double coverage_factor_95 = kNaN;     // t(0.975; dof): ±k·u is a 95 % interval
    std::optional<double> offset_uncertainty_v;             // sine_fit's u(A)
    std::optional<double> sensitivity_uncertainty_v_per_g;  // u(B): sine_fit's; harmonic_fit's of its fundamental
    // The part of u(E) from the angle readings' own deviations, shared by every
    // device swept with the same readings (linear fits, when the sweep has them).
    std::optional<double> angle_uncertainty_deg;
};

// harmonic_fit's test of the harmonics (IEEE 1293 style).
struct HarmonicDiagnostics {
    double k2_per_g = kNaN;            // second-order nonlinearity, per the fundamental's amplitude
    double second_harmonic_v = kNaN;   // its amplitude
    double second_harmonic_p = 1.0;    // F test against the sine model
    bool second_harmonic_significant = false;
    double uncertainty_inflation = kNaN;  // u(E) / sine_fit's u(E) on the same sweep
    std::optional<double> k3_per_g2, third_harmonic_v, third_harmonic_p;  // with the 3rd harmonic fitted
};

// The bias an unmodelled 2nd-order nonlinearity gives an estimate that takes
// the sensor as linear (docs/metrology.md, "Nonlinearity"). A sensor with
// V = A + B(a + K2 a²), a = sin(θ + φ0 + E), has a 2nd harmonic
// −(K2 B/2) cos 2(θ + φ0 + E); fitted without it, E moves by b = gᵀβ₂, β₂ the
// harmonic's (sin 2θ, cos 2θ) coefficients and g = ∂Ê/∂β₂ what the sweep's
// design makes of them: zero on a full circle or an arc symmetric about a
// flip point (±90°), about −52° per unit K2 on the paper's −110…+90°.
// b̂ = Ê(harmonic fit's curve) − Ê(its fundamental alone), u(b̂)² = gᵀΣ₂g with
// Σ₂ the harmonic fit's covariance of β₂; the term is √(b̂² + u(b̂)²).
struct Nonlinearity {
    double k2_per_g = kNaN, k2_u_per_g = kNaN;  // the harmonic fit's K2 and its u
    double sensitivity_deg_per_k2 = kNaN;       // g
    double bias_deg = kNaN;                     // b̂
    double bias_u_deg = kNaN;                   // u(b̂)
    double term_deg = kNaN;                     // √(b̂² + u(b̂)²): a type-B term of the budget
};

struct Estimate {
    std::string estimator;
    Failure failure = Failure::not_run;  // an estimator sets none when it has an answer
    std::string error;  // why it could not run, naming the input and the problem
    bool ok() const { return failure == Failure::none; }

    double misalignment_deg = kNaN;
    double uncertainty_deg = kNaN;  // 1σ standard uncertainty
    std::optional<double> offset_v;
    std::optional<double> sensitivity_v_per_g;
    std::optional<double> efficiency;  // (crb / uncertainty)^2, set by the suite
    // The half-width h of the zone E could be found in: a derivative
    // method's search zone about its feature (as cut by the data), a fit's
    // ±90 deg; and the u of an answer the data did not inform at all: one
    // feature found anywhere in the zone, h/√3 (uniform); the reciprocal
    // method's midpoint of two such peaks, h/√6 (triangular); a fit, 90/√3.
    double zone_half_width_deg = 90.0;
    double uninformed_u_deg = 90.0 / kSqrt3;

    std::size_t points_used = 0;
    std::optional<double> residual_rms_v;
    std::vector<Position> positions;
    std::optional<FitDiagnostics> fit;
    std::optional<HarmonicDiagnostics> harmonic;
    std::optional<Nonlinearity> nonlinearity;  // set by the suite on every estimate but harmonic_fit's
    std::vector<Value> values;  // method-specific extras (analytical_fit's sensitivity source, ...)
    std::vector<std::string> notes;

    static Estimate failed(std::string name, Failure why, std::string message) {
        Estimate e;
        e.estimator = std::move(name);
        e.failure = why;
        e.error = std::move(message);
        return e;
    }
    // A method that answers on the grid of the angles (reciprocal_differential:
    // a midpoint of two points) whose bootstrap replicates move the answer
    // less than the grid's own floor step/√12: the answer is where the grid
    // puts it, whatever E is within a step (on a 10° grid, the zone's centre
    // for every E). Its u is the floor's, which covers 58 %, not 68 %.
    bool grid_limited = false;
    // analytical_fit with B from its two flip points, where that B's noise
    // biases E (second order) by more than a third of u: the expansion that
    // corrects it no longer holds (docs/metrology.md, "analytical_fit at high
    // noise").
    bool noise_limited = false;
    // The relative standard deviation of u itself: 0 for a fit's analytic u;
    // for a bootstrap's, from its finite replicates and from the estimated
    // noise level it resampled (docs/metrology.md, "Informative or not").
    double uncertainty_rel_sd = 0.0;
    // The one rule of docs/metrology.md ("Informative or not"): u(E) says
    // more than a guess over the zone — u raised by twice its own relative
    // uncertainty stays within 80 % of the uninformed u (kInformativeFraction:
    // narrowed by more than a fifth, and not by a u that happened low) — and
    // the data move the answer (not grid_limited, not noise_limited).
    // Uninformative: shown as such, it never judges a verdict.
    bool informative() const {
        return ok() && !grid_limited && !noise_limited &&
               uncertainty_deg * (1.0 + kInformativeSigmas * uncertainty_rel_sd) < kInformativeFraction * uninformed_u_deg;
    }
    static constexpr double kInformativeFraction = 0.8;
    static constexpr double kInformativeSigmas = 2.0;
    const Value* value(const std::string& key) const {
        for (const auto& v : values)
            if (v.name == key) return &v;
        return nullptr;
    }
};

}  // namespace tiltbench::est
