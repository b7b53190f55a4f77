#include "figures.hpp"

#include <algorithm>

#include "tiltbench/estimators/sine_fit.hpp"

#include <map>

#include <nlohmann/json.hpp>

#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/estimators/suite.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/plots/plot.hpp"

namespace tiltbench::daemon::figures {

namespace {

http::Response svg_reply(const plot::Figure& figure) {
    http::Response res;
    res.content_type = "image/svg+xml";
    res.body = plot::render_svg(figure);
    return res;
}

std::optional<plot::Kind> kind_of(const std::string& file) {
    constexpr std::string_view svg = ".svg";
    if (file.size() <= svg.size() || file.compare(file.size() - svg.size(), svg.size(), svg) != 0) return std::nullopt;
    return plot::kind_from(std::string_view(file).substr(0, file.size() - svg.size()));
}

}  // namespace

std::optional<http::Response> unknown_sweep_figure(const std::string& file) {
    if (kind_of(file)) return std::nullopt;
    return http::error(404, "not_found", "no plot '" + file + "': fit.svg, residuals.svg, derivative.svg or reciprocal.svg");
}

const db::SweepRow* sweep_of(const http::Request& rq, std::int64_t run_id, const std::vector<db::SweepRow>& sweeps,
                             http::Response& missing) {
    const auto device = rq.param("device");
    for (const auto& s : sweeps)
        if (!device || s.serial == *device) return &s;
    std::string have;
    for (const auto& s : sweeps) have += (have.empty() ? "" : ", ") + s.serial;
    missing = http::error(404, "not_found",
                          "run " + std::to_string(run_id) + " has no device '" + device.value_or("") + "'; it has " + have);
    return nullptr;
}

// The stated reading noise of the run's inclinometer (instruments.inclinometer.noise_deg), 0 when none.
double stated_angle_noise_deg(const std::string& config_json) {
    const auto cfg = nlohmann::json::parse(config_json, nullptr, false);
    const auto* n = cfg.is_object() ? &cfg : nullptr;
    for (const char* key : {"instruments", "inclinometer", "noise_deg"}) {
        if (!n || !n->is_object() || !n->contains(key)) return 0.0;
        n = &(*n)[key];
    }
    return n->is_number() ? n->get<double>() : 0.0;
}

double nominal_phase_deg(const std::string& config_json, const std::string& slot) {
    const auto cfg = nlohmann::json::parse(config_json, nullptr, false);
    if (!cfg.is_object() || !cfg.contains("duts") || !cfg["duts"].is_array()) return 0.0;
    for (const auto& d : cfg["duts"])
        if (d.is_object() && d.value("slot", "") == slot && d.contains("nominal_phase_deg") && d["nominal_phase_deg"].is_number())
            return d["nominal_phase_deg"].get<double>();
    return 0.0;
}

std::string sweep_svg_or_why(const std::string& file, const db::SweepRow& sweep, const std::vector<db::PointRow>& points,
                             const std::string& config_json, std::optional<std::pair<double, double>> x_range) {
    const auto kind = kind_of(file);
    if (!kind) return "no plot '" + file + "'";
    const auto prepared = est::prepare_sweep(channel_from_points(points, nominal_phase_deg(config_json, sweep.channel),
                                                                 stated_angle_noise_deg(config_json)));
    if (!prepared.sweep) return prepared.error.message;
    const auto analysis = est::analyze_channel(*prepared.sweep);
    auto figure = plot::sweep_figure(*kind, *prepared.sweep, analysis,
                                     sweep.serial + ", run " + std::to_string(sweep.run_id) + " at " +
                                         std::to_string(sweep.orientation_deg) + " deg");
    if (x_range) {
        figure.x_from = figure.x_from ? std::min(*figure.x_from, x_range->first) : x_range->first;
        figure.x_to = figure.x_to ? std::max(*figure.x_to, x_range->second) : x_range->second;
    }
    return plot::render_svg(figure);
}

std::string sweep_fit_or_why(const db::SweepRow& sweep, const std::vector<db::PointRow>& points, const std::string& config_json) {
    const auto prepared = est::prepare_sweep(channel_from_points(points, nominal_phase_deg(config_json, sweep.channel),
                                                                 stated_angle_noise_deg(config_json)));
    if (!prepared.sweep) return prepared.error.message;
    const auto e = est::sine_fit(*prepared.sweep);
    if (!e.ok()) return e.error;
    const auto opt = [](const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); };
    return nlohmann::json{{"device", sweep.serial},       {"sweep_id", sweep.id},
                          {"points", points.size()},      {"estimator", "sine_fit"},
                          {"misalignment_deg", e.misalignment_deg}, {"uncertainty_deg", e.uncertainty_deg},
                          {"offset_v", opt(e.offset_v)},  {"sensitivity_v_per_g", opt(e.sensitivity_v_per_g)}}
        .dump();
}

