#include "tiltbench/estimators/analytical_fit.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>

#include "linear_model.hpp"
#include "tiltbench/estimators/sine_fit.hpp"

namespace tiltbench::est {
namespace {

// The index of the point nearest `target_deg` (mod 360), or -1 when none is
// within the tolerance.
long nearest_within(const Sweep& s, double target_deg, double tolerance_deg) {
    long best = -1;
    double best_d = tolerance_deg;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double d = std::fabs(wrap180_deg(s.angle_deg[i] - target_deg));
        if (d <= best_d) {
            best_d = d;
            best = static_cast<long>(i);
        }
    }
    return best;
}

// Convergence of Gauss–Newton: a step in E below this (rad) is done.
constexpr double kStepToleranceRad = 1e-13;
constexpr int kMaxStepHalvings = 30;
// A given sensitivity this many standard uncertainties off the data's own
// amplitude is worth a note.
constexpr double kSensitivityMismatchSigmas = 5.0;

}  // namespace

FlipSensitivity flip_sensitivity(const Sweep& s) {
    FlipSensitivity f;
    const double plus = wrap180_deg(90.0 - s.nominal_phase_deg);
    const double minus = wrap180_deg(-90.0 - s.nominal_phase_deg);
    const long ip = nearest_within(s, plus, kFlipToleranceDeg);
    const long im = nearest_within(s, minus, kFlipToleranceDeg);
    char buf[240];
    if (ip < 0 || im < 0) {
        std::snprintf(buf, sizeof buf,
                      "no sensitivity given and the sweep has no point within %.0f deg of the %s g flip point "
                      "(%+.1f deg): give the sensitivity (--sensitivity V_PER_G)",
                      kFlipToleranceDeg, ip < 0 ? "+1" : "-1", ip < 0 ? plus : minus);
        f.error = buf;
        return f;
    }
    f.plus_index = static_cast<std::size_t>(ip);
    f.minus_index = static_cast<std::size_t>(im);
    f.plus_1g_angle_deg = s.angle_deg[static_cast<std::size_t>(ip)];
    f.minus_1g_angle_deg = s.angle_deg[static_cast<std::size_t>(im)];
    f.sensitivity_v_per_g =
        (s.output_v[static_cast<std::size_t>(ip)] - s.output_v[static_cast<std::size_t>(im)]) / 2.0;
    if (!(f.sensitivity_v_per_g > 0.0)) {
        std::snprintf(buf, sizeof buf,
                      "the flip points give a sensitivity of %.4g V/g (output at +1 g not above -1 g): check the "
                      "nominal phase or give the sensitivity",
                      f.sensitivity_v_per_g);
        f.error = buf;
        return f;
    }
    f.ok = true;
    return f;
}

