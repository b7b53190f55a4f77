#include "figures.hpp"

#include "tiltbench/daemon/requests.hpp"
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

}  // namespace

std::optional<http::Response> estimator_of(const http::Request& rq, std::string& estimator, std::string fallback) {
    const auto q = requests::lot_query(rq.param);
    if (!q.value) return http::error(400, q.code, q.error);
    estimator = rq.param("estimator") ? q.value->estimators.front() : std::move(fallback);
    return std::nullopt;
}

http::Response lot_histogram(const std::string& name, const std::string& estimator, const db::LotStatistics& stats,
                             const std::vector<db::LotDeviceRow>& rows) {
    const db::EstimatorStatistics* es = nullptr;
    for (const auto& e : stats.estimators)
        if (e.estimator == estimator) es = &e;
    const bool judging = estimator == stats.judging_estimator;
    std::vector<plot::LotValue> values;
    for (const auto& r : rows) {
        if (!r.misalignment_deg) continue;
        plot::LotValue v{r.serial, *r.misalignment_deg, false, false};
        if (es)
            for (const auto& o : es->outliers) v.outlier = v.outlier || o.serial == r.serial;
        if (judging)
            for (const auto& f : stats.failures) v.fails = v.fails || f.serial == r.serial;
        values.push_back(std::move(v));
    }
    return svg_reply(plot::lot_histogram(name, estimator, values, judging ? stats.limit_deg : std::nullopt));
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
                std::optional<bool> pass;
                if (it->verdict && it->verdict->estimator == estimator) pass = it->verdict->pass;
                values.push_back({it->sweep.started_utc, it->sweep.lot, it->sweep.run_id, it->sweep.orientation_deg,
                                  *e.misalignment_deg, *e.uncertainty_deg, pass});
            }
    return svg_reply(plot::device_history_figure(serial, estimator, values, estimator == fallback ? limit : std::nullopt));
}

http::Response part_trend(const std::string& part, const std::vector<db::LotTrend>& trend, std::optional<double> limit_deg) {
    std::vector<plot::TrendValue> values;
    std::string estimator = est::kSineFit;
    for (const auto& t : trend) {
        values.push_back({t.lot, t.first_utc, t.mean_deg, t.stddev_deg, t.yield, t.devices});
        if (!t.estimator.empty()) estimator = t.estimator;
    }
    return svg_reply(plot::part_trend_figure(part, estimator, values, limit_deg));
}

}  // namespace tiltbench::daemon::figures