http::Response sweep_figure_reply(std::int64_t sweep_id, const std::string& svg_or_why) {
    if (svg_or_why.rfind("<svg", 0) != 0)
        return http::error(409, "conflict", "sweep " + std::to_string(sweep_id) + " cannot be drawn yet: " + svg_or_why);
    http::Response res;
    res.content_type = "image/svg+xml";
    res.body = svg_or_why;
    return res;
}

std::optional<http::Response> estimator_of(const http::Request& rq, std::string& estimator, std::string fallback) {
    const auto q = requests::lot_query(rq.param);
    if (!q.value) return http::error(400, q.code, q.error);
    estimator = rq.param("estimator") ? q.value->estimators.front() : std::move(fallback);
    return std::nullopt;
}

namespace {
// How a histogram names a quantity judged.
std::string quantity_label(db::Quantity q) {
    switch (q) {
    case db::Quantity::E: return "E";
    case db::Quantity::E_y: return "E_y";
    case db::Quantity::magnitude: return "|E| (magnitude)";
    case db::Quantity::max_component: return "max(|E_x|, |E_y|)";
    }
    return "E";
}
}  // namespace

// The judging estimator's histogram draws what the lot judged: each member's
// decided determination value (a pair's reversal E, a campaign's magnitude),
// the undecided left out and counted; any other estimator, its estimate of
// each member's judged sweep.
http::Response lot_histogram(const std::string& name, const std::string& estimator, const db::LotStatistics& stats,
                             const std::vector<db::LotDeviceRow>& rows) {
    const db::EstimatorStatistics* es = nullptr;
    for (const auto& e : stats.estimators)
        if (e.estimator == estimator) es = &e;
    const bool judging = estimator == stats.judging_estimator;
    plot::LotHistogramOf of{estimator, "E", judging ? stats.limit_deg : std::nullopt, 0};
    std::map<db::Quantity, int> quantities;
    std::vector<plot::LotValue> values;
    for (const auto& r : rows) {
        const bool by_determination = judging && r.determination;
        if (by_determination && !db::decided(r.determination->state)) {
            ++of.undecided;
            continue;
        }
        if (by_determination) ++quantities[r.determination->quantity];
        const auto& value = by_determination ? r.determination->value_deg : r.misalignment_deg;
        if (!value) continue;
        plot::LotValue v{r.serial, *value, false, false};
        // The judged values' outliers (each with its own u) where the judged values are drawn, else the estimator's.
        const auto& outliers = judging ? stats.judged_values.outliers : es ? es->outliers : stats.judged_values.outliers;
        if (judging || es)
            for (const auto& o : outliers) v.outlier = v.outlier || o.serial == r.serial;
        if (judging)
            for (const auto& f : stats.failures) v.fails = v.fails || f.serial == r.serial;
        values.push_back(std::move(v));
    }
    int most = 0;
    for (const auto& [q, n] : quantities)
        if (n > most) {
            most = n;
            of.quantity = quantity_label(q);
            of.one_sided = q == db::Quantity::magnitude || q == db::Quantity::max_component;
        }
    return svg_reply(plot::lot_histogram(name, of, values));
}

http::Response device_history(const http::Request& rq, const std::string& serial, const std::vector<db::HistoryEntry>& rows) {
    if (rows.empty()) return http::error(404, "not_found", "no device '" + serial + "' has been swept");
    // The judging estimator of its latest judged sweep, sine_fit if none.
    std::string fallback = est::kSineFit;
    std::optional<double> limit;
    for (const auto& h : rows)  // newest first
        if (h.verdict) {
            fallback = h.verdict->estimator;
            limit = h.verdict->limit_deg;
            break;
        }
    std::string estimator;
    if (auto bad = estimator_of(rq, estimator, fallback)) return *bad;
    std::vector<plot::HistoryValue> values;
    for (auto it = rows.rbegin(); it != rows.rend(); ++it)
        for (const auto& e : it->estimates)
            if (e.estimator == estimator && e.ok && e.misalignment_deg && e.uncertainty_deg) {
                // Coloured by the determination that used the sweep, when it is decided by this estimator.
                std::optional<bool> pass;
                if (it->verdict && it->verdict->estimator == estimator && it->determination && db::decided(it->determination->state))
                    pass = it->determination->state == db::DeterminationState::pass;
                values.push_back({it->sweep.started_utc, it->sweep.lot, it->sweep.run_id, it->sweep.orientation_deg,
                                  *e.misalignment_deg, *e.uncertainty_deg, pass});
            }
    return svg_reply(plot::device_history_figure(serial, estimator, values, estimator == fallback ? limit : std::nullopt));
}

