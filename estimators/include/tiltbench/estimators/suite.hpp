// Every estimator on one channel, with the noise estimate and the CRB, and
// each estimator's efficiency (crb / uncertainty)².
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/bootstrap.hpp"
#include "tiltbench/estimators/crb.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est {

struct SuiteOptions {
    AnalyticalOptions analytical;
    HarmonicOptions harmonic;
    DerivativeOptions derivative;
    BootstrapOptions bootstrap;
    // A point whose externally studentised residual is beyond ± this is an
    // outlier (find_outliers): every estimate is made without it. 0: never.
    double outlier_threshold = 5.0;
};

// A point left out of every estimate: where it is in the sweep as prepared
// (sorted by angle), its residual from the richest linear model fitted
// without it, and that residual studentised.
struct Outlier {
    std::size_t index = 0;
    double angle_deg = 0, residual_v = 0, studentised = 0;
};

// The outliers of a sweep, worst first. The model is the richest linear one
// the arc separates (the harmonic fit to the 2nd harmonic, else the sine
// fit), so a nonlinearity is not taken for outliers. With hᵢᵢ the leverage
// of point i and s₍ᵢ₎ the residual σ of the fit without it,
//     tᵢ = rᵢ √wᵢ / (s₍ᵢ₎ √(1 − hᵢᵢ)),
//     s₍ᵢ₎² = (rᵀWr − wᵢrᵢ²/(1 − hᵢᵢ)) / (N − K − 1),
// Student's t on N − K − 1 degrees of freedom for a clean point: |t| > 5
// has odds of about 10⁻⁶ a point at N = 200, so a clean sweep of 200 points
// loses one in ~5,000 sweeps. The worst point beyond the threshold is taken
// out and the fit made again, up to a tenth of the points (masking: one
// glitch inflates σ̂ and hides a second).
std::vector<Outlier> find_outliers(const Sweep& sweep, double threshold);

struct ChannelAnalysis {
    // Set when the channel as a whole is unusable (e.g. a flat signal):
    // then estimates may be empty.
    std::optional<InputError> input_error;
    double noise_v = kNaN;        // residual σ of the richest linear model fitted
    Crb crb{kNaN, kNaN};
    std::vector<Estimate> estimates;  // in DESIGN.md order
    std::vector<std::string> notes;
    std::vector<Outlier> outliers;    // left out of every estimate (SuiteOptions::outlier_threshold)

    const Estimate* find(const std::string& name) const {
        for (const auto& e : estimates)
            if (e.estimator == name) return &e;
        return nullptr;
    }
};

// Errors in variables: when the sweep carries the deviation σθᵢ of each
// point's mean angle, an angle error moves the output by the slope,
// dV = B cos(θ + φ0 + E) dθ, so each point's variance is
//     σᵢ² = σ_V,ᵢ² + (B cos(θᵢ + φ0 + E) σθᵢ)²       (σθ in rad)
// with B and E from a first sine fit, σ_V,ᵢ the output's own (its deviation
// when weighted, else the residual variance less the angle part's mean).
// When the angle part adds at least kEivMinShare to some point's variance,
// every estimator runs again weighted by 1/σᵢ² (and a note says so);
// below it, the angles are as good as exact and nothing changes.
inline constexpr double kEivMinShare = 0.05;

ChannelAnalysis analyze_channel(const Sweep& sweep, const SuiteOptions& options = {});

// The one rule for which estimate judges when a part names `method`
// (docs/metrology.md, "Nonlinearity"): that method's, unless its
// nonlinearity term exceeds its u(E) (the sweep's arc lets an unmodelled 2nd
// harmonic bias it by more than its noise): then harmonic_fit's, which fits
// the harmonic, and `note` says so; with no usable harmonic_fit, none, and
// `note` says a full-circle or symmetric profile is needed.
struct Judging {
    const Estimate* estimate = nullptr;
    std::string note;  // empty: the named method judges as it is
};
Judging judging_estimate(const ChannelAnalysis& analysis, const std::string& method);

}  // namespace tiltbench::est
