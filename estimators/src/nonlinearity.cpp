// The nonlinearity term of every estimate that takes the sensor as linear
// (result.hpp, Nonlinearity; docs/metrology.md, "Nonlinearity").
//
// The harmonic fit to the 2nd harmonic gives the data's fundamental
// f(θ) = c₀ + c₁ sin θ + c₂ cos θ = A + B sin(θ + α) and K2 with its u (the
// 2nd harmonic's component in phase with −cos 2(θ + α); its quadrature part
// is no nonlinearity of the sensor). An estimator run on the noiseless
//     f(θ) + K2 · B sin²(θ + α)
// at the sweep's own angles (and weights) answers Ê(K2); its bias from the
// fitted K2 is b̂ = Ê(K̂2) − Ê(0), its sensitivity g = ∂Ê/∂K2 by a step of
// 10⁻³ /g, and u(b̂) = |g| u(K̂2). For sine_fit, by Frisch–Waugh, b̂ is
// sine_fit − harmonic_fit less the part the harmonic's quadrature moves.
//
// The two fits that are functions of the sine fit's sums take their reruns
// in closed form (Curves below); the derivative methods, local in the
// points, are rerun on the curves.
#include <cmath>
#include <optional>

#include "internal.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/plan.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::est::detail {

namespace {

// The headline position of a derivative method's estimate (the one its E is from).
const Position* headline(const Estimate& e) {
    for (const auto& p : e.positions)
        if (p.ok && p.misalignment_deg == e.misalignment_deg) return &p;
    return nullptr;
}

// `like`'s estimator (a derivative method) on outputs v at the sweep's angles:
// its E, at the same feature. `c` is the sweep's copy the reruns share
// (only its outputs change: no copy of its angles and deviations a rerun).
std::optional<double> rerun(const Estimate& like, Sweep& c, const SuiteOptions& o, const std::vector<double>& v) {
    c.output_v.assign(v.begin(), v.end());
    const BootstrapOptions none{0, 1};
    Estimate e;
    if (like.estimator == kDifferential) e = differential(c, o.derivative, none);
    else if (like.estimator == kReciprocalDifferential) e = reciprocal_differential(c, o.derivative, none);
    else return std::nullopt;
    if (like.positions.empty()) return e.ok() ? std::optional<double>(e.misalignment_deg) : std::nullopt;
    const Position* head = headline(like);
    if (!head) return std::nullopt;
    for (const auto& p : e.positions)
        if (p.ok && p.feature == head->feature && p.near_deg == head->near_deg) return p.misalignment_deg;
    return std::nullopt;
}

// The curves of the reruns, c_κ(θ) = f(θ) + κ h(θ), h = B sin²(θ + α), as
// sums. h = D₅γ, γ = (B/2, 0, 0, (B/2) sin 2α, −(B/2) cos 2α) (sin² x =
// (1 − cos 2x)/2), so the sine fit of c_κ is, by the harmonic fit's own
// normal equations and no pass over the points (M₃ = [D₅ᵀWD₅]₀:₃,₀:₃):
//     D₃ᵀWc_κ = M₃ f + κ [D₅ᵀWD₅]₀:₃ γ,   coefficients f + κ M₃⁻¹D₃ᵀWh,
//     rᵀWr = κ² (γᵀD₅ᵀWD₅γ − (D₃ᵀWh)ᵀM₃⁻¹D₃ᵀWh)   (h's part outside D₃).
// sine_fit's E is its phase; analytical_fit's is its Newton on those sums
// with B the curve's flip-point half difference, less its noise-bias
// correction from that rᵀWr as it would make it (analytical_fit_e_deg).
struct Curves {
    Eigen::Matrix3d ata;         // M₃
    Eigen::Vector3d f, atb_h;    // the fundamental (A, P, Q) and D₃ᵀWh
    Eigen::Vector3d shift;       // M₃⁻¹ D₃ᵀWh
    double rss_h = 0.0;          // h's weighted residual sum of squares off D₃
    double b = 0.0, cos_alpha = 1.0, sin_alpha = 0.0;
    bool ok = false;
    double at(const Trig& t, std::size_t i, double kappa) const {
        const double a = t.s[i] * cos_alpha + t.c[i] * sin_alpha;  // sin(θ + α)
        return f(0) + f(1) * t.s[i] + f(2) * t.c[i] + kappa * b * a * a;
    }
    // The sine fit of c_κ, as fit_harmonics<3> would return it.
    LinearFit<3> sine_fit(int dof, double kappa) const {
        LinearFit<3> l;
        l.ok = ok;
        l.dof = dof;
        l.ata = ata;
        l.atb = ata * f + kappa * atb_h;
        l.coef = f + kappa * shift;
        l.rss_weighted = kappa * kappa * rss_h;
        l.sigma2 = l.rss_weighted / dof;
        return l;
    }
};

Curves curves_of(const LinearFit<5>& fit, double b, double alpha) {
    Curves c;
    c.ata = fit.ata.topLeftCorner<3, 3>();
    c.f = fit.coef.head<3>();
    Eigen::Matrix<double, 5, 1> gamma;
    gamma << b / 2, 0.0, 0.0, b / 2 * std::sin(2 * alpha), -b / 2 * std::cos(2 * alpha);
    c.atb_h = fit.ata.topRows<3>() * gamma;
    const Eigen::LLT<Eigen::Matrix3d> llt(c.ata);
    c.ok = llt.info() == Eigen::Success;
    if (!c.ok) return c;
    c.shift = llt.solve(c.atb_h);
    c.rss_h = std::max(0.0, gamma.dot(fit.ata * gamma) - c.atb_h.dot(c.shift));
    c.b = b;
    c.cos_alpha = std::cos(alpha);
    c.sin_alpha = std::sin(alpha);
    return c;
}

// sine_fit's E on c_κ.
double sine_fit_on_curve(const Sweep& s, const Curves& c, double kappa) {
    const Eigen::Vector3d coef = c.f + kappa * c.shift;
    return wrap180_deg(std::atan2(coef(2), coef(1)) * kDegPerRad - s.nominal_phase_deg);
}

// analytical_fit's E on c_κ: B given, or the curve's (c(θ₊) − c(θ₋))/2.
std::optional<double> analytical_fit_on_curve(const Sweep& s, const Trig& t, const Curves& c, const SuiteOptions& o,
                                              const FlipSensitivity& flip, double kappa) {
    if (!o.analytical.sensitivity_v_per_g && !flip.ok) return std::nullopt;
    const double b = o.analytical.sensitivity_v_per_g
                         ? *o.analytical.sensitivity_v_per_g
                         : (c.at(t, flip.plus_index, kappa) - c.at(t, flip.minus_index, kappa)) / 2.0;
    if (!(b > 0.0)) return std::nullopt;
    return analytical_fit_e_deg(s, t, c.sine_fit(static_cast<int>(s.size()) - 3, kappa), o.analytical, flip, b);
}

std::string term_note(const Estimate& e, const Nonlinearity& n) {
    const std::string what = strformat("the 2nd harmonic (K2 = %.3g +/- %.2g /g) biases %s by %+.3f +/- %.3f deg on this arc",
                                       n.k2_per_g, n.k2_u_per_g, e.estimator.c_str(), n.bias_deg, n.bias_u_deg);
    if (n.term_deg > e.uncertainty_deg)
        return "nonlinearity: " + what + strformat(", a term of %.3f deg, more than its u(E) %.3f: judge by harmonic_fit, "
                                                   "or sweep a full circle or an arc symmetric about -90 deg",
                                                   n.term_deg, e.uncertainty_deg);
    return "nonlinearity: " + what + strformat("; a type-B term of %.3f deg in its budget", n.term_deg);
}

// E on c₀, c_K2 and c_δ: in closed form for the two fits, by a rerun for the rest.
struct Reruns {
    std::optional<double> e0, e_k2, e_step;
};

}  // namespace