std::vector<TrendChart> trend_charts(const std::vector<db::LotTrend>& trend) {
    std::vector<TrendChart> out;
    for (const auto& t : trend) {
        if (!t.mean_deg || t.estimator.empty()) continue;
        auto it = std::find_if(out.begin(), out.end(), [&](const TrendChart& c) { return c.estimator == t.estimator && c.quantity == t.quantity; });
        if (it == out.end()) it = out.insert(out.end(), TrendChart{t.estimator, t.quantity, {}, {}});
        it->lots.push_back(&t);
    }
    for (auto& c : out) {
        std::vector<double> means;
        for (const auto* t : c.lots) means.push_back(*t->mean_deg);
        c.chart = db::individuals_chart(means);
    }
    std::stable_sort(out.begin(), out.end(), [](const TrendChart& a, const TrendChart& b) { return a.lots.size() > b.lots.size(); });
    return out;
}

nlohmann::json trend_charts_json(const std::vector<TrendChart>& charts) {
    const auto opt = [](const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); };
    auto out = nlohmann::json::array();
    for (const auto& c : charts) {
        auto lots = nlohmann::json::array(), outside = nlohmann::json::array(), mr_outside = nlohmann::json::array();
        for (const auto* t : c.lots) lots.push_back(t->lot);
        for (const auto i : c.chart.outside) outside.push_back(c.lots[i]->lot);
        for (const auto i : c.chart.mr_outside) mr_outside.push_back(c.lots[i]->lot);
        out.push_back({{"estimator", c.estimator}, {"quantity", c.quantity}, {"lots", lots}, {"centre_deg", opt(c.chart.centre)},
                       {"mr_bar_deg", opt(c.chart.mr_bar)}, {"ucl_deg", opt(c.chart.ucl)}, {"lcl_deg", opt(c.chart.lcl)},
                       {"mr_ucl_deg", opt(c.chart.mr_ucl)}, {"outside", outside}, {"mr_outside", mr_outside},
                       {"moving_ranges_deg", c.chart.moving_ranges}});
    }
    return out;
}

http::Response part_trend(const http::Request& rq, const std::string& part, const std::vector<db::LotTrend>& trend,
                          std::optional<double> limit_deg) {
    const auto charts = trend_charts(trend);
    const std::string by = rq.param("judged_by").value_or(charts.empty() ? "" : charts.front().estimator);
    const std::string quantity = rq.param("quantity").value_or(charts.empty() ? "E" : charts.front().quantity);
    const std::string kind = rq.param("chart").value_or("individuals");
    if (kind != "individuals" && kind != "moving_range")
        return http::error(400, "bad_request", "chart: '" + kind + "' is not individuals or moving_range");
    const TrendChart* chosen = nullptr;
    for (const auto& c : charts)
        if (c.estimator == by && c.quantity == quantity) chosen = &c;
    if (!chosen && !charts.empty())
        return http::error(404, "not_found", "part " + part + " has no lot judged by " + by + " on " + quantity);
    std::vector<plot::TrendValue> values;
    if (chosen)
        for (const auto* t : chosen->lots) values.push_back({t->lot, t->first_utc, t->mean_deg, t->stddev_deg, t->yield, t->devices});
    plot::ControlLimits limits;
    if (chosen) limits = {chosen->chart.centre, chosen->chart.ucl, chosen->chart.lcl, chosen->chart.mr_bar, chosen->chart.mr_ucl,
                          chosen->chart.moving_ranges};
    const int left_out = static_cast<int>(trend.size()) - static_cast<int>(values.size());
    return svg_reply(plot::part_control_chart(part, by.empty() ? est::kSineFit : by, quantity, kind == "moving_range", values, limits,
                                              limit_deg, left_out));
}

}  // namespace tiltbench::daemon::figures
