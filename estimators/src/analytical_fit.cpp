#include "tiltbench/estimators/analytical_fit.hpp"

#include "tiltbench/estimators/format.hpp"
#include <Eigen/Dense>
#include <cmath>
#include <cstdio>

#include "internal.hpp"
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

// Newton on the phase: a step below this (rad) is converged.
constexpr double kStepToleranceRad = 1e-13;
constexpr int kNewtonMaxIterations = 50;
// The scan for the global minimum of f(α) over the circle.
constexpr int kScanSteps = 72;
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
    std::string buf;
    if (ip < 0 || im < 0) {
        buf = strformat("no sensitivity given and the sweep has no point within %.0f deg of the %s g flip point "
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
        buf = strformat("the flip points give a sensitivity of %.4g V/g (output at +1 g not above -1 g): check the "
                      "nominal phase or give the sensitivity",
                      f.sensitivity_v_per_g);
        f.error = buf;
        return f;
    }
    f.ok = true;
    return f;
}

Estimate detail::analytical_fit(const Sweep& s, const detail::Trig& t, const AnalyticalOptions& opt) {
    if (s.arc_deg() < kAnalyticalMinArcDeg) {
        std::string buf;
        buf = strformat("the sweep spans %.1f deg; analytical_fit needs at least %.0f deg",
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

    // Every sum the fit needs is in the sine fit's normal equations:
    // DᵀWD = [[W, Ss, Sc], [Ss, Sss, Ssc], [Sc, Ssc, Scc]], DᵀWv = [Sv, Svs, Svc]
    // (S.. = Σ wᵢ·, s = sin θ, c = cos θ).
    const auto lin = detail::fit_harmonics<3>(s, t, s.output_v.data());
    if (!lin.ok)
        return Estimate::failed(kAnalyticalFit, Failure::numerical, "the sweep's angles do not determine a sine");
    const auto ph = detail::fundamental_phase(lin);
    const double W = lin.ata(0, 0), Ss = lin.ata(0, 1), Sc = lin.ata(0, 2);
    const double Sss = lin.ata(1, 1), Ssc = lin.ata(1, 2), Scc = lin.ata(2, 2);
    const double Sv = lin.atb(0), Svs = lin.atb(1), Svc = lin.atb(2);

    // With u = B (cos α, sin α), α = φ0 + E, the model is A + u·(s, c); the
    // best A for given u is (Sv − u·m)/W with m = (Ss, Sc), which leaves
    //     f(α) = RSS − const = uᵀM'u − 2 uᵀr',
    //     M' = [[Sss, Ssc], [Ssc, Scc]] − m mᵀ/W,   r' = (Svs, Svc) − m Sv/W,
    // a trigonometric polynomial in α: minimised globally by a scan, then by
    // Newton on f'(α) = 0. O(1) per step whatever the number of points.
    const Eigen::Vector2d m(Ss, Sc);
    const Eigen::Matrix2d Mp = (Eigen::Matrix2d() << Sss, Ssc, Ssc, Scc).finished() - m * m.transpose() / W;
    const Eigen::Vector2d rp = Eigen::Vector2d(Svs, Svc) - m * (Sv / W);
    auto f = [&](double al) {
        const Eigen::Vector2d e(std::cos(al), std::sin(al));
        return b * b * e.dot(Mp * e) - 2.0 * b * e.dot(rp);
    };
    double alpha = ph.phase_rad;
    {
        double best = f(alpha);
        for (int k = 1; k < kScanSteps; ++k) {
            const double al = ph.phase_rad + 2.0 * kPi * k / kScanSteps;
            const double v = f(al);
            if (v < best) {
                best = v;
                alpha = al;
            }
        }
    }
    bool converged = false;
    int iterations = 0;
    for (; iterations < kNewtonMaxIterations; ++iterations) {
        const Eigen::Vector2d e(std::cos(alpha), std::sin(alpha)), de(-e(1), e(0));
        const double d1 = 2.0 * b * b * de.dot(Mp * e) - 2.0 * b * de.dot(rp);
        const double d2 = 2.0 * b * b * (de.dot(Mp * de) - e.dot(Mp * e)) + 2.0 * b * e.dot(rp);
        if (!(d2 > 0.0)) break;  // not at a minimum: cannot happen after the scan
        const double step = -d1 / d2;
        alpha += step;
        if (std::fabs(step) < kStepToleranceRad) {
            converged = true;
            break;
        }
    }
    if (!converged)
        return Estimate::failed(kAnalyticalFit, Failure::numerical,
                                "Newton did not converge on the phase in " + std::to_string(kNewtonMaxIterations) +
                                    " iterations");
    const double sa = std::sin(alpha), ca = std::cos(alpha);
    const double a = (Sv - b * (ca * Ss + sa * Sc)) / W;

    // Covariance of (A, α) from JᵀWJ, J = [1, B cos(θ+α)], cos(θ+α) = c cos α − s sin α.
    Eigen::Matrix2d jtj;
    jtj(0, 0) = W;
    jtj(0, 1) = jtj(1, 0) = b * (Sc * ca - Ss * sa);
    jtj(1, 1) = b * b * (Scc * ca * ca - 2.0 * Ssc * sa * ca + Sss * sa * sa);
    const Eigen::Matrix2d inv = jtj.inverse();
    // The noise from the free sine fit's residuals: with B fixed, an error in
    // B leaves a sine in the residuals that is not noise (and is reported as
    // a mismatch below, not hidden in u(E)).
    const double sigma2 = lin.sigma2;
    const std::size_t n = s.size();
    auto weight = [&](std::size_t i) { return s.weighted() ? 1.0 / (s.sigma_v[i] * s.sigma_v[i]) : 1.0; };
    double var_e = sigma2 * inv(1, 1);
    double u_b = 0.0;
    if (!opt.sensitivity_v_per_g) {
        // B = (V₊ − V₋)/2 shares its two points with the fit, so propagate to
        // first order through both: Ê depends on each Vᵢ by
        //   gᵢ = wᵢ [(JᵀWJ)⁻¹ Jᵢ]_E + (dE/dB)(±½ at the flip points),
        // and var(Ê) = σ̂² Σ gᵢ² / wᵢ, with dE/dB = −[(JᵀWJ)⁻¹ JᵀW sin(θ+α)]_E.
        const Eigen::Vector2d jts_b(Ss * ca + Sc * sa, b * (Ssc * (ca * ca - sa * sa) + (Scc - Sss) * sa * ca));
        const double de_db = -(inv * jts_b)(1);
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
    e.failure = Failure::none;
    e.misalignment_deg = wrap180_deg(alpha * kDegPerRad - s.nominal_phase_deg);
    e.uncertainty_deg = std::sqrt(var_e) * kDegPerRad;
    e.offset_v = a;
    e.sensitivity_v_per_g = b;
    e.points_used = n;
    {
        double r2 = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            const double r = s.output_v[i] - a - b * (t.s[i] * ca + t.c[i] * sa);
            r2 += r * r;
        }
        e.residual_rms_v = std::sqrt(r2 / static_cast<double>(n));
    }
    e.values = {{"sensitivity_source", opt.sensitivity_v_per_g ? 0.0 : 1.0},
                {"sensitivity_uncertainty_v_per_g", u_b},
                {"offset_uncertainty_v", std::sqrt(sigma2 * inv(0, 0))},
                {"sine_fit_sensitivity_v_per_g", ph.amplitude},
                {"newton_iterations", static_cast<double>(iterations + 1)}};
    detail::add_degrees_of_freedom(e, lin.dof);
    std::string buf;
    if (opt.sensitivity_v_per_g) {
        buf = strformat("sensitivity %.5g V/g as given", b);
    } else {
        buf = strformat("sensitivity %.5g V/g from the flip points at %+.1f and %+.1f deg", b,
                      flip.plus_1g_angle_deg, flip.minus_1g_angle_deg);
    }
    e.notes.push_back(buf);
    if (std::fabs(b - ph.amplitude) > kSensitivityMismatchSigmas * std::hypot(ph.amplitude_u, u_b)) {
        buf = strformat("the sensitivity used (%.5g V/g) differs from the data's own amplitude (%.5g +- %.2g V/g): "
                      "E is biased accordingly",
                      b, ph.amplitude, ph.amplitude_u);
        e.notes.push_back(buf);
    }
    return e;
}

Estimate analytical_fit(const Sweep& s, const AnalyticalOptions& opt) {
    return detail::analytical_fit(s, detail::Trig(s), opt);
}

}  // namespace tiltbench::est
