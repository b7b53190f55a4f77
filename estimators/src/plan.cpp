#include "tiltbench/estimators/plan.hpp"

#include <cmath>

#include "tiltbench/estimators/crb.hpp"
#include "tiltbench/core/format.hpp"

namespace tiltbench::est {

std::vector<double> plan_angles(double from_deg, double to_deg, double step_deg) {
    std::vector<double> a;
    const long n = static_cast<long>(std::floor((to_deg - from_deg) / step_deg + 1e-9));
    for (long k = 0; k <= n; ++k) a.push_back(from_deg + static_cast<double>(k) * step_deg);
    if (to_deg - a.back() > 1e-9) a.push_back(to_deg);
    return a;
}

namespace {

Plan plan_on(const PlanRequest& r, bool offer_symmetric);

}  // namespace

Plan plan_sweep(const PlanRequest& r) { return plan_on(r, true); }

namespace {

Plan plan_on(const PlanRequest& r, bool offer_symmetric) {
    Plan out;
    const auto refuse = [&](const char* why) {
        out.error = why;
        return out;
    };
    if (!(r.target_u_deg > 0) || !(r.noise_v > 0) || !(r.sensitivity_v_per_g > 0))
        return refuse("the target u, the noise and the sensitivity must be positive");
    if (!(r.to_deg > r.from_deg) || std::fabs(r.from_deg) > 360 || std::fabs(r.to_deg) > 360)
        return refuse("the range must run upwards within -360..+360 deg");
    if (!(r.point_fixed_s >= 0) || !(r.sample_s > 0) || r.max_samples < 1 || r.max_samples > (1 << 20))
        return refuse("the timing must be >= 0 s a point and > 0 s a sample, and max samples 1 to 2^20");
    for (double step : r.steps_deg) {
        if (!(step > 0) || (r.to_deg - r.from_deg) / step > 1e5) continue;
        Sweep s;
        s.angle_deg = plan_angles(r.from_deg, r.to_deg, step);
        if (s.size() < kMinPoints) continue;
        const auto design = arc_design(s.angle_deg, r.sensitivity_v_per_g, r.misalignment_deg);
        const bool harmonic = design.ok && design.nonlinearity_ratio > 1.0;
        const double per_sample = harmonic ? design.harmonic_u_deg * r.noise_v
                                           : cramer_rao(s, {r.sensitivity_v_per_g, r.misalignment_deg, r.noise_v}).crb_deg;
        if (!std::isfinite(per_sample)) continue;
        if (!out.design.ok || !out.best) out.design = design;
        // The bound scales as 1/√m: the fewest samples that meet the target, in powers of two.
        for (int m = 1; m <= r.max_samples; m *= 2) {
            const double u = per_sample / std::sqrt(static_cast<double>(m));
            if (u > r.target_u_deg) continue;
            PlanCandidate c{step, static_cast<int>(s.size()), m, u,
                            static_cast<double>(s.size()) * (r.point_fixed_s + m * r.sample_s),
                            harmonic ? "harmonic_fit" : "sine_fit"};
            out.fastest_per_step.push_back(c);
            if (!out.best || c.duration_s < out.best->duration_s - 1e-9 ||
                (std::fabs(c.duration_s - out.best->duration_s) <= 1e-9 && c.samples_per_point < out.best->samples_per_point)) {
                out.best = c;
                out.design = design;
            }
            break;
        }
    }
    if (offer_symmetric && out.design.ok && out.design.nonlinearity_ratio > 1.0) {
        PlanRequest sym = r;
        sym.from_deg = -180.0;
        sym.to_deg = 0.0;
        out.symmetric = plan_on(sym, false).best;
    }
    return out;
}

}  // namespace

}  // namespace tiltbench::est