void add_nonlinearity(const Sweep& s, const Trig& t, std::vector<Estimate>& estimates, const SuiteOptions& o) {
    const auto f = fit_harmonics<5>(s, t, s.output_v.data());
    const bool fits = f.ok && s.arc_deg() >= kHarmonicMinArcDeg;
    const auto ph = fundamental_phase(f);
    const double b = ph.amplitude, alpha = ph.phase_rad;
    // K2 = −2(β₄ cos 2α − β₃ sin 2α)/B (harmonic_fit.cpp), its gradient in β and its u.
    const Eigen::Vector2d k2_grad(2.0 * std::sin(2 * alpha) / b, -2.0 * std::cos(2 * alpha) / b);
    const double k2 = fits ? k2_grad.dot(f.coef.segment<2>(3)) : kNaN;
    const double k2_u = fits ? std::sqrt(std::max(0.0, k2_grad.dot(f.cov.block<2, 2>(3, 3) * k2_grad))) : kNaN;
    const double delta = 1e-3;  // a step in K2, /g
    const Curves curves = fits ? curves_of(f, b, alpha) : Curves{};
    std::optional<FlipSensitivity> flip;                        // found once, if analytical_fit is there
    std::vector<double> base, with_k2, stepped;                 // the curves' points, made once if a method is rerun
    std::optional<Sweep> c;                                     // the sweep the reruns share
    const auto reruns = [&](const Estimate& e) {
        if (e.estimator == kSineFit)
            return !curves.ok ? Reruns{} : Reruns{sine_fit_on_curve(s, curves, 0.0), sine_fit_on_curve(s, curves, k2), sine_fit_on_curve(s, curves, delta)};
        if (e.estimator == kAnalyticalFit) {
            if (!curves.ok) return Reruns{};
            if (!flip) flip = flip_sensitivity(s);
            return Reruns{analytical_fit_on_curve(s, t, curves, o, *flip, 0.0), analytical_fit_on_curve(s, t, curves, o, *flip, k2),
                          analytical_fit_on_curve(s, t, curves, o, *flip, delta)};
        }
        if (!c) {
            c = s;
            base.resize(s.size());
            with_k2.resize(s.size());
            stepped.resize(s.size());
            for (std::size_t i = 0; i < s.size(); ++i) {
                base[i] = curves.at(t, i, 0.0);
                with_k2[i] = curves.at(t, i, k2);
                stepped[i] = curves.at(t, i, delta);
            }
        }
        return Reruns{rerun(e, *c, o, base), rerun(e, *c, o, with_k2), rerun(e, *c, o, stepped)};
    };
    for (auto& e : estimates) {
        if (!e.ok() || e.estimator == kHarmonicFit) continue;
        if (!fits) {
            e.notes.push_back("nonlinearity not bounded: the sweep does not separate a 2nd harmonic (an arc of at least " +
                              strformat("%.0f", kHarmonicMinArcDeg) + " deg is needed)");
            continue;
        }
        const Reruns r = reruns(e);
        if (!r.e0 || !r.e_k2 || !r.e_step) {
            e.notes.push_back("nonlinearity not bounded: " + e.estimator + " does not run on the harmonic fit's curve");
            continue;
        }
        Nonlinearity n;
        n.k2_per_g = k2;
        n.k2_u_per_g = k2_u;
        n.sensitivity_deg_per_k2 = wrap180_deg(*r.e_step - *r.e0) / delta;
        n.bias_deg = wrap180_deg(*r.e_k2 - *r.e0);
        n.bias_u_deg = std::fabs(n.sensitivity_deg_per_k2) * k2_u;
        n.term_deg = std::hypot(n.bias_deg, n.bias_u_deg);
        e.nonlinearity = n;
        if (n.term_deg > 0.01 * e.uncertainty_deg || !std::isfinite(e.uncertainty_deg)) e.notes.push_back(term_note(e, n));
    }
}

}  // namespace tiltbench::est::detail

