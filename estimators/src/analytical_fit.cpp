#include "tiltbench/estimators/analytical_fit.hpp"

#include "tiltbench/core/format.hpp"
#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <utility>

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
// The central-difference step of the curvature, per unit B.
constexpr double kCurvatureStep = 1e-3;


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

namespace {

// Every sum the fit needs is in the sine fit's normal equations:
// DᵀWD = [[W, Ss, Sc], [Ss, Sss, Ssc], [Sc, Ssc, Scc]], DᵀWv = [Sv, Svs, Svc]
// (S.. = Σ wᵢ·, s = sin θ, c = cos θ).
struct Sums {
    double w, ss, sc, sss, ssc, scc, sv, svs, svc;
    Sums(const Eigen::Matrix3d& ata, const Eigen::Vector3d& atb)
        : w(ata(0, 0)), ss(ata(0, 1)), sc(ata(0, 2)), sss(ata(1, 1)), ssc(ata(1, 2)), scc(ata(2, 2)),
          sv(atb(0)), svs(atb(1)), svc(atb(2)) {}
};

// With u = B (cos α, sin α), α = φ0 + E, the model is A + u·(s, c); the
// best A for given u is (Sv − u·m)/W with m = (Ss, Sc), which leaves
//     f(α) = RSS − const = uᵀM'u − 2 uᵀr',
//     M' = [[Sss, Ssc], [Ssc, Scc]] − m mᵀ/W,   r' = (Svs, Svc) − m Sv/W,
// a trigonometric polynomial in α: minimised globally by a scan, then by
// Newton on f'(α) = 0. O(1) per step whatever the number of points.
struct PhaseProblem {
    Eigen::Matrix2d mp;
    Eigen::Vector2d rp;
    double f(double b, double al) const {
        const Eigen::Vector2d e(std::cos(al), std::sin(al));
        return b * b * e.dot(mp * e) - 2.0 * b * e.dot(rp);
    }
};

PhaseProblem phase_problem(const Eigen::Matrix3d& ata, const Eigen::Vector3d& atb) {
    const Sums x(ata, atb);
    const Eigen::Vector2d m(x.ss, x.sc);
    PhaseProblem p;
    p.mp = (Eigen::Matrix2d() << x.sss, x.ssc, x.ssc, x.scc).finished() - m * m.transpose() / x.w;
    p.rp = Eigen::Vector2d(x.svs, x.svc) - m * (x.sv / x.w);
    return p;
}

struct PhaseSolution {
    bool converged = false;
    double alpha_rad = kNaN;
    int iterations = 0;
};

// Newton on f'(α) = 0 from `alpha`.
PhaseSolution newton_phase(const PhaseProblem& p, double b, double alpha) {
    PhaseSolution sol;
    for (int k = 0; k < kNewtonMaxIterations; ++k) {
        sol.iterations = k + 1;
        const Eigen::Vector2d e(std::cos(alpha), std::sin(alpha)), de(-e(1), e(0));
        const double d1 = 2.0 * b * b * de.dot(p.mp * e) - 2.0 * b * de.dot(p.rp);
        const double d2 = 2.0 * b * b * (de.dot(p.mp * de) - e.dot(p.mp * e)) + 2.0 * b * e.dot(p.rp);
        if (!(d2 > 0.0)) return sol;  // not at a minimum: cannot happen after the scan
        const double step = -d1 / d2;
        alpha += step;
        if (std::fabs(step) < kStepToleranceRad) {
            sol.converged = true;
            sol.alpha_rad = alpha;
            return sol;
        }
    }
    return sol;
}

// The global minimum: the scan from `start` round the circle, then Newton.
PhaseSolution solve_phase(const PhaseProblem& p, double b, double start) {
    double alpha = start, best = p.f(b, start);
    for (int k = 1; k < kScanSteps; ++k) {
        const double al = start + 2.0 * kPi * k / kScanSteps;
        const double v = p.f(b, al);
        if (v < best) {
            best = v;
            alpha = al;
        }
    }
    return newton_phase(p, b, alpha);
}

struct Weights {
    const Sweep* s;
    double operator()(std::size_t i) const { return s->weighted() ? 1.0 / (s->sigma_v[i] * s->sigma_v[i]) : 1.0; }
};

// JᵀWJ of (A, α), J = [1, B cos(θ+α)], cos(θ+α) = c cos α − s sin α.
Eigen::Matrix2d fixed_b_information(const Sums& x, double b, double alpha) {
    const double sa = std::sin(alpha), ca = std::cos(alpha);
    Eigen::Matrix2d jtj;
    jtj(0, 0) = x.w;
    jtj(0, 1) = jtj(1, 0) = b * (x.sc * ca - x.ss * sa);
    jtj(1, 1) = b * b * (x.scc * ca * ca - 2.0 * x.ssc * sa * ca + x.sss * sa * sa);
    return jtj;
}

// Var(Ê)/σ̂² when B = (V₊ − V₋)/2 shares its two points with the fit: to
// first order through both, Ê depends on each Vᵢ by
//   gᵢ = wᵢ [(JᵀWJ)⁻¹ Jᵢ]_E + (dE/dB)(±½ at the flip points),
// and Var(Ê) = σ̂² Σ gᵢ² / wᵢ, with dE/dB = −[(JᵀWJ)⁻¹ JᵀW sin(θ+α)]_E.
double flip_propagated_variance(const Sweep& s, const detail::Trig& t, const Sums& x, const Eigen::Matrix2d& inv,
                                const FlipSensitivity& flip, double b, double alpha) {
    const double sa = std::sin(alpha), ca = std::cos(alpha);
    const Eigen::Vector2d jts_b(x.ss * ca + x.sc * sa,
                                b * (x.ssc * (ca * ca - sa * sa) + (x.scc - x.sss) * sa * ca));
    const double de_db = -(inv * jts_b)(1);
    const Weights weight{&s};
    double var = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double cs = t.c[i] * ca - t.s[i] * sa;
        double g = weight(i) * (inv(1, 0) + inv(1, 1) * b * cs);
        if (i == flip.plus_index) g += 0.5 * de_db;
        if (i == flip.minus_index) g -= 0.5 * de_db;
        var += g * g / weight(i);
    }
    return var;
}

