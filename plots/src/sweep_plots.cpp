// The paper's figures of one sweep: the output against the tilt angle with
// the sine fit, the fit's residuals, dV/dθ with its zero crossings and slope
// peaks, and (dV/dθ)⁻¹ with its asymptotes.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/model.hpp"
#include "tiltbench/plots/plot.hpp"

namespace tiltbench::plot {

namespace {

const est::Estimate* ok_estimate(const est::ChannelAnalysis& a, const char* name) {
    const auto* e = a.find(name);
    return e && e->ok() ? e : nullptr;
}

std::string e_text(const est::Estimate* e, const char* name) {
    if (!e) return std::string(name) + ": no estimate";
    return strformat("%s: E = %+.4f deg, u(E) = %.4f deg (1 sigma)%s", name, e->misalignment_deg, e->uncertainty_deg,
                     e->informative() ? "" : ", uninformative");
}

// V = A + B sin(θ + φ0 + E) with sine_fit's A, B, E.
est::SensorModel fitted(const est::Sweep& s, const est::Estimate& e) {
    est::SensorModel m;
    m.offset_v = e.offset_v.value_or(0.0);
    m.sensitivity_v_per_g = e.sensitivity_v_per_g.value_or(0.0);
    m.misalignment_deg = e.misalignment_deg;
    m.nominal_phase_deg = s.nominal_phase_deg;
    return m;
}

// The features a derivative method found, as markers.
void mark_positions(Figure& f, const est::Estimate* e, const char* what_extremum) {
    if (!e) return;
    for (const auto& p : e->positions) {
        if (!p.ok || !std::isfinite(p.found_deg)) continue;
        const bool extremum = p.feature == "extremum";
        Marker m;
        m.x = p.found_deg;
        m.label = strformat("%s %+.2f deg", extremum ? what_extremum : "slope peak", p.found_deg);
        m.color = extremum ? "#c0392b" : "#7d3c98";
        f.markers.push_back(std::move(m));
        // The reciprocal method's two peaks, either side of its asymptote (their midpoint).
        for (const char* peak : {"negative_peak_deg", "positive_peak_deg"})
            for (const auto& v : p.values)
                if (v.name == peak && std::isfinite(v.value))
                    f.markers.push_back({v.value, strformat("%s peak %+.2f deg", peak[0] == 'n' ? "negative" : "positive", v.value), "#2e86c1", true});
    }
}

// Each point's ±1σ: its measured deviation when the sweep is weighted by
// them, else the sine fit's residual scatter (the σ the fit took for all).
std::vector<double> point_sigma_v(const est::Sweep& s, const est::Estimate* sine, std::string& basis) {
    if (s.weighted()) {
        basis = "+-1 sigma measured";
        return s.sigma_v;
    }
    if (sine && sine->fit && std::isfinite(sine->fit->residual_sigma_v)) {
        basis = "+-1 sigma from the residuals";
        return std::vector<double>(s.size(), sine->fit->residual_sigma_v);
    }
    basis = "no sigma";
    return {};
}

}  // namespace

std::optional<Kind> kind_from(std::string_view name) {
    for (int k = 0; k < 4; ++k)
        if (name == kKindNames[k]) return static_cast<Kind>(k);
    return std::nullopt;
}

namespace {

// Figure 1's kind: the points with their sigma and the sine fit through them.
void fit_figure(Figure& f, const est::Sweep& s, const est::Estimate* sine, const std::string& device) {
    f.title = device + ": output against tilt angle";
    f.subtitle = e_text(sine, "sine_fit");
    f.y_label = "output (V)";
    std::string basis;
    auto sigma = point_sigma_v(s, sine, basis);
    Series pts{"points (" + basis + ")", s.angle_deg, s.output_v, std::move(sigma), false, "#1f5fa8", 0, {}};
    f.series.push_back(std::move(pts));
    if (sine) {
        const auto m = fitted(s, *sine);
        Series curve{"V = A + B sin(theta + E)", {}, {}, {}, true, "#e67e22", 0, {}};
        const int n = 400;
        for (int i = 0; i <= n; ++i) {
            const double x = s.angle_deg.front() + (s.angle_deg.back() - s.angle_deg.front()) * i / n;
            curve.x.push_back(x);
            curve.y.push_back(est::model_output_v(m, x));
        }
        f.series.push_back(std::move(curve));
    }
}

// The sine fit's residuals, and beside them the harmonic model's.
void residual_figure(Figure& f, const est::Sweep& s, const est::ChannelAnalysis& a, const est::Estimate* sine,
                     const std::string& device, const est::SuiteOptions& options) {
    f.title = device + ": residuals of the sine fit";
    f.y_label = "residual (mV)";
    f.y_zero_line = 0.0;
    if (!sine) {
        f.subtitle = "sine_fit: no estimate, no residuals";
        return;
    }
    const auto m = fitted(s, *sine);
    std::string basis;
    const auto sigma = point_sigma_v(s, sine, basis);
    Series r{"V - fit (" + basis + ")", {}, {}, {}, false, "#1f5fa8", 0, {}};
    double ss = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double d = (s.output_v[i] - est::model_output_v(m, s.angle_deg[i])) * 1e3;
        r.x.push_back(s.angle_deg[i]);
        r.y.push_back(d);
        if (i < sigma.size()) r.y_err.push_back(sigma[i] * 1e3);
        ss += d * d;
    }
    f.subtitle = strformat("sine fit rms %.3f mV over %zu points", std::sqrt(ss / std::max<std::size_t>(1, s.size())), s.size());
    f.series.push_back(std::move(r));
    // Beside them, the harmonic model's residuals: where the sine's show a
    // curve that the harmonics take away, the sensor is nonlinear (K2, K3).
    const auto curve = est::harmonic_fit_curve_v(s, options.harmonic);
    if (!curve.empty()) {
        Series h{strformat("V - harmonic fit (up to %d)", options.harmonic.highest_harmonic), {}, {}, {}, false, "#e67e22", 0, {}};
        double hs = 0;
        for (std::size_t i = 0; i < s.size(); ++i) {
            const double d = (s.output_v[i] - curve[i]) * 1e3;
            h.x.push_back(s.angle_deg[i]);
            h.y.push_back(d);
            hs += d * d;
        }
        const auto* harm = ok_estimate(a, est::kHarmonicFit);
        f.subtitle += strformat(", harmonic fit rms %.3f mV", std::sqrt(hs / static_cast<double>(s.size())));
        if (harm && harm->harmonic)
            f.subtitle += strformat(" (2nd harmonic p = %.2g)", harm->harmonic->second_harmonic_p);
        f.series.push_back(std::move(h));
    }
}

// dV/dtheta (the paper's Figures 3-5) or its reciprocal, with the zero crossings or asymptotes marked.
void derivative_figure(Figure& f, Kind kind, const est::Sweep& s, const est::ChannelAnalysis& a, const std::string& device,
                       const est::SuiteOptions& options) {
    const auto& derivative = options.derivative;
    const auto d = est::derivative_series(s, derivative);
    const bool recip = kind == Kind::reciprocal;
    const auto* method = ok_estimate(a, recip ? est::kReciprocalDifferential : est::kDifferential);
    f.title = device + (recip ? ": reciprocal of the derivative, (dV/dtheta)^-1" : ": derivative dV/dtheta");
    f.subtitle = e_text(method, recip ? est::kReciprocalDifferential : est::kDifferential) +
                 strformat("; Savitzky-Golay window %.1f deg", derivative.window_deg);
    f.y_label = recip ? "(dV/dtheta)^-1 (deg/mV)" : "dV/dtheta (mV/deg)";
    f.y_zero_line = 0.0;
    Series line{recip ? "(dV/dtheta)^-1" : "dV/dtheta", d.angle_deg, {}, {}, true, "#1f5fa8", 0, {}};
    std::vector<double> mags;
    line.x.clear();
    for (std::size_t i = 0; i < d.angle_deg.size(); ++i) {
        const double mv = d.dv_v_per_deg[i] * 1e3;
        // The reciprocal's pole: dV/dtheta changes sign, the line breaks there.
        if (recip && i > 0 && (mv > 0) != (d.dv_v_per_deg[i - 1] > 0)) {
            line.x.push_back(NAN);
            line.y.push_back(NAN);
        }
        line.x.push_back(d.angle_deg[i]);
        line.y.push_back(recip ? 1.0 / mv : mv);
        if (recip && std::isfinite(1.0 / mv)) mags.push_back(std::fabs(1.0 / mv));
    }
    if (recip && !mags.empty()) {
        // The poles go to infinity: clip at 10x the median magnitude.
        std::nth_element(mags.begin(), mags.begin() + mags.size() / 2, mags.end());
        const double lim = 10.0 * mags[mags.size() / 2];
        f.y_min = -lim;
        f.y_max = lim;
    }
    f.series.push_back(std::move(line));
    mark_positions(f, method, recip ? "asymptote" : "zero crossing");
}

}  // namespace

Figure sweep_figure(Kind kind, const est::Sweep& s, const est::ChannelAnalysis& a, const std::string& device,
                    const est::SuiteOptions& options) {
    Figure f;
    f.x_label = "tilt angle theta (deg)";
    const auto* sine = ok_estimate(a, est::kSineFit);
    switch (kind) {
        case Kind::fit: fit_figure(f, s, sine, device); break;
        case Kind::residuals: residual_figure(f, s, a, sine, device, options); break;
        case Kind::derivative:
        case Kind::reciprocal: derivative_figure(f, kind, s, a, device, options); break;
    }
    return f;
}

}  // namespace tiltbench::plot