namespace tiltbench::est {

// The design matrices D₃ = [1, sin θ, cos θ] and D₅ (with sin 2θ, cos 2θ), unit noise:
//   u_s² = ∇ᵀ(D₃ᵀD₃)⁻¹∇, u_h² = ∇ᵀ(D₅ᵀD₅)⁻¹∇ (∇ = ∂α/∂(c₁, c₂) = (−Q, P)/B²),
//   g = ∇ᵀ[(D₃ᵀD₃)⁻¹D₃ᵀ h]₁,₂ with hᵢ = B sin²(θᵢ + α) (a unit of K2),
//   u(K2)² = kᵀ[(D₅ᵀD₅)⁻¹]₃₄ k, k = ∂K2/∂(β₃, β₄).
ArcDesign arc_design(const std::vector<double>& angles_deg, double sensitivity_v_per_g, double misalignment_deg) {
    ArcDesign d;
    const double b = sensitivity_v_per_g, alpha = misalignment_deg * kRadPerDeg;
    Eigen::Matrix<double, 5, 5> ata = Eigen::Matrix<double, 5, 5>::Zero();
    Eigen::Vector3d d3h = Eigen::Vector3d::Zero();
    for (double a_deg : angles_deg) {
        const double th = a_deg * kRadPerDeg;
        const auto row = detail::basis_row<5>(std::sin(th), std::cos(th));
        ata.noalias() += row * row.transpose();
        d3h += row.head<3>() * b * std::pow(std::sin(th + alpha), 2);
    }
    if (angles_deg.empty() || angles_deg.back() - angles_deg.front() < kHarmonicMinArcDeg) return d;
    const Eigen::Matrix3d ata3 = ata.topLeftCorner<3, 3>();
    const Eigen::Matrix3d inv3 = ata3.inverse();
    const Eigen::Matrix<double, 5, 5> inv5 = ata.inverse();
    if (!(detail::reciprocal_condition(ata, inv5) > detail::kMinRcond)) return d;
    const double p = b * std::cos(alpha), q = b * std::sin(alpha);
    const Eigen::Vector2d grad(-q / (b * b), p / (b * b));
    d.sine_u_deg = std::sqrt(grad.dot(inv3.block<2, 2>(1, 1) * grad)) * kDegPerRad;
    d.harmonic_u_deg = std::sqrt(grad.dot(inv5.block<2, 2>(1, 1) * grad)) * kDegPerRad;
    const Eigen::Vector3d shift = inv3 * d3h;
    d.k2_sensitivity_deg_per_k2 = grad.dot(shift.segment<2>(1)) * kDegPerRad;
    const Eigen::Vector2d k(2.0 * std::sin(2 * alpha) / b, -2.0 * std::cos(2 * alpha) / b);
    d.k2_u_per_g = std::sqrt(k.dot(inv5.block<2, 2>(3, 3) * k));
    d.nonlinearity_ratio = std::fabs(d.k2_sensitivity_deg_per_k2) * d.k2_u_per_g / d.sine_u_deg;
    d.ok = std::isfinite(d.nonlinearity_ratio);
    return d;
}

}  // namespace tiltbench::est