// The noise bias of B from two points (docs/metrology.md, "analytical_fit
// at high noise"). Ê(V) is curved in the two flip outputs, through B̂: to
// second order
//     E[Ê] − E = ½ Σ_{i=±} (σ²/wᵢ) ∂²Ê/∂Vᵢ²
// (the other points' own curvature, the fixed-B fit's, is ~1 % of it),
// taken on a noiseless curve c = (A, B cos α, B sin α) at the sweep's angles
// (DᵀWv = DᵀWD·c, B its own flip-point half difference), by central
// differences: Vᵢ ± h moves DᵀWv by ±h wᵢ dᵢ and B by ±h/2. With it, the
// first-order u(E) on the same curve.
struct NoiseBias {
    bool ok = false;
    double bias_rad = 0.0;
    double u_rad = kNaN;  // the first-order u(E) on the curve
};

// `with_u`: false leaves u_rad NaN and makes no pass over the points.
NoiseBias flip_noise_bias(const Sweep& s, const detail::LinearFit<3>& lin, const detail::Trig& t,
                          const FlipSensitivity& flip, const Eigen::Vector3d& curve, double curve_phase_rad,
                          bool with_u = true) {
    const Weights weight{&s};
    const Eigen::Vector3d atb = lin.ata * curve;
    auto curve_v = [&](std::size_t i) { return detail::basis_row<3>(t.s[i], t.c[i]).dot(curve); };
    const double b = (curve_v(flip.plus_index) - curve_v(flip.minus_index)) / 2.0;
    NoiseBias nb;
    if (!(b > 0.0)) return nb;
    const auto base = newton_phase(phase_problem(lin.ata, atb), b, curve_phase_rad);
    if (!base.converged) return nb;
    const double alpha = base.alpha_rad, h = kCurvatureStep * b;
    for (const auto& [i, sign] : {std::pair{flip.plus_index, 1.0}, std::pair{flip.minus_index, -1.0}}) {
        const Eigen::Vector3d d = weight(i) * h * detail::basis_row<3>(t.s[i], t.c[i]);
        const auto up = newton_phase(phase_problem(lin.ata, atb + d), b + sign * h / 2.0, alpha);
        const auto down = newton_phase(phase_problem(lin.ata, atb - d), b - sign * h / 2.0, alpha);
        if (!up.converged || !down.converged) return nb;
        const double curvature = (up.alpha_rad - 2.0 * alpha + down.alpha_rad) / (h * h);
        nb.bias_rad += 0.5 * lin.sigma2 / weight(i) * curvature;
    }
    if (!with_u) {
        nb.ok = std::isfinite(nb.bias_rad);
        return nb;
    }
    const Sums x(lin.ata, atb);
    const Eigen::Matrix2d inv = fixed_b_information(x, b, alpha).inverse();
    nb.u_rad = std::sqrt(lin.sigma2 * flip_propagated_variance(s, t, x, inv, flip, b, alpha));
    nb.ok = std::isfinite(nb.bias_rad) && std::isfinite(nb.u_rad);
    return nb;
}

