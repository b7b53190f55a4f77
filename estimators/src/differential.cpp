#include "tiltbench/estimators/differential.hpp"

#include "tiltbench/core/format.hpp"
#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <optional>

#include "derivative_common.hpp"

namespace tiltbench::est {
namespace {

using detail::Feature;
constexpr int kMaxPolynomialOrder = 4;
using SmallMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxPolynomialOrder + 1,
                               kMaxPolynomialOrder + 1>;
using SmallVec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxPolynomialOrder + 1, 1>;
constexpr int kBisectionSteps = 64;
// Windows whose offsets agree to this fraction of their span share weights.
constexpr double kSameSpacingRelative = 1e-12;

// Savitzky–Golay weights at sample i over the window [lo, hi]: the
// least-squares polynomial of order p in x = θ − θᵢ, differentiated `deriv`
// times (1 or 2) at x = 0, is Σⱼ wⱼ Vⱼ. Per degree (or degree²). They depend
// on the angles only, so one set serves every bootstrap replicate.
void sg_weights(const Sweep& s, std::size_t i, std::size_t lo, std::size_t hi, int p, int deriv, double* w) {
    const double scale = std::max(s.angle_deg[hi] - s.angle_deg[i], s.angle_deg[i] - s.angle_deg[lo]);
    const int m = p + 1;
    SmallMat ata = SmallMat::Zero(m, m);
    double pw[2 * kMaxPolynomialOrder + 1];
    for (std::size_t j = lo; j <= hi; ++j) {
        const double x = (s.angle_deg[j] - s.angle_deg[i]) / scale;
        pw[0] = 1.0;
        for (int k = 1; k <= 2 * p; ++k) pw[k] = pw[k - 1] * x;
        for (int a = 0; a < m; ++a)
            for (int b = 0; b < m; ++b) ata(a, b) += pw[a + b];
    }
    SmallVec unit = SmallVec::Zero(m);
    unit(deriv) = deriv == 1 ? 1.0 / scale : 2.0 / (scale * scale);
    const SmallVec a = ata.ldlt().solve(unit);  // the row of (XᵀX)⁻¹ for the coefficient, scaled
    for (std::size_t j = lo; j <= hi; ++j) {
        const double x = (s.angle_deg[j] - s.angle_deg[i]) / scale;
        double sum = 0.0, xk = 1.0;
        for (int k = 0; k < m; ++k, xk *= x) sum += a(k) * xk;
        w[j - lo] = sum;
    }
}

// What locating one feature needs that does not depend on the outputs: the
// zone, and the derivative weights at each sample that may be used (sample j
// of the rows i0 − 1 .. i1 + 1: its window from[j] .. from[j] + len[j] − 1).
struct Plan {
    Position base;  // near_deg, feature; error set when the feature cannot be searched
    std::size_t i0 = 0, i1 = 0, j0 = 0, j1 = 0;
    std::vector<std::size_t> from, len, at;  // per row: the window's first sample, its length, its weights' offset
    std::vector<double> weights;
    double lo = 0.0, hi = 0.0;
    int min_points = 0, max_points = 0;  // the windows' sizes in samples
};

// A whole window (±half_deg) fits around θ_i within the data.
constexpr double kWindowEdgeTolDeg = 1e-9;

Plan make_plan(const Sweep& s, const Feature& f, const DerivativeOptions& o) {
    Plan plan;
    Position& p = plan.base;
    p.near_deg = f.nominal_deg;
    p.feature = f.name();
    const std::size_t n = s.size();
    const double half = 0.5 * o.window_deg;
    if (!f.extremum && o.polynomial_order < 2) {
        p.error = "a polynomial of order 1 has no second derivative: no slope peak";
        return plan;
    }
    // The zone searched: ± the half-width around nominal, where a whole window gives a derivative.
    const double have_lo = s.angle_deg.front() + half, have_hi = s.angle_deg.back() - half;
    if (have_lo >= have_hi) {
        p.error = strformat("the %.1f deg window is wider than the sweep (%+.1f..%+.1f deg)", o.window_deg,
                            s.angle_deg.front(), s.angle_deg.back());
        return plan;
    }
    const auto z = detail::search_zone(f, o.search_half_width_deg, have_lo, have_hi);
    if (!z.covered) {
        p.error = detail::zone_error(f, o.search_half_width_deg, z, "the window gives dV/dθ");
        return plan;
    }
    plan.lo = z.lo_deg;
    plan.hi = z.hi_deg;
    std::size_t i0 = 0;
    while (i0 < n && s.angle_deg[i0] < plan.lo) ++i0;
    std::size_t i1 = n - 1;
    while (i1 > 0 && s.angle_deg[i1] > plan.hi) --i1;
    if (i0 >= n || i1 <= i0) {
        p.error = "fewer than two samples within the search zone";
        return plan;
    }
    plan.i0 = i0;
    plan.i1 = i1;
    // One row either side for the cubic interpolation, where a whole window still fits.
    const auto fits = [&](std::size_t j) {
        return s.angle_deg[j] - half >= s.angle_deg.front() - kWindowEdgeTolDeg &&
               s.angle_deg[j] + half <= s.angle_deg.back() + kWindowEdgeTolDeg;
    };
    plan.j0 = i0 > 0 && fits(i0 - 1) ? i0 - 1 : i0;
    plan.j1 = i1 + 1 < n && fits(i1 + 1) ? i1 + 1 : i1;
    const int deriv = f.extremum ? 1 : 2;
    std::size_t lo = 0, hi = 0;
    plan.min_points = static_cast<int>(n);
    for (std::size_t j = plan.j0; j <= plan.j1; ++j) {
        while (s.angle_deg[lo] < s.angle_deg[j] - half - kWindowEdgeTolDeg) ++lo;
        if (hi < j) hi = j;
        while (hi + 1 < n && s.angle_deg[hi + 1] <= s.angle_deg[j] + half + kWindowEdgeTolDeg) ++hi;
        const std::size_t len = hi - lo + 1;
        plan.min_points = std::min(plan.min_points, static_cast<int>(len));
        plan.max_points = std::max(plan.max_points, static_cast<int>(len));
        if (static_cast<int>(len) < std::max(o.min_window_points, o.polynomial_order + 2)) {
            p.error = strformat("the %.1f deg window around %+.2f deg holds %zu samples, fewer than %d: widen the window "
                                "or sweep denser there",
                                o.window_deg, s.angle_deg[j], len, std::max(o.min_window_points, o.polynomial_order + 2));
            return plan;
        }
        plan.from.push_back(lo);
        plan.len.push_back(len);
        // Where the window's spacing repeats that of the row before (uniform
        // steps), so do the weights: the row shares them.
        if (j > plan.j0 && plan.len[j - plan.j0 - 1] == len) {
            const std::size_t plo = plan.from[j - plan.j0 - 1];
            const double tol = kSameSpacingRelative * (s.angle_deg[hi] - s.angle_deg[lo]);
            bool same = true;
            for (std::size_t k = 0; same && k < len; ++k)
                same = std::fabs((s.angle_deg[lo + k] - s.angle_deg[j]) - (s.angle_deg[plo + k] - s.angle_deg[j - 1])) <= tol;
            if (same) {
                plan.at.push_back(plan.at.back());
                continue;
            }
        }
        plan.at.push_back(plan.weights.size());
        plan.weights.resize(plan.weights.size() + len);
        sg_weights(s, j, lo, hi, o.polynomial_order, deriv, &plan.weights[plan.at.back()]);
    }
    p.values = {{"zone_from_deg", plan.lo},
                {"zone_to_deg", plan.hi},
                {"window_deg", o.window_deg},
                {"window_min_points", static_cast<double>(plan.min_points)},
                {"window_max_points", static_cast<double>(plan.max_points)}};
    return plan;
}

// The root in [x[1], x[2]] of the cubic through four points (x[k], y[k]),
// y[1] and y[2] of opposite signs; by bisection on the interpolant.
double cubic_root(const double* x, const double* y) {
    auto poly = [&](double t) {
        double sum = 0.0;
        for (int a = 0; a < 4; ++a) {
            double l = y[a];
            for (int b = 0; b < 4; ++b)
                if (b != a) l *= (t - x[b]) / (x[a] - x[b]);
            sum += l;
        }
        return sum;
    };
    double lo = x[1], hi = x[2];
    const double sign_lo = y[1] < 0 ? -1.0 : 1.0;
    for (int it = 0; it < kBisectionSteps; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (poly(mid) * sign_lo > 0) lo = mid;
        else hi = mid;
    }
    return 0.5 * (lo + hi);
}

Position locate(const Sweep& s, const double* v, const Feature& f, const Plan& plan, const DerivativeOptions& o) {
    Position p = plan.base;
    if (!p.error.empty()) return p;
    const char* dname = f.extremum ? "dV/dθ" : "d²V/dθ²";
    const double lo = plan.lo, hi = plan.hi;
    const std::size_t i0 = plan.i0, i1 = plan.i1, j0 = plan.j0, j1 = plan.j1;
    double d_stack[64];
    std::vector<double> d_heap;
    double* dd = d_stack;
    if (j1 - j0 + 1 > std::size(d_stack)) {
        d_heap.resize(j1 - j0 + 1);
        dd = d_heap.data();
    }
    for (std::size_t j = j0; j <= j1; ++j) {
        const double* w = &plan.weights[plan.at[j - j0]];
        const double* x = v + plan.from[j - j0];
        double sum = 0.0;
        for (std::size_t k = 0; k < plan.len[j - j0]; ++k) sum += w[k] * x[k];
        dd[j - j0] = sum;
    }
    auto D = [&](std::size_t j) { return dd[j - j0]; };

    // Sign changes between consecutive samples of the zone.
    std::vector<double> roots;
    std::vector<int> directions;  // +1 rising through zero, -1 falling
    for (std::size_t k = i0; k <= i1; ++k) {
        if (D(k) == 0.0) {
            roots.push_back(s.angle_deg[k]);
            const double before = k > j0 ? D(k - 1) : 0.0, after = k < j1 ? D(k + 1) : 0.0;
            directions.push_back(after > before ? 1 : -1);
            continue;
        }
        if (k == i1 || D(k + 1) == 0.0 || (D(k) < 0.0) == (D(k + 1) < 0.0)) continue;
        double root;
        if (k > j0 && k + 2 <= j1) {
            const double x[4] = {s.angle_deg[k - 1], s.angle_deg[k], s.angle_deg[k + 1], s.angle_deg[k + 2]};
            const double y[4] = {D(k - 1), D(k), D(k + 1), D(k + 2)};
            root = cubic_root(x, y);
        } else {
            root = s.angle_deg[k] - D(k) * (s.angle_deg[k + 1] - s.angle_deg[k]) / (D(k + 1) - D(k));
        }
        roots.push_back(root);
        directions.push_back(D(k + 1) > D(k) ? 1 : -1);
    }
    std::string buf;
    if (roots.empty()) {
        buf = strformat("%s does not change sign within %+.1f..%+.1f deg: no %s there (|E| too large?)", dname, lo,
                      hi, f.extremum ? "extremum" : "slope peak");
        p.error = buf;
        return p;
    }
    if (roots.size() > 1) {
        buf = strformat("%zu sign changes of %s near %+.0f deg (at %s deg): noise; widen the window (now %.1f deg)",
                      roots.size(), dname, f.nominal_deg, detail::deg_list(roots).c_str(), o.window_deg);
        p.error = buf;
        return p;
    }
    // The direction the model's derivative crosses zero at this feature:
    // dV/dθ = B cos(θ+φ0+E) rises at θ+φ0 = −90, falls at +90;
    // d²V/dθ² = −B sin(θ+φ0+E) falls at 0, rises at 180.
    const double base = wrap180_deg(f.nominal_deg + s.nominal_phase_deg);
    const int expected = (f.extremum ? (base < 0 ? 1 : -1) : (std::fabs(base) < 90.0 ? -1 : 1));
    if (directions.front() != expected) {
        buf = strformat("%s crosses zero the wrong way at %+.2f deg for the %s near %+.0f deg: "
                      "check the nominal phase",
                      dname, roots.front(), f.extremum ? "extremum" : "slope peak", f.nominal_deg);
        p.error = buf;
        return p;
    }
    p.ok = true;
    p.found_deg = roots.front();
    p.misalignment_deg = f.nominal_deg - p.found_deg;
    return p;
}

}  // namespace

std::string check_options(const DerivativeOptions& o) {
    if (!(o.window_deg > 0.0 && o.window_deg <= 90.0))
        return strformat("the window must span more than 0 and at most 90 deg, not %g", o.window_deg);
    if (o.polynomial_order < 1 || o.polynomial_order > kMaxPolynomialOrder)
        return "the polynomial order must be 1 to " + std::to_string(kMaxPolynomialOrder) + ", not " +
               std::to_string(o.polynomial_order);
    if (o.min_window_points < o.polynomial_order + 2 || o.min_window_points > 10000)
        return "a window of at least " + std::to_string(o.min_window_points) +
               " samples cannot smooth with a polynomial of order " + std::to_string(o.polynomial_order) +
               " (it needs at least " + std::to_string(o.polynomial_order + 2) + ")";
    if (!(o.search_half_width_deg > 0.0 && o.search_half_width_deg <= 45.0))
        return "the search half-width must be in (0, 45] deg";
    if (o.max_window_points < 2 * o.min_window_points || o.max_window_points > 100000)
        return "the most samples a window holds must be from twice the least (" + std::to_string(2 * o.min_window_points) +
               ") to 100000, not " + std::to_string(o.max_window_points);
    return {};
}

namespace {

// Data denser than the window needs, binned so that a window of window_deg
// holds at most max_window_points bins: m = ⌈most / max⌉ points a bin.
std::optional<Sweep> dense_binned(const Sweep& s, const DerivativeOptions& o) {
    const std::size_t most = most_points_within(s, o.window_deg), cap = static_cast<std::size_t>(o.max_window_points);
    if (most <= cap) return std::nullopt;
    return binned(s, (most + cap - 1) / cap);
}

}  // namespace

DerivativeSeries derivative_series(const Sweep& raw, const DerivativeOptions& o) {
    DerivativeSeries out;
    if (!check_options(o).empty() || raw.size() < 2) return out;
    const auto dense = dense_binned(raw, o);
    const Sweep& s = dense ? *dense : raw;
    const double half = 0.5 * o.window_deg;
    const std::size_t n = s.size();
    std::vector<double> w(n);
    std::size_t lo = 0, hi = 0, prev_i = 0, prev_lo = 0, prev_len = 0;  // the window whose weights w holds
    for (std::size_t i = 0; i < n; ++i) {
        if (s.angle_deg[i] - half < s.angle_deg.front() - kWindowEdgeTolDeg ||
            s.angle_deg[i] + half > s.angle_deg.back() + kWindowEdgeTolDeg)
            continue;
        while (s.angle_deg[lo] < s.angle_deg[i] - half - kWindowEdgeTolDeg) ++lo;
        if (hi < i) hi = i;
        while (hi + 1 < n && s.angle_deg[hi + 1] <= s.angle_deg[i] + half + kWindowEdgeTolDeg) ++hi;
        const std::size_t len = hi - lo + 1;
        if (static_cast<int>(len) < std::max(o.min_window_points, o.polynomial_order + 2)) continue;
        // Where the window's spacing repeats the last one's (uniform steps), so do its weights.
        bool same = prev_len == len;
        const double tol = kSameSpacingRelative * (s.angle_deg[hi] - s.angle_deg[lo]);
        for (std::size_t k = 0; same && k < len; ++k)
            same = std::fabs((s.angle_deg[lo + k] - s.angle_deg[i]) - (s.angle_deg[prev_lo + k] - s.angle_deg[prev_i])) <= tol;
        if (!same) sg_weights(s, i, lo, hi, o.polynomial_order, 1, w.data());
        prev_i = i;
        prev_lo = lo;
        prev_len = len;
        double d = 0.0;
        for (std::size_t j = lo; j <= hi; ++j) d += w[j - lo] * s.output_v[j];
        out.angle_deg.push_back(s.angle_deg[i]);
        out.dv_v_per_deg.push_back(d);
    }
    return out;
}

Estimate differential(const Sweep& raw, const DerivativeOptions& o, const BootstrapOptions& boot) {
    if (auto err = check_options(o); !err.empty())
        return Estimate::failed(kDifferential, Failure::invalid_input, err);
    const auto dense = dense_binned(raw, o);
    const Sweep& s = dense ? *dense : raw;
    if (boot.replicates < 0)
        return Estimate::failed(kDifferential, Failure::invalid_input, "bootstrap replicates must be >= 0");
    const auto feats = detail::features_in(s, true, o.search_half_width_deg);
    if (feats.empty()) {
        std::string buf;
        buf = strformat("the sweep (%+.1f..%+.1f deg) contains no extremum or slope peak of V",
                      s.angle_deg.front(), s.angle_deg.back());
        return Estimate::failed(kDifferential, Failure::not_applicable, buf);
    }
    Estimate e;
    e.estimator = kDifferential;
    e.points_used = raw.size();
    if (dense)
        e.notes.push_back(strformat("dense data: %zu points averaged %zu a bin, so that the %.1f deg window holds at most "
                                    "%d bins (docs/metrology.md, \"Dense data\")",
                                    raw.size(), (raw.size() + s.size() - 1) / s.size(), o.window_deg, o.max_window_points));
    std::vector<Plan> plans;
    for (const auto& f : feats) plans.push_back(make_plan(s, f, o));
    auto loc = [&](const double* v, std::size_t k) { return locate(s, v, feats[k], plans[k], o); };
    for (std::size_t k = 0; k < feats.size(); ++k) e.positions.push_back(loc(s.output_v.data(), k));
    detail::finish_positions(e, s, feats, boot, loc);
    detail::note_informative_margin(e);
    return e;
}

}  // namespace tiltbench::est
