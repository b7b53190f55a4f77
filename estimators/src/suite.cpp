#include "tiltbench/estimators/suite.hpp"

#include <cmath>
#include <optional>

#include "internal.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/sine_fit.hpp"

namespace tiltbench::est {

namespace {

ChannelAnalysis analyze_exact_angles(const Sweep& s, const detail::Trig& trig, const SuiteOptions& o);

// The errors-in-variables sweep (suite.hpp), or none when the angle part is
// negligible or there is no fit to take B and E from.
std::optional<Sweep> errors_in_variables(const Sweep& s, const ChannelAnalysis& a, std::string& note) {
    const Estimate* sf = a.find(kSineFit);
    if (s.sigma_angle_deg.empty() || !sf || !sf->ok() || !sf->sensitivity_v_per_g) return std::nullopt;
    constexpr double kRadPerDeg = 0.017453292519943295;
    const std::size_t n = s.size();
    std::vector<double> angle_var(n);
    double mean_angle_var = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        const double slope = *sf->sensitivity_v_per_g * std::cos((s.angle_deg[i] + s.nominal_phase_deg + sf->misalignment_deg) * kRadPerDeg);
        angle_var[i] = std::pow(slope * s.sigma_angle_deg[i] * kRadPerDeg, 2);
        mean_angle_var += angle_var[i] / static_cast<double>(n);
    }
    // The output's own variance: as weighted, or the unweighted residuals' less the angle part they hold.
    const double resid_var = sf->fit ? sf->fit->residual_sigma_v * sf->fit->residual_sigma_v : 0.0;
    const double own_var = std::max(resid_var - mean_angle_var, 0.01 * resid_var);
    double most = 0.0;
    Sweep w = s;  // keeps sigma_angle_deg: the fits' shared angle part (angle_part_u_deg)
    w.sigma_v.assign(n, 0.0);
    for (std::size_t i = 0; i < n; ++i) {
        const double v_var = s.weighted() ? s.sigma_v[i] * s.sigma_v[i] : own_var;
        if (v_var > 0.0) most = std::max(most, angle_var[i] / v_var);
        w.sigma_v[i] = std::sqrt(v_var + angle_var[i]);
        if (!(w.sigma_v[i] > 0.0)) return std::nullopt;
    }
    if (most < kEivMinShare) return std::nullopt;
    // var(σ̂²) ≈ 2σ⁴/dof for the residuals' variance; the own part is what is
    // left of it, so its relative sd is √(2/dof)·resid/own, and σ's half that.
    if (!s.weighted() && sf->fit && resid_var > 0.0)
        w.sigma_v_rel_sd = 0.5 * std::sqrt(2.0 / std::max(sf->fit->residual_dof, 1)) * resid_var / own_var;
    note = strformat("errors in variables: the angle readings' deviations add up to %.0f %% to a point's variance "
                     "(B cos(theta+E) sigma_theta)^2; every method weighted by them",
                     100.0 * most);
    w.notes.push_back(note);
    return w;
}

}  // namespace

namespace {

// `trig`: the sweep's sines and cosines (the errors-in-variables sweep has its angles).
ChannelAnalysis analyze_clean(const Sweep& s, const detail::Trig& trig, const SuiteOptions& o) {
    auto first = analyze_exact_angles(s, trig, o);
    if (first.input_error) return first;
    std::string note;
    if (const auto w = errors_in_variables(s, first, note)) return analyze_exact_angles(*w, trig, o);
    return first;
}

// The sweep without the points `drop` (indices into it).
Sweep without(const Sweep& s, const std::vector<Outlier>& drop) {
    std::vector<bool> out(s.size(), false);
    for (const auto& d : drop) out[d.index] = true;
    Sweep c = s;
    c.angle_deg.clear();
    c.output_v.clear();
    c.sigma_v.clear();
    c.sigma_angle_deg.clear();
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (out[i]) continue;
        c.angle_deg.push_back(s.angle_deg[i]);
        c.output_v.push_back(s.output_v[i]);
        if (s.weighted()) c.sigma_v.push_back(s.sigma_v[i]);
        if (!s.sigma_angle_deg.empty()) c.sigma_angle_deg.push_back(s.sigma_angle_deg[i]);
    }
    return c;
}

}  // namespace