double fixed_b_residual_rms_v(const Sweep& s, const detail::Trig& t, double a, double b, double alpha) {
    const double sa = std::sin(alpha), ca = std::cos(alpha);
    double r2 = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double r = s.output_v[i] - a - b * (t.s[i] * ca + t.c[i] * sa);
        r2 += r * r;
    }
    return std::sqrt(r2 / static_cast<double>(s.size()));
}

void add_notes(Estimate& e, const AnalyticalOptions& opt, const FlipSensitivity& flip, double b,
               const detail::Phase& ph, double u_b, double noise_bias_deg, double u_first_order_deg) {
    if (opt.sensitivity_v_per_g) {
        e.notes.push_back(strformat("sensitivity %.5g V/g as given", b));
    } else {
        e.notes.push_back(strformat("sensitivity %.5g V/g from the flip points at %+.1f and %+.1f deg", b,
                                    flip.plus_1g_angle_deg, flip.minus_1g_angle_deg));
        if (e.noise_limited)
            e.notes.push_back(strformat(
                "the sensitivity from two points is too noisy for this fit: its noise biases E by %+.3f deg, "
                "more than a third of u (%.3f deg), and the correction cannot be trusted; uninformative "
                "(average more samples a point, or use sine_fit)",
                noise_bias_deg, u_first_order_deg));
        else if (std::fabs(noise_bias_deg) > 0.0)
            e.notes.push_back(strformat("corrected by %+.4f deg for the noise of the sensitivity from two points "
                                        "(its second-order bias; in u)",
                                        -noise_bias_deg));
    }
    if (std::fabs(b - ph.amplitude) > kSensitivityMismatchSigmas * std::hypot(ph.amplitude_u, u_b))
        e.notes.push_back(strformat("the sensitivity used (%.5g V/g) differs from the data's own amplitude "
                                    "(%.5g +- %.2g V/g): E is biased accordingly",
                                    b, ph.amplitude, ph.amplitude_u));
}

}  // namespace

// The phase by the scan and Newton, less the flip points' noise bias on the
// sine fit's curve (none with B given), as analytical_fit finds them below.
std::optional<double> detail::analytical_fit_e_deg(const Sweep& s, const detail::Trig& t, const detail::LinearFit<3>& lin,
                                                   const AnalyticalOptions& opt, const FlipSensitivity& flip, double b) {
    const auto sol = solve_phase(phase_problem(lin.ata, lin.atb), b, std::atan2(lin.coef(2), lin.coef(1)));
    if (!sol.converged) return std::nullopt;
    double noise_bias_rad = 0.0;
    if (!opt.sensitivity_v_per_g) {
        const double phi0 = s.nominal_phase_deg * kRadPerDeg, amplitude = std::hypot(lin.coef(1), lin.coef(2));
        const Eigen::Vector3d nominal(lin.coef(0), amplitude * std::cos(phi0), amplitude * std::sin(phi0));
        const auto here = flip_noise_bias(s, lin, t, flip, lin.coef, std::atan2(lin.coef(2), lin.coef(1)), false);
        if (!here.ok || !flip_noise_bias(s, lin, t, flip, nominal, phi0, false).ok) return std::nullopt;
        noise_bias_rad = here.bias_rad;
    }
    return wrap180_deg((sol.alpha_rad - noise_bias_rad) * kDegPerRad - s.nominal_phase_deg);
}

