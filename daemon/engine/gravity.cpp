#include "gravity.hpp"

#include <cmath>
#include <nlohmann/json.hpp>

#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/scale.hpp"

namespace tiltbench::daemon::gravity {

Reference reference_from(const std::vector<db::EstimateRow>& estimates, std::int64_t run_id) {
    Reference r;
    r.run_id = run_id;
    for (const auto& e : estimates) {
        if (!e.ok || !e.sensitivity_v_per_g) continue;
        const auto j = nlohmann::json::parse(e.result_json, nullptr, false);
        const auto number = [&](const char* key) {
            return j.is_object() && j.contains(key) && j[key].is_number() ? j[key].get<double>() : 0.0;
        };
        const Reference::B b{*e.sensitivity_v_per_g, number("sensitivity_uncertainty_v_per_g")};
        if (e.estimator == est::kSineFit) r.sine = b;
        if (e.estimator == est::kHarmonicFit) {
            r.harmonic = b;
            r.second_harmonic = number("second_harmonic_significant") > 0;
        }
    }
    return r;
}

std::string sensitivity_check(const std::string& serial, const est::ChannelAnalysis& a, const Reference& ref,
                              const config::GravityCheck& g) {
    const auto* h = a.find(est::kHarmonicFit);
    const bool harmonic = ref.second_harmonic || (h && h->ok() && h->harmonic && h->harmonic->second_harmonic_significant);
    const std::string by = harmonic ? est::kHarmonicFit : est::kSineFit;
    const auto& then = harmonic ? ref.harmonic : ref.sine;
    const auto* now = a.find(by);
    if (g.sensitivity_tolerance <= 0 || !then || !(then->v_per_g > 0) || !now || !now->ok() || !now->sensitivity_v_per_g)
        return "";
    const double b = *now->sensitivity_v_per_g;
    const double u =
        now->fit && now->fit->sensitivity_uncertainty_v_per_g ? *now->fit->sensitivity_uncertainty_v_per_g : 0.0;
    const double diff = b - then->v_per_g, uc = std::hypot(u, then->u_v_per_g);
    const double relative = diff / then->v_per_g;
    if (std::fabs(diff) <= g.sigmas * uc || std::fabs(relative) <= g.sensitivity_tolerance) return "";
    return strformat("%s's sensitivity (%s) %.5f +- %.5f V/g differs from the %.5f +- %.5f V/g of its previous determination "
                     "(run %lld) by %+.1f %%, beyond gravity_check.sensitivity_tolerance (%.1f %%) and %.0f u: check that "
                     "the device in its slot is %s, its mounting and its channel",
                     serial.c_str(), by.c_str(), b, u, then->v_per_g, then->u_v_per_g, static_cast<long long>(ref.run_id),
                     100 * relative, 100 * g.sensitivity_tolerance, g.sigmas, serial.c_str());
}

std::string flip_check(const std::string& serial, const est::Sweep& sweep, const config::Identity& inclinometer,
                       const config::GravityCheck& g) {
    if (!g.flips) return "";
    const auto f = est::inclinometer_scale(sweep);  // not ok on an arc short of a full circle
    if (!f.ok) return "";
    constexpr double kFlipDeg = 90.0;
    const double error_deg = kFlipDeg * std::fabs(f.inclinometer_scale_error);
    const double allowed_deg = g.sigmas * kFlipDeg * f.inclinometer_scale_error_u + inclinometer.calibration_u_deg;
    if (!(error_deg > allowed_deg)) return "";
    return strformat("the inclinometer reads %s's turn %+.3f %% +- %.3f %% long: at the +-90 deg flip points (+-1 g) it is "
                     "%.3f deg off, more than %.0f u (%.3f deg) plus its stated accuracy (%.3f deg): check the "
                     "inclinometer against its certificate and its mounting",
                     serial.c_str(), 100 * f.inclinometer_scale_error, 100 * f.inclinometer_scale_error_u, error_deg,
                     g.sigmas, kFlipDeg * f.inclinometer_scale_error_u, inclinometer.calibration_u_deg);
}

}  // namespace tiltbench::daemon::gravity
