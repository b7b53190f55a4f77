// Plots as SVG, drawn here (no plotting service): one small figure type —
// axes with 1-2-5 ticks, labels with units, series of points (with error
// bars) or lines, vertical markers, a legend — and the paper's figures of a
// sweep built on it. Pure: data in, SVG text out.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::plot {

struct Series {
    std::string label;
    std::vector<double> x, y;
    std::vector<double> y_err;  // empty, or a ±1σ bar per point
    bool line = false;          // a polyline instead of points
    std::string color = "#1f5fa8";
    double bar_width = 0;       // > 0: bars from 0 to y, this wide (in x units), instead of points
    std::vector<std::string> point_labels;  // empty, or a text above each point
};

// A vertical line at x (a found feature, a limit), labelled at the top.
struct Marker {
    double x = 0;
    std::string label;
    std::string color = "#c0392b";
    bool dashed = true;
};

// A horizontal line at y (a spec limit, a centre line), labelled at the right.
struct HLine {
    double y = 0;
    std::string label;
    std::string color = "#888888";
    bool dashed = false;
};

struct Figure {
    std::string title, subtitle;  // the subtitle carries E and u(E)
    std::string x_label, y_label;  // with their units: "tilt angle (deg)"
    std::vector<Series> series;
    std::vector<Marker> markers;
    std::optional<double> y_zero_line;  // a horizontal reference (0 for residuals, dV/dθ)
    std::vector<HLine> hlines;
    // Non-empty: the x axis is categories (lots, sweeps in time order), a tick
    // and a label at each x given instead of numbers.
    std::vector<std::pair<double, std::string>> x_categories;
    std::optional<double> y_min, y_max;  // clip the y range (the reciprocal's poles)
    bool y_counts = false;               // y counts things: whole-number ticks
    std::optional<double> x_from, x_to;  // widen the x range to at least these (room for labels at the edges)
    int width_px = 900, height_px = 560;
};

std::string render_svg(const Figure& figure);

// Text made safe inside XML and HTML (& < > " escaped).
std::string xml_escape(std::string_view text);

// The paper's figures of one channel's sweep.
enum class Kind { fit, residuals, derivative, reciprocal };
inline constexpr const char* kKindNames[] = {"fit", "residuals", "derivative", "reciprocal"};
std::optional<Kind> kind_from(std::string_view name);

// `device`: what the title names (a serial, a column). The analysis is the
// suite's on `sweep` with `options` (its sine_fit draws the curve, the
// derivative methods' positions the markers, the harmonic model the second
// residuals).
Figure sweep_figure(Kind kind, const est::Sweep& sweep, const est::ChannelAnalysis& analysis, const std::string& device,
                    const est::SuiteOptions& options = {});

// The records' figures, from plain rows (plots/ knows nothing of the store).
// A lot: the histogram of its devices' E (each device's latest completed
// sweep), the spec limits ±L and the outliers marked.
struct LotValue {
    std::string serial;
    double misalignment_deg = 0;
    bool outlier = false;  // by the lot's modified z-score
    bool fails = false;    // outside the spec
};
// `quantity`: what the values are ("E", or a two-axis part's "|E| magnitude"
// ...); `undecided`: members left out for having no decided value (no
// verdict, pending, review).
struct LotHistogramOf {
    std::string estimator, quantity = "E";
    std::optional<double> limit_deg;
    int undecided = 0;
    bool one_sided = false;  // a magnitude or largest component (>= 0): its limit at +L only
};
Figure lot_histogram(const std::string& lot, const LotHistogramOf& of, const std::vector<LotValue>& values);

// A device: E with its ±u over its sweeps in time order.
struct HistoryValue {
    std::string time_utc, lot;  // when it was swept, under which lot
    std::int64_t run_id = 0;
    int orientation_deg = 0;
    double misalignment_deg = 0, uncertainty_deg = 0;
    std::optional<bool> pass;
};
Figure device_history_figure(const std::string& serial, const std::string& estimator,
                             const std::vector<HistoryValue>& oldest_first, std::optional<double> limit_deg);

// A part: its lots' mean E ± sd in time order with the yield above each, the
// spec limits and the centre line of the lot means (a control chart).
struct TrendValue {
    std::string lot, first_utc;
    std::optional<double> mean_deg, stddev_deg, yield;
    int devices = 0;
};
// A part's control chart of its lot means, oldest first, all judged by one
// estimator on one quantity: the individuals (the means, their centre line
// and limits centre +- 2.66 MR_bar, points beyond them marked) or the moving
// ranges (MR_bar and its upper limit 3.267 MR_bar); `left_out`: lots judged
// otherwise (their own chart).
struct ControlLimits {
    std::optional<double> centre, ucl, lcl, mr_bar, mr_ucl;
    std::vector<double> moving_ranges;  // [i - 1]: |mean_i - mean_(i-1)|
};
Figure part_control_chart(const std::string& part, const std::string& estimator, const std::string& quantity, bool moving_range,
                          const std::vector<TrendValue>& oldest_first, const ControlLimits& limits, std::optional<double> limit_deg,
                          int left_out);

}  // namespace tiltbench::plot
