// sine_fit (sine_fit.hpp): V = A + P sin θ + Q cos θ by linear least squares,
// weighted by wᵢ = 1/σᵢ² when the sweep has deviations, written out for
// these three columns (fit_harmonics<K> in linear_model.hpp is the general
// form, and the tests hold the two to each other):
//
//   DᵀWD c = DᵀWv,  c = (A, P, Q),  C = σ̂² (DᵀWD)⁻¹,  σ̂² = rᵀWr / (N − 3)
//   α = atan2(Q, P),  u(α)² = gᵀ C g,  g = ∂α/∂(P, Q) = (−Q, P) / B²
//
// and the angle part of u(α) (angle_part_u_deg) with hᵢ = wᵢ (d_i·k)(P cos θᵢ
// − Q sin θᵢ), k = (DᵀWD)⁻¹ ∂α/∂c. Two passes over the points: the normal
// equations, then the residuals and hᵢ. No allocation: the sines and
// cosines are the suite's, or a stack buffer up to kStackPoints.
#include "tiltbench/estimators/sine_fit.hpp"

#include "tiltbench/core/format.hpp"
#include <array>
#include <cmath>
#include <cstdio>

#include "internal.hpp"

namespace tiltbench::est {

namespace {

constexpr std::size_t kStackPoints = 1024;

struct Fit3 {
    bool ok = false;
    Eigen::Vector3d coef = Eigen::Vector3d::Zero();
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    double rss_v2 = 0.0, sigma2 = 0.0;
    int dof = 0;
    std::optional<double> angle_u_deg;
};

// The normal equations' six sums and three right-hand sides, in one pass.
template <bool Weighted>
void normal_sums(const Sweep& sw, const double* sn, const double* cs, Eigen::Matrix3d& ata, Eigen::Vector3d& atb) {
    double s00 = 0, s01 = 0, s02 = 0, s11 = 0, s12 = 0, s22 = 0, b0 = 0, b1 = 0, b2 = 0;
    const double* v = sw.output_v.data();
    for (std::size_t i = 0; i < sw.size(); ++i) {
        double w = 1.0;
        if constexpr (Weighted) w = 1.0 / (sw.sigma_v[i] * sw.sigma_v[i]);
        const double ws = w * sn[i], wc = w * cs[i];
        s00 += w;
        s01 += ws;
        s02 += wc;
        s11 += ws * sn[i];
        s12 += ws * cs[i];
        s22 += wc * cs[i];
        b0 += w * v[i];
        b1 += ws * v[i];
        b2 += wc * v[i];
    }
    ata << s00, s01, s02, s01, s11, s12, s02, s12, s22;
    atb << b0, b1, b2;
}

// The residuals (rᵀWr, rᵀr) and Σ hᵢ² σθᵢ², in the second pass.
template <bool Weighted, bool Angles>
void residual_sums(const Sweep& sw, const double* sn, const double* cs, const Eigen::Vector3d& c, const Eigen::Vector3d& k,
                   double& rss_w, double& rss, double& angle) {
    const double* v = sw.output_v.data();
    for (std::size_t i = 0; i < sw.size(); ++i) {
        double w = 1.0;
        if constexpr (Weighted) w = 1.0 / (sw.sigma_v[i] * sw.sigma_v[i]);
        const double r = v[i] - (c(0) + c(1) * sn[i] + c(2) * cs[i]);
        rss_w += w * r * r;
        rss += r * r;
        if constexpr (Angles) {
            const double h = w * (k(0) + k(1) * sn[i] + k(2) * cs[i]) * (c(1) * cs[i] - c(2) * sn[i]);
            angle += h * h * sw.sigma_angle_deg[i] * sw.sigma_angle_deg[i];
        }
    }
}

template <bool Weighted>
Fit3 fit3(const Sweep& sw, const double* sn, const double* cs) {
    Fit3 f;
    f.dof = static_cast<int>(sw.size()) - 3;
    if (f.dof <= 0) return f;
    Eigen::Matrix3d ata;
    Eigen::Vector3d atb;
    normal_sums<Weighted>(sw, sn, cs, ata, atb);
    const Eigen::LLT<Eigen::Matrix3d> llt(ata);
    if (llt.info() != Eigen::Success) return f;
    const Eigen::Matrix3d inv = llt.solve(Eigen::Matrix3d::Identity());
    if (!(detail::reciprocal_condition(ata, inv) > detail::kMinRcond)) return f;
    f.coef = inv * atb;
    const double p = f.coef(1), q = f.coef(2), b2 = p * p + q * q;
    const bool angles = sw.sigma_angle_deg.size() == sw.size() && b2 > 0.0;
    const Eigen::Vector3d k = angles ? Eigen::Vector3d(inv * Eigen::Vector3d(0.0, -q / b2, p / b2)) : Eigen::Vector3d::Zero();
    double rss_w = 0, angle = 0;
    if (angles)
        residual_sums<Weighted, true>(sw, sn, cs, f.coef, k, rss_w, f.rss_v2, angle);
    else
        residual_sums<Weighted, false>(sw, sn, cs, f.coef, k, rss_w, f.rss_v2, angle);
    f.sigma2 = rss_w / f.dof;
    f.cov = f.sigma2 * inv;
    if (angles) f.angle_u_deg = std::sqrt(angle);
    f.ok = true;
    return f;
}

Estimate sine_fit_on(const Sweep& s, const double* sn, const double* cs) {
    if (s.size() < kMinPoints) return Estimate::failed(kSineFit, Failure::invalid_input, "fewer than 5 points");
    if (s.arc_deg() < kSineFitMinArcDeg)
        return Estimate::failed(kSineFit, Failure::not_applicable,
                                strformat("the sweep spans %.1f deg; sine_fit needs at least %.0f deg", s.arc_deg(), kSineFitMinArcDeg));
    const Fit3 f = s.weighted() ? fit3<true>(s, sn, cs) : fit3<false>(s, sn, cs);
    if (!f.ok)
        return Estimate::failed(kSineFit, Failure::numerical,
                                "the normal equations are singular: the angles do not separate offset and sine");
    // B = hypot(P, Q), α = atan2(Q, P); u by the gradients through C's (P, Q) block.
    const double p = f.coef(1), q = f.coef(2), b2 = p * p + q * q, b = std::sqrt(b2);
    const Eigen::Matrix2d c = f.cov.block<2, 2>(1, 1);
    const Eigen::Vector2d g_phase(-q / b2, p / b2), g_amp(p / b, q / b);
    const double amplitude_u = std::sqrt(std::max(0.0, g_amp.dot(c * g_amp)));
    if (!(b > kMinAmplitudeSnr * amplitude_u))
        return Estimate::failed(kSineFit, Failure::invalid_input,
                                strformat("no sensitivity: the fitted amplitude %.3g V is within %.0f standard uncertainties "
                                          "(%.3g V) of zero",
                                          b, kMinAmplitudeSnr, amplitude_u));
    Estimate e;
    e.estimator = kSineFit;
    e.failure = Failure::none;
    e.misalignment_deg = wrap180_deg(std::atan2(q, p) * kDegPerRad - s.nominal_phase_deg);
    e.uncertainty_deg = std::sqrt(std::max(0.0, g_phase.dot(c * g_phase))) * kDegPerRad;
    e.offset_v = f.coef(0);
    e.sensitivity_v_per_g = b;
    e.points_used = s.size();
    e.residual_rms_v = std::sqrt(f.rss_v2 / static_cast<double>(s.size()));
    e.fit = FitDiagnostics{};
    e.fit->residual_sigma_v = std::sqrt(f.rss_v2 / f.dof);
    if (s.weighted()) e.fit->chi2_per_dof = f.sigma2;
    e.fit->offset_uncertainty_v = std::sqrt(f.cov(0, 0));
    e.fit->sensitivity_uncertainty_v_per_g = amplitude_u;
    e.fit->angle_uncertainty_deg = f.angle_u_deg;
    detail::add_degrees_of_freedom(e, f.dof);
    return e;
}

}  // namespace

Estimate detail::sine_fit(const Sweep& s, const detail::Trig& t) { return sine_fit_on(s, t.s.data(), t.c.data()); }

Estimate sine_fit(const Sweep& s) {
    if (s.size() > kStackPoints) return detail::sine_fit(s, detail::Trig(s));
    std::array<double, kStackPoints> sn, cs;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double a = s.angle_deg[i] * kRadPerDeg;
        sn[i] = std::sin(a);
        cs[i] = std::cos(a);
    }
    return sine_fit_on(s, sn.data(), cs.data());
}

}  // namespace tiltbench::est