Estimate detail::analytical_fit(const Sweep& s, const detail::Trig& t, const AnalyticalOptions& opt) {
    if (s.arc_deg() < kAnalyticalMinArcDeg) {
        return Estimate::failed(kAnalyticalFit, Failure::not_applicable,
                                strformat("the sweep spans %.1f deg; analytical_fit needs at least %.0f deg",
                                          s.arc_deg(), kAnalyticalMinArcDeg));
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
    const auto lin = detail::fit_harmonics<3>(s, t, s.output_v.data());
    if (!lin.ok)
        return Estimate::failed(kAnalyticalFit, Failure::numerical, "the sweep's angles do not determine a sine");
    const auto ph = detail::fundamental_phase(lin);
    const auto sol = solve_phase(phase_problem(lin.ata, lin.atb), b, ph.phase_rad);
    if (!sol.converged)
        return Estimate::failed(kAnalyticalFit, Failure::numerical,
                                "Newton did not converge on the phase in " + std::to_string(kNewtonMaxIterations) +
                                    " iterations");
    const double alpha = sol.alpha_rad;
    const Sums sums(lin.ata, lin.atb);
    const double sa = std::sin(alpha), ca = std::cos(alpha);
    const double a = (sums.sv - b * (ca * sums.ss + sa * sums.sc)) / sums.w;
    const Eigen::Matrix2d inv = fixed_b_information(sums, b, alpha).inverse();
    const Weights weight{&s};
    double var_e = lin.sigma2 * inv(1, 1);
    double u_b = 0.0, noise_bias_rad = 0.0;
    bool noise_limited = false;
    if (!opt.sensitivity_v_per_g) {
        var_e = lin.sigma2 * flip_propagated_variance(s, t, sums, inv, flip, b, alpha);
        u_b = std::sqrt(lin.sigma2 * (1.0 / weight(flip.plus_index) + 1.0 / weight(flip.minus_index))) / 2.0;
        // The bias is this sweep's: on the sine fit's curve, where the data
        // put the sensor. Whether the expansion holds is the design's and
        // the noise's: on the nominal curve (E = 0, the sine fit's A and
        // amplitude), which the noise of Ê itself does not move (taken at Ê,
        // the rule would pass the sweeps whose noise happened to flatten
        // the curvature, and those cover worst).
        const double phi0 = s.nominal_phase_deg * kRadPerDeg;
        const Eigen::Vector3d nominal(lin.coef(0), ph.amplitude * std::cos(phi0), ph.amplitude * std::sin(phi0));
        const auto here = flip_noise_bias(s, lin, t, flip, lin.coef, ph.phase_rad);
        const auto design = flip_noise_bias(s, lin, t, flip, nominal, phi0);
        if (!here.ok || !design.ok)
            return Estimate::failed(kAnalyticalFit, Failure::numerical,
                                    "the phase did not converge on the fitted curve, where the sensitivity's "
                                    "noise bias is found");
        noise_bias_rad = here.bias_rad;
        noise_limited = std::fabs(design.bias_rad) > kNoiseBiasLimit * design.u_rad;
    }
    const double u_first_order_deg = std::sqrt(var_e) * kDegPerRad;
    const double noise_bias_deg = noise_bias_rad * kDegPerRad;

    Estimate e;
    e.estimator = kAnalyticalFit;
    e.failure = Failure::none;
    e.misalignment_deg = wrap180_deg((alpha - noise_bias_rad) * kDegPerRad - s.nominal_phase_deg);
    e.uncertainty_deg = std::hypot(u_first_order_deg, noise_bias_deg);
    e.noise_limited = noise_limited;
    e.offset_v = a;
    e.sensitivity_v_per_g = b;
    e.points_used = s.size();
    e.residual_rms_v = fixed_b_residual_rms_v(s, t, a, b, alpha);
    e.values = {{"sensitivity_source", opt.sensitivity_v_per_g ? 0.0 : 1.0},
                {"sensitivity_uncertainty_v_per_g", u_b},
                {"offset_uncertainty_v", std::sqrt(lin.sigma2 * inv(0, 0))},
                {"sine_fit_sensitivity_v_per_g", ph.amplitude},
                {"newton_iterations", static_cast<double>(sol.iterations)}};
    if (!opt.sensitivity_v_per_g) e.values.push_back({"noise_bias_correction_deg", noise_bias_deg});
    detail::add_degrees_of_freedom(e, lin.dof);
    add_notes(e, opt, flip, b, ph, u_b, noise_bias_deg, u_first_order_deg);
    return e;
}

Estimate analytical_fit(const Sweep& s, const AnalyticalOptions& opt) {
    return detail::analytical_fit(s, detail::Trig(s), opt);
}

}  // namespace tiltbench::est