ChannelAnalysis analyze_channel(const Sweep& s, const SuiteOptions& o) {
    const detail::Trig trig(s);  // once for the outlier test and every fit and the bound
    const auto outliers = o.outlier_threshold > 0 ? detail::find_outliers(s, trig, o.outlier_threshold) : std::vector<Outlier>{};
    if (outliers.empty()) return analyze_clean(s, trig, o);
    const Sweep kept = without(s, outliers);
    auto a = analyze_clean(kept, detail::Trig(kept), o);
    std::string which;
    for (const auto& p : outliers)
        which += strformat("%s%+.2f deg (residual %+.4g V, t = %+.1f)", which.empty() ? "" : "; ", p.angle_deg, p.residual_v,
                           p.studentised);
    const std::string note = strformat("%zu outlier%s left out of every estimate, its studentised residual beyond +/-%g: ",
                                       outliers.size(), outliers.size() == 1 ? "" : "s", o.outlier_threshold) +
                             which;
    a.notes.push_back(note);
    for (auto& e : a.estimates) e.notes.push_back(note);
    a.outliers = outliers;
    return a;
}

namespace {

ChannelAnalysis analyze_exact_angles(const Sweep& s, const detail::Trig& trig, const SuiteOptions& o) {
    ChannelAnalysis out;
    out.notes = s.notes;
    Estimate sine = detail::sine_fit(s, trig);
    if (!sine.ok() && sine.failure == Failure::invalid_input) {
        out.input_error = InputError{sine.error, std::nullopt};
        out.estimates.push_back(std::move(sine));
        return out;
    }
    out.estimates.push_back(std::move(sine));
    out.estimates.push_back(detail::harmonic_fit(s, trig, o.harmonic));
    out.estimates.push_back(detail::analytical_fit(s, trig, o.analytical));
    out.estimates.push_back(differential(s, o.derivative, o.bootstrap));
    out.estimates.push_back(reciprocal_differential(s, o.derivative, o.bootstrap));
    detail::add_nonlinearity(s, trig, out.estimates, o);

    // Noise from the richest linear model that fitted (its residuals are
    // free of an unmodelled harmonic); B and E for the bound from the model
    // the harmonic test says to trust.
    const Estimate& sf = out.estimates[0];
    const Estimate& hf = out.estimates[1];
    const Estimate& noise_from = hf.ok() ? hf : sf;
    if (!noise_from.ok() || !noise_from.fit) return out;
    const FitDiagnostics& fd = *noise_from.fit;
    const double scale = s.weighted() ? std::sqrt(fd.chi2_per_dof.value_or(1.0)) : fd.residual_sigma_v;
    out.noise_v = fd.residual_sigma_v;
    const bool significant = hf.ok() && hf.harmonic && hf.harmonic->second_harmonic_significant;
    const Estimate& model = significant ? hf : sf;
    if (!model.ok()) return out;
    out.crb = detail::cramer_rao(s, trig, {*model.sensitivity_v_per_g, model.misalignment_deg, scale});
    // Residuals at rounding level: every uncertainty is rounding noise and
    // their ratios mean nothing.
    constexpr double kNoiselessRelative = 1e-9;
    if (out.noise_v <= kNoiselessRelative * *model.sensitivity_v_per_g) {
        out.notes.push_back("noiseless data: uncertainties are at rounding level, efficiencies not computed");
        return out;
    }
    for (auto& e : out.estimates)
        if (e.ok() && e.uncertainty_deg > 0.0 && std::isfinite(e.uncertainty_deg) && std::isfinite(out.crb.crb_deg))
            e.efficiency = std::pow(out.crb.crb_deg / e.uncertainty_deg, 2);
    return out;
}

}  // namespace

Judging judging_estimate(const ChannelAnalysis& a, const std::string& method) {
    Judging j;
    const Estimate* e = a.find(method);
    if (!e || !e->ok() || !e->nonlinearity || !(e->nonlinearity->term_deg > e->uncertainty_deg)) {
        j.estimate = e;
        return j;
    }
    const Estimate* h = a.find(kHarmonicFit);
    if (h && h->ok() && h->informative()) {
        j.estimate = h;
        j.note = strformat("judged by harmonic_fit: %s's nonlinearity term (%.3f deg, from K2 = %.3g /g) exceeds its u(E) "
                           "%.3f deg on this arc; a full_circle or symmetric profile would let %s judge",
                           method.c_str(), e->nonlinearity->term_deg, e->nonlinearity->k2_per_g, e->uncertainty_deg,
                           method.c_str());
        return j;
    }
    j.note = strformat("%s's nonlinearity term (%.3f deg) exceeds its u(E) %.3f deg on this arc and harmonic_fit %s: "
                       "a full_circle or symmetric profile is needed",
                       method.c_str(), e->nonlinearity->term_deg, e->uncertainty_deg,
                       !h || !h->ok() ? "failed" : "is uninformative");
    return j;
}

}  // namespace tiltbench::est
