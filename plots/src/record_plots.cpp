// The records' figures: a lot's histogram of E, a device's E over time, a
// part's lot means over time (a control chart).
#include <algorithm>
#include <cmath>

#include "tiltbench/core/format.hpp"
#include "tiltbench/plots/plot.hpp"

namespace tiltbench::plot {

namespace {

const char* kBlue = "#1f5fa8";
const char* kRed = "#c0392b";
const char* kOrange = "#e67e22";
const char* kGreen = "#1e8449";

// A 1-2-5 step near `raw`.
double nice_step(double raw) {
    if (!(raw > 0) || !std::isfinite(raw)) return 1.0;
    const double mag = std::pow(10.0, std::floor(std::log10(raw)));
    const double r = raw / mag;
    return (r < 1.5 ? 1 : r < 3.5 ? 2 : r < 7.5 ? 5 : 10) * mag;
}

void add_limits(Figure& f, std::optional<double> limit_deg, bool vertical, bool one_sided = false) {
    if (!limit_deg) return;
    for (double sign : {-1.0, 1.0}) {
        if (one_sided && sign < 0) continue;
        const double at = sign * *limit_deg;
        const auto label = strformat("spec %+.3g deg", at);
        if (vertical)
            f.markers.push_back({at, label, kRed, true});
        else
            f.hlines.push_back({at, label, kRed, true});
    }
}

// "2026-12-15T10:04:05Z" -> "2026-12-15"
std::string day_of(const std::string& utc) { return utc.substr(0, std::min<std::size_t>(10, utc.size())); }

}  // namespace

// Bins of a 1-2-5 width near Freedman and Diaconis's 2 IQR / n^(1/3) (robust:
// an outlier far out does not widen the bins of the rest), at most 60 over
// the whole range, aligned on multiples of the width.
Figure lot_histogram(const std::string& lot, const LotHistogramOf& of, const std::vector<LotValue>& values) {
    const auto& limit_deg = of.limit_deg;
    Figure f;
    f.title = "lot " + lot + ": misalignment " + of.quantity + " of its devices";
    f.x_label = of.quantity + " by " + of.estimator + " (deg)";
    f.y_label = "devices";
    int fails = 0, outliers = 0;
    for (const auto& v : values) {
        fails += v.fails;
        outliers += v.outlier;
    }
    f.subtitle = strformat("%zu devices (latest determination each)", values.size());
    if (of.undecided > 0) f.subtitle += strformat(", %d undecided left out", of.undecided);
    // |E| for a signed quantity; a magnitude or a largest component is already one.
    const bool signed_quantity = of.quantity.empty() || (of.quantity.front() != '|' && of.quantity.rfind("max", 0) != 0);
    const std::string judged = signed_quantity ? "|" + of.quantity + "|" : of.quantity;
    if (limit_deg) f.subtitle += strformat(", spec %s <= %.3g deg: %d outside", judged.c_str(), *limit_deg, fails);
    f.subtitle += strformat(", outliers (z with each value's own u): %d", outliers);
    if (values.empty()) {
        f.subtitle = of.undecided > 0 ? strformat("no decided value yet: %d undecided", of.undecided)
                                     : std::string("no device has a determination in this lot");
        add_limits(f, limit_deg, true, of.one_sided);
        return f;
    }
    double lo = values.front().misalignment_deg, hi = lo;
    for (const auto& v : values) {
        lo = std::min(lo, v.misalignment_deg);
        hi = std::max(hi, v.misalignment_deg);
    }
    const double n = static_cast<double>(values.size());
    const double span = std::max(hi - lo, 1e-6);
    std::vector<double> sorted;
    for (const auto& v : values) sorted.push_back(v.misalignment_deg);
    std::sort(sorted.begin(), sorted.end());
    const auto quantile = [&](double q) {
        const double at = q * (n - 1);
        const auto i = static_cast<std::size_t>(std::floor(at));
        return i + 1 < sorted.size() ? sorted[i] + (at - i) * (sorted[i + 1] - sorted[i]) : sorted.back();
    };
    const double iqr = quantile(0.75) - quantile(0.25);
    double width = nice_step(iqr > 0 ? 2 * iqr / std::cbrt(n) : span / std::clamp(std::sqrt(n), 5.0, 30.0));
    while (span / width > 60) width = nice_step(width * 2.1);
    const double first = std::floor(lo / width) * width;
    const int bins = std::max(1, static_cast<int>(std::floor((hi - first) / width)) + 1);
    std::vector<double> all(static_cast<std::size_t>(bins), 0.0), bad(static_cast<std::size_t>(bins), 0.0);
    for (const auto& v : values) {
        const int b = std::clamp(static_cast<int>(std::floor((v.misalignment_deg - first) / width)), 0, bins - 1);
        all[static_cast<std::size_t>(b)] += 1;
        if (v.fails) bad[static_cast<std::size_t>(b)] += 1;
    }
    Series in{strformat("devices per %.3g deg", width), {}, {}, {}, false, kBlue, 0, {}};
    Series out{"outside the spec", {}, {}, {}, false, kRed, 0, {}};
    in.bar_width = out.bar_width = width;
    for (int b = 0; b < bins; ++b) {
        const double centre = first + (b + 0.5) * width;
        in.x.push_back(centre);
        in.y.push_back(all[static_cast<std::size_t>(b)]);
        out.x.push_back(centre);
        out.y.push_back(bad[static_cast<std::size_t>(b)]);
    }
    f.series.push_back(std::move(in));
    if (fails) f.series.push_back(std::move(out));
    // Outliers: a labelled mark under their bar's top.
    Series marks{"outlier (|z| > 3.5)", {}, {}, {}, false, kOrange, 0, {}};
    for (const auto& v : values)
        if (v.outlier) {
            const int b = std::clamp(static_cast<int>(std::floor((v.misalignment_deg - first) / width)), 0, bins - 1);
            marks.x.push_back(v.misalignment_deg);
            marks.y.push_back(all[static_cast<std::size_t>(b)] * 0.5);
            marks.point_labels.push_back(v.serial);
        }
    if (!marks.x.empty()) f.series.push_back(std::move(marks));
    add_limits(f, limit_deg, true, of.one_sided);
    const double margin = std::max(2 * width, 0.04 * (std::max(hi, limit_deg.value_or(hi)) - std::min(lo, -limit_deg.value_or(-lo))));
    f.x_from = std::min(lo, limit_deg ? -*limit_deg : lo) - margin;
    f.x_to = std::max(hi, limit_deg.value_or(hi)) + margin;
    f.y_zero_line = 0.0;
    f.y_counts = true;
    return f;
}

Figure device_history_figure(const std::string& serial, const std::string& estimator,
                             const std::vector<HistoryValue>& rows, std::optional<double> limit_deg) {
    Figure f;
    f.title = serial + ": misalignment E over its sweeps";
    f.x_label = "sweep (oldest first): run, date";
    f.y_label = "E by " + estimator + " (deg), +-1 u";
    f.subtitle = strformat("%zu sweeps", rows.size());
    if (limit_deg) f.subtitle += strformat(", spec |E| <= %.3g deg", *limit_deg);
    Series pass{"pass", {}, {}, {}, false, kGreen, 0, {}}, fail{"fail", {}, {}, {}, false, kRed, 0, {}},
        none{"no verdict", {}, {}, {}, false, kBlue, 0, {}};
    for (std::size_t i = 0; i < rows.size(); ++i) {
        const auto& r = rows[i];
        auto& s = !r.pass ? none : *r.pass ? pass : fail;
        s.x.push_back(static_cast<double>(i));
        s.y.push_back(r.misalignment_deg);
        s.y_err.push_back(r.uncertainty_deg);
        f.x_categories.emplace_back(static_cast<double>(i),
                                    strformat("%lld %s", static_cast<long long>(r.run_id), day_of(r.time_utc).c_str()));
    }
    for (auto* s : {&pass, &fail, &none})
        if (!s->x.empty()) f.series.push_back(std::move(*s));
    if (rows.empty()) f.subtitle = "no sweep with an estimate by " + estimator;
    add_limits(f, limit_deg, false);
    f.y_zero_line = 0.0;
    return f;
}

// The centre line is the mean of the lot means; the bars are each lot's ±1 sd
// of its devices (the spread a control chart's reader compares with the spec).
Figure part_control_chart(const std::string& part, const std::string& estimator, const std::string& quantity, bool moving_range,
                          const std::vector<TrendValue>& lots, const ControlLimits& c, std::optional<double> limit_deg, int left_out) {
    Figure f;
    f.title = "part " + part + (moving_range ? ": moving range of the lot means of " : ": lot means of ") + quantity + " by " + estimator;
    f.x_label = "lot (oldest first)";
    f.y_label = moving_range ? "moving range |mean_i - mean_(i-1)| (deg)" : "lot mean " + quantity + " (deg)";
    f.subtitle = strformat("%zu lots", lots.size());
    if (left_out > 0) f.subtitle += strformat(" (%d judged otherwise: their own chart)", left_out);
    for (std::size_t i = 0; i < lots.size(); ++i) f.x_categories.emplace_back(static_cast<double>(i), lots[i].lot);
    Series in{moving_range ? "moving range" : "lot mean (yield above)", {}, {}, {}, true, kBlue, 0, {}};
    Series dots{"", {}, {}, {}, false, kBlue, 0, {}};
    Series out{"beyond a control limit", {}, {}, {}, false, kRed, 0, {}};
    const auto beyond = [&](double y) {
        if (moving_range) return c.mr_ucl && y > *c.mr_ucl;
        return c.ucl && c.lcl && (y > *c.ucl || y < *c.lcl);
    };
    for (std::size_t i = moving_range ? 1 : 0; i < lots.size(); ++i) {
        const double y = moving_range ? (i - 1 < c.moving_ranges.size() ? c.moving_ranges[i - 1] : 0.0) : lots[i].mean_deg.value_or(0.0);
        in.x.push_back(static_cast<double>(i));
        in.y.push_back(y);
        auto& s = beyond(y) ? out : dots;
        s.x.push_back(static_cast<double>(i));
        s.y.push_back(y);
        if (!moving_range && &s == &dots) s.point_labels.push_back(lots[i].yield ? strformat("%.0f %%", *lots[i].yield * 100.0) : std::string("n/a"));
        if (&s == &out) s.point_labels.push_back(lots[i].lot);
    }
    const auto line = [&](std::optional<double> y, const std::string& what, const char* color, bool dashed) {
        if (y) f.hlines.push_back({*y, strformat("%s %+.4f deg", what.c_str(), *y), color, dashed});
    };
    if (moving_range) {
        line(c.mr_bar, "MR_bar", "#555555", false);
        line(c.mr_ucl, "UCL", "#b02a1f", true);
        if (c.mr_bar) f.subtitle += strformat(", MR_bar %.4f deg, UCL 3.267 MR_bar", *c.mr_bar);
        f.y_zero_line = 0.0;
    } else {
        line(c.centre, "centre", "#555555", false);
        line(c.ucl, "UCL", "#b02a1f", true);
        line(c.lcl, "LCL", "#b02a1f", true);
        if (c.centre) f.subtitle += strformat(", centre %+.4f deg", *c.centre);
        if (c.ucl) f.subtitle += ", limits centre +- 2.66 MR_bar";
        else f.subtitle += ", limits from two lots on";
        if (limit_deg && quantity == "E") add_limits(f, limit_deg, false);
    }
    f.subtitle += strformat(", %zu beyond", out.x.size());
    if (!in.x.empty()) f.series.push_back(std::move(in));
    if (!dots.x.empty()) f.series.push_back(std::move(dots));
    if (!out.x.empty()) f.series.push_back(std::move(out));
    if (lots.empty()) f.subtitle = "no lot of this part has a judged value yet";
    return f;
}

}  // namespace tiltbench::plot
