#include "mappers.hpp"

#include "json_writer.hpp"

namespace tiltbench::daemon::mappers {

using nlohmann::json;

namespace {
json opt(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }
}  // namespace

json estimate(const db::EstimateRow& e) {
    json j = {{"estimator", e.estimator}, {"ok", e.ok}, {"misalignment_deg", opt(e.misalignment_deg)},
              {"uncertainty_deg", opt(e.uncertainty_deg)}};
    if (!e.result_json.empty()) j["result"] = json::parse(e.result_json, nullptr, false);
    return j;
}

json verdict(const std::optional<db::Verdict>& v) {
    if (!v) return nullptr;
    return {{"pass", v->pass}, {"limit_deg", v->limit_deg}, {"estimator", v->estimator},
            {"misalignment_deg", opt(v->misalignment_deg)}};
}

json progress(const Progress& p) {
    return {{"state", to_string(p.state)}, {"run_id", p.run_id},       {"sweep_ids", p.sweep_ids},
            {"devices", p.devices},        {"profile", p.profile},     {"point", p.point},
            {"points_total", p.points_total}, {"target_deg", p.target_deg}, {"angle_deg", p.angle_deg},
            {"reason", p.reason},          {"elapsed_s", p.now_s - p.started_s}};
}

json prompt(const drv::Prompt& p, std::optional<double> angle_deg) {
    json j = {{"id", p.id}, {"text", p.text}, {"target_deg", p.target_deg}, {"tolerance_deg", p.tolerance_deg},
              {"settle_s", p.settle_s}};
    if (angle_deg) j["angle_deg"] = *angle_deg;
    return j;
}

json sweep(const db::SweepRow& s, const std::vector<db::EstimateRow>& estimates, const std::optional<db::Verdict>& v) {
    json e = json::array();
    for (const auto& r : estimates) e.push_back(estimate(r));
    return {{"id", s.id},
            {"device", s.serial},
            {"channel", s.channel},
            {"orientation_deg", s.orientation_deg},
            {"status", s.status},
            {"reason", s.reason},
            {"started_utc", s.started_utc},
            {"finished_utc", s.finished_utc},
            {"points", s.points},
            {"points_planned", s.points_planned ? json(*s.points_planned) : json(nullptr)},
            {"estimates", e},
            {"verdict", verdict(v)}};
}

std::string device_history(const std::string& serial, const db::Page& page, const std::vector<db::HistoryEntry>& entries) {
    JsonWriter w(256 + 800 * entries.size());
    w.begin_object().field("serial", serial).field("limit", page.limit).field("offset", page.offset).key("sweeps").begin_array();
    for (const auto& h : entries) {
        w.begin_object()
            .field("sweep_id", h.sweep.id)
            .field("run_id", h.sweep.run_id)
            .field("status", h.sweep.status)
            .field("started_utc", h.sweep.started_utc)
            .field("station", h.sweep.station)
            .field("orientation_deg", h.sweep.orientation_deg)
            .field("lot", h.lot)
            .key("estimates")
            .begin_array();
        for (const auto& e : h.estimates)  // as estimate() shows one (no result: history lists, a run shows)
            w.begin_object()
                .field("estimator", e.estimator)
                .field("ok", e.ok)
                .field("misalignment_deg", e.misalignment_deg)
                .field("uncertainty_deg", e.uncertainty_deg)
                .end_object();
        w.end_array().key("verdict");
        if (const auto& v = h.verdict)  // as verdict() shows one
            w.begin_object()
                .field("pass", v->pass)
                .field("limit_deg", v->limit_deg)
                .field("estimator", v->estimator)
                .field("misalignment_deg", v->misalignment_deg)
                .end_object();
        else
            w.null();
        w.end_object();
    }
    w.end_array().end_object();
    return w.take();
}

json lot_summary(const db::LotSummary& l) {
    return {{"lot", l.name}, {"part_number", l.part_number}, {"devices", l.devices}, {"sweeps", l.sweeps},
            {"created_utc", l.created_utc}, {"last_activity_utc", l.last_activity_utc}};
}

json lot_statistics(const db::LotStatistics& s) {
    json outliers = json::array();
    for (const auto& [serial, e] : s.outliers) outliers.push_back({{"serial", serial}, {"misalignment_deg", e}});
    return {{"devices", s.devices}, {"mean_deg", s.mean_deg}, {"stddev_deg", s.stddev_deg},
            {"mean_abs_deg", s.mean_abs_deg}, {"median_deg", s.median_deg}, {"min_deg", s.min_deg},
            {"max_deg", s.max_deg}, {"judged", s.judged}, {"passed", s.passed},
            {"yield", s.yield ? json(*s.yield) : json(nullptr)}, {"outlier_k", s.outlier_k},
            {"outliers", outliers}};
}

}  // namespace tiltbench::daemon::mappers
