#include "tiltbench/estimators/harmonic_fit.hpp"

#include "tiltbench/core/format.hpp"
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "internal.hpp"

namespace tiltbench::est {
namespace {

// Survival function of F(2, d2): P(X > f) = (1 + 2f/d2)^(−d2/2), exact for
// two numerator degrees of freedom (each harmonic adds two terms).
double f_test_p(double rss_reduced, double rss_full, int dof_full) {
    const double d2 = dof_full;
    const double f = ((rss_reduced - rss_full) / 2.0) / (rss_full / d2);
    if (!(f > 0.0)) return 1.0;
    return std::pow(1.0 + 2.0 * f / d2, -d2 / 2.0);
}

// The residual floor below which the data are noiseless and a test of a
// harmonic means nothing (relative to the amplitude, per point).
constexpr double kNoiselessRelative = 1e-10;

}  // namespace

template <int K>
static Estimate harmonic_fit_k(const Sweep& s, const detail::Trig& t, const HarmonicOptions& opt) {
    const auto full = detail::fit_harmonics<K>(s, t, s.output_v.data());
    const auto sine = detail::fit_harmonics<3>(s, t, s.output_v.data());
    if (!full.ok || !sine.ok)
        return Estimate::failed(kHarmonicFit, Failure::numerical,
                                "the normal equations are singular: the sweep's angles do not separate the "
                                "harmonics (a longer arc is needed)");
    const auto ph = detail::fundamental_phase(full);
    const auto ph_sine = detail::fundamental_phase(sine);
    Estimate e;
    e.estimator = kHarmonicFit;
    e.failure = Failure::none;
    e.misalignment_deg = wrap180_deg(ph.phase_rad * kDegPerRad - s.nominal_phase_deg);
    e.uncertainty_deg = ph.phase_u_rad * kDegPerRad;
    e.offset_v = full.coef(0);
    e.sensitivity_v_per_g = ph.amplitude;
    e.points_used = s.size();
    e.residual_rms_v = std::sqrt(full.rss_v2 / static_cast<double>(s.size()));
    e.fit = FitDiagnostics{};
    e.fit->residual_sigma_v = std::sqrt(full.rss_v2 / full.dof);
    e.fit->sensitivity_uncertainty_v_per_g = ph.amplitude_u;  // the fundamental's: B, whatever K2 is
    if (s.weighted()) e.fit->chi2_per_dof = full.sigma2;
    e.fit->angle_uncertainty_deg = detail::angle_part_u_deg(s, t, full);
    HarmonicDiagnostics h;
    detail::add_degrees_of_freedom(e, full.dof);

    const double alpha = ph.phase_rad;  // θ + α is the argument of g
    const double b = ph.amplitude;
    double sum_w = static_cast<double>(s.size());
    if (s.weighted()) {
        sum_w = 0.0;
        for (double sig : s.sigma_v) sum_w += 1.0 / (sig * sig);
    }
    const double floor = sum_w * std::pow(kNoiselessRelative * b, 2);
    auto p_of = [&](double rss_reduced, double rss_full, int dof) {
        return f_test_p(rss_reduced, std::max(rss_full, floor), dof);
    };

    const double k2 = -2.0 * (full.coef(4) * std::cos(2 * alpha) - full.coef(3) * std::sin(2 * alpha)) / b;
    h.k2_per_g = k2;
    h.second_harmonic_v = std::hypot(full.coef(3), full.coef(4));
    double p2;
    if constexpr (K == 5) {
        p2 = p_of(sine.rss_weighted, full.rss_weighted, full.dof);
    } else {
        const auto second = detail::fit_harmonics<5>(s, t, s.output_v.data());
        p2 = second.ok ? p_of(sine.rss_weighted, second.rss_weighted, second.dof) : 1.0;
        const double k3 =
            -4.0 * (full.coef(5) * std::cos(3 * alpha) + full.coef(6) * std::sin(3 * alpha)) / b;
        const double p3 = second.ok ? p_of(second.rss_weighted, full.rss_weighted, full.dof) : 1.0;
        h.k3_per_g2 = k3;
        h.third_harmonic_v = std::hypot(full.coef(5), full.coef(6));
        h.third_harmonic_p = p3;
        if (p3 < opt.significance_level) e.notes.push_back("3rd harmonic significant");
    }
    const bool significant = p2 < opt.significance_level;
    const double inflation = e.uncertainty_deg / (ph_sine.phase_u_rad * kDegPerRad);
    h.second_harmonic_p = p2;
    h.second_harmonic_significant = significant;
    h.uncertainty_inflation = inflation;
    e.harmonic = h;
    if (full.rss_weighted <= floor)
        e.notes.push_back("residuals at rounding level: no test of the harmonics");
    else if (significant)
        e.notes.push_back(strformat("2nd harmonic significant (p = %.2g, K2 = %.3g /g): the sensor is nonlinear; what that does to a linear fit on "
                      "this arc is its nonlinearity term",
                      p2, k2));
    else
        e.notes.push_back(strformat("2nd harmonic not significant (p = %.2g); fitting harmonics costs a factor %.1f in u(E) "
                      "(whether a linear fit may judge is its nonlinearity term's to say)",
                      p2, inflation));
    return e;
}

Estimate detail::harmonic_fit(const Sweep& s, const detail::Trig& t, const HarmonicOptions& opt) {
    if (opt.highest_harmonic != 2 && opt.highest_harmonic != 3)
        return Estimate::failed(kHarmonicFit, Failure::invalid_input,
                                "highest harmonic must be 2 or 3, not " + std::to_string(opt.highest_harmonic));
    if (!(opt.significance_level > 0.0 && opt.significance_level < 1.0))
        return Estimate::failed(kHarmonicFit, Failure::invalid_input, "significance level must be in (0, 1)");
    const double min_arc = kHarmonicMinArcDeg * (opt.highest_harmonic == 3 ? 1.5 : 1.0);
    const std::size_t params = opt.highest_harmonic == 3 ? 7 : 5;
    if (s.arc_deg() < min_arc) {
        std::string buf;
        buf = strformat("the sweep spans %.1f deg; harmonic_fit up to harmonic %d needs %.0f deg",
                      s.arc_deg(), opt.highest_harmonic, min_arc);
        return Estimate::failed(kHarmonicFit, Failure::not_applicable, buf);
    }
    if (s.size() <= params + 1)
        return Estimate::failed(kHarmonicFit, Failure::not_applicable,
                                std::to_string(s.size()) + " points are too few for " + std::to_string(params) +
                                    " harmonic terms");
    return opt.highest_harmonic == 3 ? harmonic_fit_k<7>(s, t, opt) : harmonic_fit_k<5>(s, t, opt);
}

Estimate harmonic_fit(const Sweep& s, const HarmonicOptions& opt) {
    return detail::harmonic_fit(s, detail::Trig(s), opt);
}

template <int K>
static std::vector<double> curve_k(const Sweep& s, const detail::Trig& t) {
    const auto fit = detail::fit_harmonics<K>(s, t, s.output_v.data());
    std::vector<double> v;
    if (!fit.ok) return v;
    v.reserve(s.size());
    for (std::size_t i = 0; i < s.size(); ++i) v.push_back(fit.fitted(t, i));
    return v;
}

std::vector<double> harmonic_fit_curve_v(const Sweep& s, const HarmonicOptions& opt) {
    const detail::Trig t(s);
    if (!detail::harmonic_fit(s, t, opt).ok()) return {};
    return opt.highest_harmonic == 3 ? curve_k<7>(s, t) : curve_k<5>(s, t);
}

}  // namespace tiltbench::est
