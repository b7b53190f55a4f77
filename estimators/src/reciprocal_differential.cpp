#include "tiltbench/estimators/reciprocal_differential.hpp"

#include "tiltbench/core/format.hpp"
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "derivative_common.hpp"

namespace tiltbench::est {
namespace {

using detail::Feature;

Position locate(const Sweep& s, const double* v, const Feature& f, double half_width_deg) {
    Position p;
    p.near_deg = f.nominal_deg;
    p.feature = f.name();
    const std::size_t n = s.size();
    std::string buf;
    const auto z = detail::search_zone(f, half_width_deg, s.angle_deg.front(), s.angle_deg.back());
    if (!z.covered) {
        p.error = detail::zone_error(f, half_width_deg, z, "the sweep covers");
        return p;
    }
    const double lo = z.lo_deg, hi = z.hi_deg;
    // (dV/dθ)⁻¹ from raw differences at the midpoints; the largest positive
    // and the most negative are the two sides of the asymptote.
    double best_pos = 0.0, best_neg = 0.0, m_pos = kNaN, m_neg = kNaN;
    for (std::size_t j = 0; j + 1 < n; ++j) {
        const double m = 0.5 * (s.angle_deg[j] + s.angle_deg[j + 1]);
        if (m < lo || m > hi) continue;
        const double d = (v[j + 1] - v[j]) / (s.angle_deg[j + 1] - s.angle_deg[j]);
        if (d == 0.0) {  // the asymptote itself
            m_pos = m_neg = m;
            best_pos = best_neg = 0.0;
            break;
        }
        const double r = 1.0 / d;
        if (r > best_pos) {
            best_pos = r;
            m_pos = m;
        }
        if (r < best_neg) {
            best_neg = r;
            m_neg = m;
        }
    }
    if (std::isnan(m_pos) || std::isnan(m_neg)) {
        buf = strformat("(dV/dθ)⁻¹ has no asymptote within %+.1f..%+.1f deg: dV/dθ keeps one sign there "
                      "(|E| too large?)",
                      lo, hi);
        p.error = buf;
        return p;
    }
    p.ok = true;
    p.found_deg = 0.5 * (m_pos + m_neg);
    p.misalignment_deg = f.nominal_deg - p.found_deg;
    // The widest step between the points of the zone: the grid the answer is on.
    double step = 0.0;
    for (std::size_t j = 0; j + 1 < n; ++j)
        if (s.angle_deg[j + 1] >= lo && s.angle_deg[j] <= hi) step = std::max(step, s.angle_deg[j + 1] - s.angle_deg[j]);
    p.values = {{"positive_peak_deg", m_pos}, {"negative_peak_deg", m_neg}, {"zone_from_deg", lo},
                {"zone_to_deg", hi},        {"grid_step_deg", step}};
    return p;
}

}  // namespace

Estimate reciprocal_differential(const Sweep& s, const DerivativeOptions& o, const BootstrapOptions& boot) {
    if (!(o.search_half_width_deg > 0.0 && o.search_half_width_deg <= 45.0))
        return Estimate::failed(kReciprocalDifferential, Failure::invalid_input,
                                "the search half-width must be in (0, 45] deg");
    if (boot.replicates < 0)
        return Estimate::failed(kReciprocalDifferential, Failure::invalid_input,
                                "bootstrap replicates must be >= 0");
    const auto feats = detail::features_in(s, false, o.search_half_width_deg);
    if (feats.empty()) {
        std::string buf;
        buf = strformat("the sweep (%+.1f..%+.1f deg) does not reach an extremum of V (near %+.0f or %+.0f deg)",
                      s.angle_deg.front(), s.angle_deg.back(), wrap180_deg(-90.0 - s.nominal_phase_deg),
                      wrap180_deg(90.0 - s.nominal_phase_deg));
        return Estimate::failed(kReciprocalDifferential, Failure::not_applicable, buf);
    }
    Estimate e;
    e.estimator = kReciprocalDifferential;
    e.points_used = s.size();
    const double hw = o.search_half_width_deg;
    auto loc = [&](const double* v, std::size_t k) { return locate(s, v, feats[k], hw); };
    for (std::size_t k = 0; k < feats.size(); ++k) e.positions.push_back(loc(s.output_v.data(), k));
    for (const auto& p : e.positions) {
        if (!p.ok) continue;
        // Left of a minimum dV/dθ < 0, so the negative peak comes first; the
        // other way round at a maximum. Reversed, noise made the peaks.
        const bool minimum = wrap180_deg(p.near_deg + s.nominal_phase_deg) < 0;
        const double pos = p.values[0].value, neg = p.values[1].value;
        if (pos != neg && ((neg < pos) != minimum)) {
            std::string buf;
            buf = strformat("near %+.0f deg the reciprocal peaks are in reverse order (+ve at %+.1f, -ve at %+.1f "
                          "deg): noise dominates this estimate",
                          p.near_deg, pos, neg);
            e.notes.push_back(buf);
        }
    }
    // The peaks are midpoints of the points: the answer moves in steps of the
    // grid, and its uncertainty is at least that of a uniform error over one
    // step, Δ/√12 (with a coarse grid every replicate may agree exactly).
    auto grid_step = [](const Position& p) {
        for (const auto& v : p.values)
            if (v.name == "grid_step_deg") return v.value;
        return 0.0;
    };
    auto grid_floor = [&](std::size_t k) { return grid_step(e.positions[k]) / std::sqrt(12.0); };
    detail::finish_positions(e, s, feats, boot, loc, grid_floor);
    // The answer is the midpoint of two peaks: with no information, each
    // anywhere in the zone, their mean is triangular, sd h/√6.
    if (e.ok()) e.uninformed_u_deg = e.zone_half_width_deg / std::sqrt(6.0);
    detail::note_informative_margin(e);
    for (std::size_t k = 0; k < e.positions.size(); ++k) {
        const auto& p = e.positions[k];
        if (p.ok && std::isfinite(p.uncertainty_deg) && grid_floor(k) > 0.5 * p.uncertainty_deg) {
            std::string buf;
            buf = strformat("near %+.0f deg the %.2g deg grid of the points limits this estimate (u includes step/sqrt(12))",
                          p.near_deg, grid_step(p));
            e.notes.push_back(buf);
        }
    }
    return e;
}

}  // namespace tiltbench::est