Estimate analytical_fit(const Sweep& s, const AnalyticalOptions& opt) {
    if (s.arc_deg() < kAnalyticalMinArcDeg) {
        char buf[160];
        std::snprintf(buf, sizeof buf, "the sweep spans %.1f deg; analytical_fit needs at least %.0f deg",
                      s.arc_deg(), kAnalyticalMinArcDeg);
        return Estimate::failed(kAnalyticalFit, Failure::not_applicable, buf);
    }
    double b = 0.0;
    FlipSensitivity flip;
    if (opt.sensitivity_v_per_g) {
        b = *opt.sensitivity_v_per_g;
        if (!(std::isfinite(b) && b > 0.0))
            return Estimate::failed(kAnalyticalFit, Failure::invalid_input,
                                    "the given sensitivity must be a positive number of V/g");
    } else {
        flip = flip_sensitivity(s);
        if (!flip.ok) return Estimate::failed(kAnalyticalFit, Failure::not_applicable, flip.error);
        b = flip.sensitivity_v_per_g;
    }

    // Start from the linear sine fit.
    const detail::Trig t(s);
    const auto lin = detail::fit_harmonics<3>(s, t, s.output_v.data());
    if (!lin.ok)
        return Estimate::failed(kAnalyticalFit, Failure::numerical, "the sweep's angles do not determine a sine");
    const auto ph = detail::fundamental_phase(lin);
    double a = lin.coef(0);
    double alpha = ph.phase_rad;  // φ0 + E, rad

    const std::size_t n = s.size();
    auto weight = [&](std::size_t i) { return s.weighted() ? 1.0 / (s.sigma_v[i] * s.sigma_v[i]) : 1.0; };
    auto rss_at = [&](double a_, double alpha_) {
        const double sa = std::sin(alpha_), ca = std::cos(alpha_);
        double rss = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            const double r = s.output_v[i] - a_ - b * (t.s[i] * ca + t.c[i] * sa);
            rss += weight(i) * r * r;
        }
        return rss;
    };
    // Normal equations of the model linearised at (a, α): J = [1, B cos(θ+α)].
    Eigen::Matrix2d jtj;
    Eigen::Vector2d jts_b;  // Jᵀ W s, s = ∂model/∂B = sin(θ+α)
    double rss = rss_at(a, alpha);
    bool converged = false;
    for (int it = 0; it < kGaussNewtonMaxIterations; ++it) {
        const double sa = std::sin(alpha), ca = std::cos(alpha);
        jtj.setZero();
        jts_b.setZero();
        Eigen::Vector2d jtr = Eigen::Vector2d::Zero();
        for (std::size_t i = 0; i < n; ++i) {
            const double sn = t.s[i] * ca + t.c[i] * sa;  // sin(θ+α)
            const double cs = t.c[i] * ca - t.s[i] * sa;  // cos(θ+α)
            const Eigen::Vector2d j(1.0, b * cs);
            const double w = weight(i);
            jtj.noalias() += w * j * j.transpose();
            jtr.noalias() += w * (s.output_v[i] - a - b * sn) * j;
            jts_b.noalias() += w * sn * j;
        }
        const Eigen::Vector2d step = jtj.ldlt().solve(jtr);
        double scale = 1.0;
        double trial = rss_at(a + step(0), alpha + step(1));
        for (int h = 0; h < kMaxStepHalvings && trial > rss; ++h) {
            scale *= 0.5;
            trial = rss_at(a + scale * step(0), alpha + scale * step(1));
        }
        const bool improved = trial <= rss;
        if (improved) {
            a += scale * step(0);
            alpha += scale * step(1);
            rss = trial;
        }
        // No descent left, or a step below the tolerance: at the minimum.
        if (!improved || std::fabs(scale * step(1)) < kStepToleranceRad) {
            converged = true;
            break;
        }
    }
    if (!converged)
        return Estimate::failed(kAnalyticalFit, Failure::numerical,
                                "Gauss-Newton did not converge in " + std::to_string(kGaussNewtonMaxIterations) +
                                    " iterations");

    // The noise from the free sine fit's residuals: with B fixed, an error in
    // B leaves a sine in the residuals that is not noise (and is reported as
    // a mismatch below, not hidden in u(E)).
    const double sigma2 = lin.sigma2;
    const Eigen::Matrix2d inv = jtj.inverse();
    double var_e = sigma2 * inv(1, 1);
    double u_b = 0.0;
    if (!opt.sensitivity_v_per_g) {
        // B = (V₊ − V₋)/2 shares its two points with the fit, so propagate to
        // first order through both: Ê depends on each Vᵢ by
        //   gᵢ = wᵢ [(JᵀWJ)⁻¹ Jᵢ]_E + (dE/dB)(±½ at the flip points),
        // and var(Ê) = σ̂² Σ gᵢ² / wᵢ.
        const double de_db = -(inv * jts_b)(1);
        const double sa = std::sin(alpha), ca = std::cos(alpha);
        double var = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            const double cs = t.c[i] * ca - t.s[i] * sa;
            double g = weight(i) * (inv(1, 0) + inv(1, 1) * b * cs);
            if (i == flip.plus_index) g += 0.5 * de_db;
            if (i == flip.minus_index) g -= 0.5 * de_db;
            var += g * g / weight(i);
        }
        var_e = sigma2 * var;
        u_b = std::sqrt(sigma2 * (1.0 / weight(flip.plus_index) + 1.0 / weight(flip.minus_index))) / 2.0;
    }

    Estimate e;
    e.estimator = kAnalyticalFit;
    e.ok = true;
    e.misalignment_deg = wrap180_deg(alpha * kDegPerRad - s.nominal_phase_deg);
    e.uncertainty_deg = std::sqrt(var_e) * kDegPerRad;
    e.offset_v = a;
    e.sensitivity_v_per_g = b;
    e.points_used = n;
    {
        double r2 = 0.0;
        const double sa = std::sin(alpha), ca = std::cos(alpha);
        for (std::size_t i = 0; i < n; ++i) {
            const double r = s.output_v[i] - a - b * (t.s[i] * ca + t.c[i] * sa);
            r2 += r * r;
        }
        e.residual_rms_v = std::sqrt(r2 / static_cast<double>(n));
    }
    e.values = {{"sensitivity_source", opt.sensitivity_v_per_g ? 0.0 : 1.0},
                {"sensitivity_uncertainty_v_per_g", u_b},
                {"offset_uncertainty_v", std::sqrt(sigma2 * inv(0, 0))},
                {"sine_fit_sensitivity_v_per_g", ph.amplitude}};
    char buf[240];
    if (opt.sensitivity_v_per_g) {
        std::snprintf(buf, sizeof buf, "sensitivity %.5g V/g as given", b);
    } else {
        std::snprintf(buf, sizeof buf, "sensitivity %.5g V/g from the flip points at %+.1f and %+.1f deg", b,
                      flip.plus_1g_angle_deg, flip.minus_1g_angle_deg);
    }
    e.notes.push_back(buf);
    if (std::fabs(b - ph.amplitude) > kSensitivityMismatchSigmas * std::hypot(ph.amplitude_u, u_b)) {
        std::snprintf(buf, sizeof buf,
                      "the sensitivity used (%.5g V/g) differs from the data's own amplitude (%.5g +- %.2g V/g): "
                      "E is biased accordingly",
                      b, ph.amplitude, ph.amplitude_u);
        e.notes.push_back(buf);
    }
    return e;
}

}  // namespace tiltbench::est
