// Internal: what the two derivative methods share: the features of the
// curve they look for, and the residual bootstrap that gives them an
// uncertainty.
#pragma once

#include "tiltbench/core/format.hpp"
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "linear_model.hpp"
#include "tiltbench/estimators/bootstrap.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/sweep.hpp"

namespace tiltbench::est::detail {

// A feature of V(θ) = A + B sin(θ + φ0 + E): an extremum (dV/dθ = 0) where
// θ + φ0 = ±90°, a slope peak (d²V/dθ² = 0) where θ + φ0 = 0°, 180°.
struct Feature {
    double nominal_deg;  // where it is for E = 0
    bool extremum;       // false: slope peak
    const char* name() const { return extremum ? "extremum" : "slope_peak"; }
};

// The features whose nominal angle lies within the sweep's range widened by
// the search half-width, in order of angle (each base angle repeated every
// 360° across a long tumble).
inline std::vector<Feature> features_in(const Sweep& s, bool with_slope_peaks, double margin_deg) {
    std::vector<Feature> out;
    // Within the bounds prepare_sweep() holds angles to, so that the number of
    // features (and of plans) stays a handful whatever the data say.
    const double bound = kMaxAbsAngleDeg + std::min(std::fabs(margin_deg), kMaxAbsAngleDeg);
    const double lo = std::max(s.angle_deg.front() - margin_deg, -bound);
    const double hi = std::min(s.angle_deg.back() + margin_deg, bound);
    const double bases[] = {-90.0, 0.0, 90.0, 180.0};
    for (double base : bases) {
        const bool extremum = base == -90.0 || base == 90.0;
        if (!extremum && !with_slope_peaks) continue;
        const double n0 = wrap180_deg(base - s.nominal_phase_deg);
        for (double n = n0 - 360.0 * std::ceil((n0 - lo) / 360.0); n <= hi; n += 360.0)
            if (n >= lo) out.push_back({n, extremum});
    }
    std::sort(out.begin(), out.end(), [](const Feature& a, const Feature& b) { return a.nominal_deg < b.nominal_deg; });
    return out;
}

// The zone searched for a feature: nominal ± half-width, cut to where the
// method has data [have_lo, have_hi]. It must still reach kMinZoneHalfWidthDeg
// either side of nominal, or the sweep does not reach the feature.
inline constexpr double kMinZoneHalfWidthDeg = 3.0;
struct Zone {
    bool covered;
    double lo_deg, hi_deg;
    double have_lo_deg, have_hi_deg;
};
inline Zone search_zone(const Feature& f, double half_width_deg, double have_lo, double have_hi) {
    const double margin = std::min(kMinZoneHalfWidthDeg, half_width_deg);
    const double lo = std::max(f.nominal_deg - half_width_deg, have_lo);
    const double hi = std::min(f.nominal_deg + half_width_deg, have_hi);
    return {lo <= f.nominal_deg - margin && hi >= f.nominal_deg + margin, lo, hi, have_lo, have_hi};
}
inline std::string zone_error(const Feature& f, double half_width_deg, const Zone& z, const char* have) {
    std::string buf;
    buf = strformat("the sweep does not reach the %s near %+.0f deg: the search needs %+.1f to %+.1f deg (at least "
                  "%+.1f to %+.1f), %s %+.1f to %+.1f deg",
                  f.extremum ? "extremum" : "slope peak", f.nominal_deg, f.nominal_deg - half_width_deg,
                  f.nominal_deg + half_width_deg, f.nominal_deg - std::min(kMinZoneHalfWidthDeg, half_width_deg),
                  f.nominal_deg + std::min(kMinZoneHalfWidthDeg, half_width_deg), have, z.have_lo_deg,
                  z.have_hi_deg);
    return buf;
}

// The replicates of one position: their spread, and how well a finite
// number of them knows it. For R replicates with kurtosis κ = m₄/s⁴,
// var(s²) ≈ s⁴(κ − 1)/R, so the relative sd of s is ½√((κ − 1)/R)
// (1/√(2R) for a normal, κ = 3; a uniform's κ = 1.8 gives less).
struct ReplicateStats {
    std::vector<double> xs;
    void add(double x) { xs.push_back(x); }
    std::size_t n() const { return xs.size(); }
    double mean() const {
        double m = 0.0;
        for (double x : xs) m += x;
        return m / static_cast<double>(xs.size());
    }
    double stddev() const {
        if (xs.size() < 2) return kNaN;
        const double m = mean();
        double m2 = 0.0;
        for (double x : xs) m2 += (x - m) * (x - m);
        return std::sqrt(m2 / static_cast<double>(xs.size() - 1));
    }
    double stddev_rel_sd() const {
        if (xs.size() < 2) return kNaN;
        const double m = mean(), r = static_cast<double>(xs.size());
        double m2 = 0.0, m4 = 0.0;
        for (double x : xs) {
            const double d2 = (x - m) * (x - m);
            m2 += d2 / r;
            m4 += d2 * d2 / r;
        }
        if (!(m2 > 0.0)) return 0.0;
        return 0.5 * std::sqrt(std::max(m4 / (m2 * m2) - 1.0, 0.0) / r);
    }
};

// Calls on_replicate(v*) `replicates` times with v* = fitted sine model +
// resampled residuals. Returns false when the sine model cannot be fitted.
template <class F>
bool residual_bootstrap(const Sweep& s, const BootstrapOptions& opt, F&& on_replicate) {
    const Trig t(s);
    const auto fit = fit_harmonics<3>(s, t, s.output_v.data());
    if (!fit.ok) return false;
    const std::size_t n = s.size();
    const double inflate = std::sqrt(static_cast<double>(n) / static_cast<double>(fit.dof));
    std::vector<double> fitted(n), resid(n), v(n);
    for (std::size_t i = 0; i < n; ++i) {
        fitted[i] = fit.fitted(t, i);
        const double r = (s.output_v[i] - fitted[i]) * inflate;
        resid[i] = s.weighted() ? r / s.sigma_v[i] : r;  // standardised on weighted sweeps
    }
    std::mt19937_64 rng(opt.seed);
    for (int k = 0; k < opt.replicates; ++k) {
        for (std::size_t i = 0; i < n; ++i) {
            const double r = resid[static_cast<std::size_t>(rng() % n)];
            v[i] = fitted[i] + (s.weighted() ? r * s.sigma_v[i] : r);
        }
        on_replicate(v);
    }
    return true;
}

// Fill each position's uncertainty from the bootstrap replicates, pick the
// headline (smallest uncertainty among the positions most replicates could
// measure) and fill the estimate. `locate(v, k)` is the point estimator of
// feature k.
// `floor_deg(k)`: an uncertainty no noise level goes below for feature k (a
// method that answers on the grid of the angles: replicates agreeing on one
// grid position say nothing of where between the points the feature is);
// added in quadrature to the bootstrap's spread.
inline double no_floor(std::size_t) { return 0.0; }

// The relative sd of a bootstrap u = √(spread² + floor²): the spread's, from
// its finite replicates and from the noise level the replicates resampled
// (the sweep's estimate of it, or the residuals' 1/√(2 dof) with the seven
// terms of fit_harmonics<3>), scaled by the spread's share of u².
inline double spread_rel_sd(const Sweep& s, const ReplicateStats& r, double u_deg) {
    const double spread = r.stddev();
    if (!(spread > 0.0) || !(u_deg > 0.0)) return 0.0;
    const double dof = std::max(static_cast<double>(s.size()) - 7.0, 1.0);
    const double noise = s.sigma_v_rel_sd > 0.0 ? s.sigma_v_rel_sd : 1.0 / std::sqrt(2.0 * dof);
    return std::hypot(r.stddev_rel_sd(), noise) * (spread * spread) / (u_deg * u_deg);
}

template <class Locate, class Floor = double (*)(std::size_t)>
void finish_positions(Estimate& e, const Sweep& s, const std::vector<Feature>& feats,
                      const BootstrapOptions& boot, Locate&& locate, Floor floor_deg = no_floor) {
    // The fraction of replicates that must locate a position for its spread
    // to be its uncertainty.
    constexpr double kMinReplicateSuccess = 0.9;
    std::vector<ReplicateStats> stats(feats.size());
    if (boot.replicates > 0) {
        residual_bootstrap(s, boot, [&](const std::vector<double>& v) {
            for (std::size_t k = 0; k < feats.size(); ++k) {
                if (!e.positions[k].ok) continue;
                const Position p = locate(v.data(), k);
                if (p.ok) stats[k].add(p.misalignment_deg);
            }
        });
    }
    int best = -1;
    bool best_reliable = false;
    for (std::size_t k = 0; k < feats.size(); ++k) {
        Position& p = e.positions[k];
        if (!p.ok) continue;
        bool reliable = false;
        if (boot.replicates > 0) {
            const double success = static_cast<double>(stats[k].n()) / boot.replicates;
            p.uncertainty_deg = std::hypot(stats[k].stddev(), floor_deg(k));
            p.values.push_back({"bootstrap_success_fraction", success});
            p.values.push_back({"bootstrap_spread_deg", stats[k].stddev()});
            if (floor_deg(k) > 0) p.values.push_back({"grid_floor_deg", floor_deg(k)});
            reliable = success >= kMinReplicateSuccess && std::isfinite(p.uncertainty_deg);
            if (!reliable) {
                std::string buf;
                buf = strformat("near %+.1f deg only %.0f%% of bootstrap replicates located the %s: "
                              "its uncertainty is underestimated",
                              p.near_deg, 100.0 * success, p.feature.c_str());
                e.notes.push_back(buf);
            }
        }
        const bool better =
            best < 0 || (reliable && !best_reliable) ||
            (reliable == best_reliable && std::isfinite(p.uncertainty_deg) &&
             !(p.uncertainty_deg >= e.positions[static_cast<std::size_t>(best)].uncertainty_deg));
        if (better) {
            best = static_cast<int>(k);
            best_reliable = reliable;
        }
    }
    if (best < 0) {
        e.failure = Failure::not_applicable;
        std::string why;
        for (const auto& p : e.positions) why += (why.empty() ? "" : "; ") + p.error;
        e.error = why;
        return;
    }
    const Position& h = e.positions[static_cast<std::size_t>(best)];
    e.failure = Failure::none;
    e.misalignment_deg = h.misalignment_deg;
    e.uncertainty_deg = h.uncertainty_deg;
    if (boot.replicates > 0) e.uncertainty_rel_sd = spread_rel_sd(s, stats[static_cast<std::size_t>(best)], e.uncertainty_deg);
    // On the grid: the replicates move the answer less than one step does (result.hpp, grid_limited).
    e.grid_limited = boot.replicates > 0 && floor_deg(static_cast<std::size_t>(best)) > stats[static_cast<std::size_t>(best)].stddev();
    if (e.grid_limited)
        e.notes.push_back(strformat("grid-limited: the noise moves this answer less than one step of the %.2g deg grid (spread %.3g, "
                                    "step/sqrt(12) %.3g deg): the data cannot place it within the step, so it is uninformative",
                                    floor_deg(static_cast<std::size_t>(best)) * std::sqrt(12.0),
                                    stats[static_cast<std::size_t>(best)].stddev(), floor_deg(static_cast<std::size_t>(best))));
    // The zone E was looked for in: E = nominal − found, found within it.
    double from = kNaN, to = kNaN;
    for (const auto& v : h.values) {
        if (v.name == "zone_from_deg") from = v.value;
        if (v.name == "zone_to_deg") to = v.value;
    }
    if (std::isfinite(from) && std::isfinite(to)) {
        e.zone_half_width_deg = 0.5 * (to - from);
        e.uninformed_u_deg = e.zone_half_width_deg / kSqrt3;  // one feature anywhere in the zone
    }
    std::string buf;
    buf = strformat("headline from the %s near %+.1f deg", h.feature.c_str(), h.near_deg);
    e.notes.push_back(buf);
    if (boot.replicates == 0) e.notes.push_back("no bootstrap replicates: uncertainty not estimated");
}

// Call once the estimate's uninformed u is final: when u alone is within the
// bound but u raised by twice its own relative sd is not, say so (the reason
// informative() says no; docs/metrology.md, "Informative or not").
inline void note_informative_margin(Estimate& e) {
    if (!e.ok() || e.grid_limited || e.informative()) return;
    const double bound = Estimate::kInformativeFraction * e.uninformed_u_deg;
    if (!(e.uncertainty_deg < bound)) return;
    e.notes.push_back(strformat("uninformative: u %.3g deg is below the bound %.3g deg (0.8 of a guess over the zone), "
                                "but not by twice its own uncertainty (%.0f %%: the bootstrap's replicates and the "
                                "noise level it resampled)",
                                e.uncertainty_deg, bound, 100.0 * e.uncertainty_rel_sd));
}

inline std::string deg_list(const std::vector<double>& xs) {
    std::string out;
    std::string buf;
    for (double x : xs) {
        buf = strformat("%s%+.2f", out.empty() ? "" : ", ", x);
        out += buf;
    }
    return out;
}

}  // namespace tiltbench::est::detail
