#include "tiltbench/estimators/suite.hpp"

#include <cmath>

#include "internal.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/sine_fit.hpp"

namespace tiltbench::est {

ChannelAnalysis analyze_channel(const Sweep& s, const SuiteOptions& o) {
    ChannelAnalysis out;
    out.notes = s.notes;
    const detail::Trig trig(s);  // once for every fit and the bound
    Estimate sine = detail::sine_fit(s, trig);
    if (!sine.ok && sine.failure == Failure::invalid_input) {
        out.input_error = InputError{sine.error, std::nullopt};
        out.estimates.push_back(std::move(sine));
        return out;
    }
    out.estimates.push_back(std::move(sine));
    out.estimates.push_back(detail::harmonic_fit(s, trig, o.harmonic));
    out.estimates.push_back(detail::analytical_fit(s, trig, o.analytical));
    out.estimates.push_back(differential(s, o.derivative, o.bootstrap));
    out.estimates.push_back(reciprocal_differential(s, o.derivative, o.bootstrap));

    // Noise from the richest linear model that fitted (its residuals are
    // free of an unmodelled harmonic); B and E for the bound from the model
    // the harmonic test says to trust.
    const Estimate& sf = out.estimates[0];
    const Estimate& hf = out.estimates[1];
    const Estimate& noise_from = hf.ok ? hf : sf;
    if (!noise_from.ok) return out;
    const Value* sig = noise_from.value(s.weighted() ? "chi2_per_dof" : "residual_sigma_v");
    const double scale = s.weighted() ? std::sqrt(sig->value) : sig->value;
    out.noise_v = noise_from.value("residual_sigma_v")->value;
    const Value* significant = hf.ok ? hf.value("second_harmonic_significant") : nullptr;
    const Estimate& model = (significant && significant->value > 0.5) ? hf : sf;
    if (!model.ok) return out;
    out.crb = detail::cramer_rao(s, trig, {*model.sensitivity_v_per_g, model.misalignment_deg, scale});
    // Residuals at rounding level: every uncertainty is rounding noise and
    // their ratios mean nothing.
    constexpr double kNoiselessRelative = 1e-9;
    if (out.noise_v <= kNoiselessRelative * *model.sensitivity_v_per_g) {
        out.notes.push_back("noiseless data: uncertainties are at rounding level, efficiencies not computed");
        return out;
    }
    for (auto& e : out.estimates)
        if (e.ok && e.uncertainty_deg > 0.0 && std::isfinite(e.uncertainty_deg) && std::isfinite(out.crb.crb_deg))
            e.efficiency = std::pow(out.crb.crb_deg / e.uncertainty_deg, 2);
    return out;
}

}  // namespace tiltbench::est
