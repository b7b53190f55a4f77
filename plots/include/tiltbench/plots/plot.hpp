// Plots as SVG, drawn here (no plotting service): one small figure type —
// axes with 1-2-5 ticks, labels with units, series of points (with error
// bars) or lines, vertical markers, a legend — and the paper's figures of a
// sweep built on it. Pure: data in, SVG text out.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::plot {

struct Series {
    std::string label;
    std::vector<double> x, y;
    std::vector<double> y_err;  // empty, or a ±1σ bar per point
    bool line = false;          // a polyline instead of points
    std::string color = "#1f5fa8";
};

// A vertical line at x (a found feature, a limit), labelled at the top.
struct Marker {
    double x = 0;
    std::string label;
    std::string color = "#c0392b";
    bool dashed = true;
};

struct Figure {
    std::string title, subtitle;  // the subtitle carries E and u(E)
    std::string x_label, y_label;  // with their units: "tilt angle (deg)"
    std::vector<Series> series;
    std::vector<Marker> markers;
    std::optional<double> y_zero_line;  // a horizontal reference (0 for residuals, dV/dθ)
    std::optional<double> y_min, y_max;  // clip the y range (the reciprocal's poles)
    int width_px = 900, height_px = 560;
};

std::string render_svg(const Figure& figure);

// The paper's figures of one channel's sweep.
enum class Kind { fit, residuals, derivative, reciprocal };
inline constexpr const char* kKindNames[] = {"fit", "residuals", "derivative", "reciprocal"};
std::optional<Kind> kind_from(std::string_view name);

// `device`: what the title names (a serial, a column). The analysis is the
// suite's on `sweep` (its sine_fit draws the curve, the derivative methods'
// positions the markers).
Figure sweep_figure(Kind kind, const est::Sweep& sweep, const est::ChannelAnalysis& analysis, const std::string& device,
                    const est::DerivativeOptions& derivative = {});

}  // namespace tiltbench::plot
