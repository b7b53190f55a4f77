#include "tiltbench/estimators/differential.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>

#include "derivative_common.hpp"

namespace tiltbench::est {
namespace {

using detail::Feature;
constexpr int kMaxPolynomialOrder = 4;
using SmallMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxPolynomialOrder + 1,
                               kMaxPolynomialOrder + 1>;
using SmallVec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxPolynomialOrder + 1, 1>;
constexpr int kBisectionSteps = 64;

// Savitzky–Golay derivative of order `deriv` (1 or 2) at sample i: the
// least-squares polynomial of order p in x = θ − θᵢ over the window centred
// on i, differentiated at x = 0. Per degree (or degree²).
double sg_derivative(const Sweep& s, const double* v, std::size_t i, std::size_t half, int p, int deriv) {
    const double scale = std::max(s.angle_deg[i + half] - s.angle_deg[i], s.angle_deg[i] - s.angle_deg[i - half]);
    const int m = p + 1;
    SmallMat ata = SmallMat::Zero(m, m);
    SmallVec atb = SmallVec::Zero(m);
    double pw[2 * kMaxPolynomialOrder + 1];
    for (std::size_t j = i - half; j <= i + half; ++j) {
        const double x = (s.angle_deg[j] - s.angle_deg[i]) / scale;
        pw[0] = 1.0;
        for (int k = 1; k <= 2 * p; ++k) pw[k] = pw[k - 1] * x;
        for (int a = 0; a < m; ++a) {
            atb(a) += pw[a] * v[j];
            for (int b = 0; b < m; ++b) ata(a, b) += pw[a + b];
        }
    }
    const SmallVec c = ata.ldlt().solve(atb);
    return deriv == 1 ? c(1) / scale : 2.0 * c(2) / (scale * scale);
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

Position locate(const Sweep& s, const double* v, const Feature& f, const DerivativeOptions& o) {
    Position p;
    p.near_deg = f.nominal_deg;
    p.feature = f.name();
    const std::size_t n = s.size();
    const std::size_t half = static_cast<std::size_t>(o.window_points / 2);
    const int deriv = f.extremum ? 1 : 2;
    const char* dname = f.extremum ? "dV/dθ" : "d²V/dθ²";
    if (!f.extremum && o.polynomial_order < 2) {
        p.error = "a polynomial of order 1 has no second derivative: no slope peak";
        return p;
    }
    if (n < 2 * half + 1) {
        p.error = std::to_string(n) + " points are fewer than the " + std::to_string(o.window_points) +
                  "-point window";
        return p;
    }
    // The zone searched: ± the half-width around nominal, where the window
    // gives a derivative.
    const auto z = detail::search_zone(f, o.search_half_width_deg, s.angle_deg[half], s.angle_deg[n - 1 - half]);
    if (!z.covered) {
        p.error = detail::zone_error(f, o.search_half_width_deg, z, "the window gives dV/dθ");
        return p;
    }
    const double lo = z.lo_deg, hi = z.hi_deg;
    p.values = {{"zone_from_deg", lo}, {"zone_to_deg", hi}};
    std::size_t i0 = half;
    while (s.angle_deg[i0] < lo) ++i0;
    std::size_t i1 = n - 1 - half;
    while (s.angle_deg[i1] > hi) --i1;
    if (i1 <= i0) {
        p.error = "fewer than two samples within the search zone";
        return p;
    }
    const std::size_t j0 = std::max(half, i0 - 1), j1 = std::min(n - 1 - half, i1 + 1);
    std::vector<double> dd(j1 - j0 + 1);
    auto D = [&](std::size_t j) -> double& { return dd[j - j0]; };
    for (std::size_t j = j0; j <= j1; ++j) D(j) = sg_derivative(s, v, j, half, o.polynomial_order, deriv);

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
    char buf[320];
    if (roots.empty()) {
        std::snprintf(buf, sizeof buf,
                      "%s does not change sign within %+.1f..%+.1f deg: no %s there (|E| too large?)", dname, lo,
                      hi, f.extremum ? "extremum" : "slope peak");
        p.error = buf;
        return p;
    }
    if (roots.size() > 1) {
        std::snprintf(buf, sizeof buf,
                      "%zu sign changes of %s near %+.0f deg (at %s deg): noise; widen the window (now %d points)",
                      roots.size(), dname, f.nominal_deg, detail::deg_list(roots).c_str(), o.window_points);
        p.error = buf;
        return p;
    }
    // The direction the model's derivative crosses zero at this feature:
    // dV/dθ = B cos(θ+φ0+E) rises at θ+φ0 = −90, falls at +90;
    // d²V/dθ² = −B sin(θ+φ0+E) falls at 0, rises at 180.
    const double base = wrap180_deg(f.nominal_deg + s.nominal_phase_deg);
    const int expected = (f.extremum ? (base < 0 ? 1 : -1) : (std::fabs(base) < 90.0 ? -1 : 1));
    if (directions.front() != expected) {
        std::snprintf(buf, sizeof buf,
                      "%s crosses zero the wrong way at %+.2f deg for the %s near %+.0f deg: "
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
    if (o.window_points < 3 || o.window_points % 2 == 0)
        return "the window must be an odd number of points >= 3, not " + std::to_string(o.window_points);
    if (o.polynomial_order < 1 || o.polynomial_order > kMaxPolynomialOrder)
        return "the polynomial order must be 1 to " + std::to_string(kMaxPolynomialOrder) + ", not " +
               std::to_string(o.polynomial_order);
    if (o.window_points < o.polynomial_order + 2)
        return "a " + std::to_string(o.window_points) + "-point window cannot smooth with a polynomial of order " +
               std::to_string(o.polynomial_order);
    if (!(o.search_half_width_deg > 0.0 && o.search_half_width_deg <= 45.0))
        return "the search half-width must be in (0, 45] deg";
    return {};
}

Estimate differential(const Sweep& s, const DerivativeOptions& o, const BootstrapOptions& boot) {
    if (auto err = check_options(o); !err.empty())
        return Estimate::failed(kDifferential, Failure::invalid_input, err);
    if (boot.replicates < 0)
        return Estimate::failed(kDifferential, Failure::invalid_input, "bootstrap replicates must be >= 0");
    const auto feats = detail::features_in(s, true, o.search_half_width_deg);
    if (feats.empty()) {
        char buf[200];
        std::snprintf(buf, sizeof buf,
                      "the sweep (%+.1f..%+.1f deg) contains no extremum or slope peak of V",
                      s.angle_deg.front(), s.angle_deg.back());
        return Estimate::failed(kDifferential, Failure::not_applicable, buf);
    }
    Estimate e;
    e.estimator = kDifferential;
    e.points_used = s.size();
    auto loc = [&](const double* v, const Feature& f) { return locate(s, v, f, o); };
    for (const auto& f : feats) e.positions.push_back(loc(s.output_v.data(), f));
    detail::finish_positions(e, s, feats, boot, loc);
    return e;
}

}  // namespace tiltbench::est
