#include "tiltbench/estimators/sine_fit.hpp"

#include "tiltbench/core/format.hpp"
#include <cmath>
#include <cstdio>

#include "internal.hpp"

namespace tiltbench::est {

Estimate detail::sine_fit(const Sweep& s, const detail::Trig& t) {
    if (s.size() < kMinPoints)
        return Estimate::failed(kSineFit, Failure::invalid_input, "fewer than 5 points");
    if (s.arc_deg() < kSineFitMinArcDeg) {
        std::string buf;
        buf = strformat("the sweep spans %.1f deg; sine_fit needs at least %.0f deg", s.arc_deg(),
                      kSineFitMinArcDeg);
        return Estimate::failed(kSineFit, Failure::not_applicable, buf);
    }
    const auto f = detail::fit_harmonics<3>(s, t, s.output_v.data());
    if (!f.ok)
        return Estimate::failed(kSineFit, Failure::numerical,
                                "the normal equations are singular: the angles do not separate offset and sine");
    const auto ph = detail::fundamental_phase(f);
    if (!(ph.amplitude > kMinAmplitudeSnr * ph.amplitude_u)) {
        std::string buf;
        buf = strformat("no sensitivity: the fitted amplitude %.3g V is within %.0f standard uncertainties "
                      "(%.3g V) of zero",
                      ph.amplitude, kMinAmplitudeSnr, ph.amplitude_u);
        return Estimate::failed(kSineFit, Failure::invalid_input, buf);
    }
    Estimate e;
    e.estimator = kSineFit;
    e.failure = Failure::none;
    e.misalignment_deg = wrap180_deg(ph.phase_rad * kDegPerRad - s.nominal_phase_deg);
    e.uncertainty_deg = ph.phase_u_rad * kDegPerRad;
    e.offset_v = f.coef(0);
    e.sensitivity_v_per_g = ph.amplitude;
    e.points_used = s.size();
    e.residual_rms_v = std::sqrt(f.rss_v2 / static_cast<double>(s.size()));
    e.fit = FitDiagnostics{};
    e.fit->residual_sigma_v = std::sqrt(f.rss_v2 / f.dof);
    if (s.weighted()) e.fit->chi2_per_dof = f.sigma2;
    e.fit->offset_uncertainty_v = std::sqrt(f.cov(0, 0));
    e.fit->sensitivity_uncertainty_v_per_g = ph.amplitude_u;
    e.fit->angle_uncertainty_deg = detail::angle_part_u_deg(s, t, f);
    detail::add_degrees_of_freedom(e, f.dof);
    return e;
}

Estimate sine_fit(const Sweep& s) { return detail::sine_fit(s, detail::Trig(s)); }

}  // namespace tiltbench::est
