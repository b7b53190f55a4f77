// The CSV exports and their sidecar metadata (exports.hpp).
#include "exports.hpp"

#include <cstdio>
#include <nlohmann/json.hpp>
#include <set>

#include "mappers.hpp"
#include "tiltbench/daemon/csv.hpp"
#include "tiltbench/db/rows.hpp"
#include "tiltbench/estimators/result.hpp"

namespace tiltbench::daemon::exports {

using nlohmann::json;

namespace {

std::string number(const std::optional<double>& v) {
    if (!v) return "";
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.9g", *v);
    return buf;
}
std::string number(double v) { return number(std::optional<double>(v)); }

void add_line(std::string& out, const std::vector<std::string>& fields) {
    for (std::size_t i = 0; i < fields.size(); ++i) {
        if (i) out += ',';
        out += csv_field(fields[i]);
    }
    out += '\n';
}

// A `#` line's text: control characters as spaces, formulas as text.
std::string comment_text(std::string v) {
    for (auto& c : v)
        if (static_cast<unsigned char>(c) < 0x20) c = ' ';
    return spreadsheet_safe_text(v);
}

const db::EstimateRow* find(const std::vector<db::EstimateRow>& rows, const std::string& name) {
    for (const auto& r : rows)
        if (r.estimator == name) return &r;
    return nullptr;
}

// The orientations a determination's evidence was swept at: a single sweep's
// own, each pair's lower and the one 180 deg from it ("0/180", "0/180 90/270").
std::string orientations(const db::LotDeviceRow& r) {
    const auto* d = r.determination ? &*r.determination : nullptr;
    if (!d || d->kind == db::DeterminationKind::single) return std::to_string(r.orientation_deg);
    const auto detail = json::parse(d->detail_json, nullptr, false);
    std::string out;
    if (detail.is_object() && detail.contains("evidence") && detail["evidence"].is_array())
        for (const auto& e : detail["evidence"]) {
            const int o = e.value("orientation_deg", 0);
            out += (out.empty() ? "" : " ") + std::to_string(o) + "/" + std::to_string((o + 180) % 360);
        }
    return out;
}

}  // namespace

std::optional<http::Response> form_of(const http::Request& rq, Form& form) {
    if (const auto m = rq.param("metadata")) {
        if (*m != "comments" && *m != "none")
            return http::error(400, "bad_request", "metadata: '" + *m + "' is not one of none (the sidecar "
                                                   "NAME.csv-metadata.json has it), comments (# lines before the header)");
        form.comments = *m == "comments";
    }
    if (const auto b = rq.param("bom")) {
        if (*b != "0" && *b != "1") return http::error(400, "bad_request", "bom: '" + *b + "' is not 0 or 1 (a UTF-8 byte order mark first)");
        form.bom = *b == "1";
    }
    return std::nullopt;
}

std::string csv(const Table& t, const Form& form) {
    std::string out;
    if (form.bom) out += "\xEF\xBB\xBF";
    if (form.comments) {
        out += "# " + comment_text(t.title) + "\n";
        for (const auto& [k, v] : t.about) out += "# " + k + ": " + comment_text(v) + "\n";
        for (const auto& c : t.columns) out += "# column " + comment_text(c.name) + ": " + comment_text(c.description) + "\n";
    }
    std::vector<std::string> names;
    for (const auto& c : t.columns) names.push_back(c.name);
    add_line(out, names);
    out += t.rows;
    return out;
}

json metadata(const Table& t, const std::string& csv_path) {
    json about = json::object();
    for (const auto& [k, v] : t.about) about[k] = v;
    json columns = json::array();
    for (const auto& c : t.columns) columns.push_back({{"name", c.name}, {"titles", c.name}, {"dc:description", c.description}});
    return {{"@context", "http://www.w3.org/ns/csvw"},
            {"url", csv_path},
            {"dc:title", t.title},
            {"dialect", {{"header", true}, {"commentPrefix", "#"}, {"encoding", "utf-8"}}},
            {"tiltbench:about", about},
            {"tableSchema", {{"columns", columns}}}};
}

Table points(std::int64_t run_id, const db::RunRow& record, const std::vector<db::SweepRow>& sweeps,
             const std::vector<std::vector<db::PointRow>>& points) {
    Table t;
    t.title = "tiltbench points of run " + std::to_string(run_id);
    t.about = {{"station", record.station},
               {"fixture", record.fixture},
               {"lot", record.lot},
               {"part_number", record.part_number},
               {"operator", record.operator_name},
               {"profile", record.profile},
               {"orientation_deg", sweeps.empty() ? std::string() : std::to_string(sweeps.front().orientation_deg)},
               {"started_utc", record.started_utc},
               {"software_version", record.software_version},
               {"git_commit", record.git_commit},
               {"config_hash", record.config_hash},
               {"inclinometer", record.inclinometer.model +
                                    (record.inclinometer.serial.empty() ? "" : ", serial " + record.inclinometer.serial)}};
    t.columns = {{"seq", "the point's number in the sweep (a point taken again keeps its number)"},
                 {"time_utc", "when the point was taken, UTC (ISO 8601)"},
                 {"target_deg", "the tilt asked for, deg"},
                 {"angle_deg", "the inclinometer's mean reading, deg"},
                 {"angle_deg_std", "the deviation of its readings, deg (1 sigma)"},
                 {"temperature_c", "the room's temperature, degC (empty: no environment sensor)"},
                 {"humidity_pct", "the room's relative humidity, % (empty: no environment sensor)"}};
    for (const auto& s : sweeps) {
        const std::string who = "device " + s.serial + ", slot " + s.channel + ", sweep " + std::to_string(s.id) + " (" +
                                db::to_string(s.status) + ")";
        t.columns.push_back({s.serial + "_v", "the output of " + who + ", mean of its samples, V"});
        t.columns.push_back({s.serial + "_v_std", "the deviation of its samples, V (1 sigma)"});
        t.columns.push_back({s.serial + "_v_n", "the samples averaged"});
    }
    for (std::size_t k = 0; !points.empty() && k < points[0].size(); ++k) {
        const auto& p = points[0][k];
        std::vector<std::string> f = {std::to_string(p.seq), p.time_utc,           number(p.target_deg), number(p.angle_deg),
                                      number(p.angle_std_deg), number(p.temperature_c), number(p.humidity_pct)};
        for (const auto& col : points) {
            const bool has = k < col.size();
            f.push_back(has ? number(col[k].output_v) : "");
            f.push_back(has ? number(col[k].output_std_v) : "");
            f.push_back(has ? std::to_string(col[k].samples) : "");
        }
        add_line(t.rows, f);
    }
    return t;
}

Table lot_devices(const std::string& lot, const std::vector<db::LotDeviceRow>& rows,
                  const std::vector<std::pair<std::string, std::string>>& extra, const std::string& release,
                  const std::vector<std::string>& outliers) {
    Table t;
    t.title = "tiltbench lot " + lot + ": one row per device, its latest determination in the lot and the sweep it judged";
    t.about = {{"lot", lot}, {"released", release.empty() ? "no" : release}};
    t.columns = {
        {"serial", "the device"},
        {"state", "its determination's result: PASS, FAIL, NO_VERDICT, PENDING, REVIEW (before determinations: the sweep's verdict)"},
        {"plan", "single, reversal or two_axis"},
        {"quantity", "what is judged: E, E_y, magnitude or max_component"},
        {"value_deg", "the judged value, deg"},
        {"u_1sigma_deg", "its standard uncertainty u, deg (1 sigma)"},
        {"k", "the coverage factor of U"},
        {"U_deg", "the expanded uncertainty U = k u, deg (about 95 %)"},
        {"limit_deg", "the part's limit on |quantity|, deg"},
        {"rule", "the decision rule: simple (the value within the limit) or guard_band (value + U within it)"},
        {"orientations_deg", "the orientations swept: one, or each reversal pair as a/b"},
        {"reason", "why a result is not PASS or FAIL, or what the engineer decided"},
        {"determination_id", "the determination"},
        {"sweep_id", "the sweep holding the judged estimate"},
        {"partner_sweep_id", "its reversal partner (empty: none)"},
        {"run_id", "the run of that sweep"},
        {"estimator", "the estimator of the columns that follow"},
        {"misalignment_deg", "its E, deg"},
        {"uncertainty_1sigma_deg", "its u(E), deg (1 sigma)"},
        {"offset_v", "the fitted offset A, V"},
        {"sensitivity_v_per_g", "the fitted sensitivity B, V/g"},
        {"flags", "the estimate's flags, and outlier (judged with each value's own u, see the lot page)"},
        {"finished_utc", "when the sweep ended, UTC"},
        {"operator", "who swept it"},
        {"station", "the station that swept it"},
        {"signatures", "the determination's signatures (VOID: changed since signing)"},
        {"certificate", "its certificate's number"}};
    const std::set<std::string> outlier(outliers.begin(), outliers.end());
    for (std::size_t i = 0; i < rows.size(); ++i) {
        const auto& r = rows[i];
        const auto* d = r.determination ? &*r.determination : nullptr;
        const auto limit = d ? d->limit_deg : r.verdict ? std::optional<double>(r.verdict->limit_deg) : std::nullopt;
        std::string flags = r.flags;
        if (outlier.count(r.serial)) flags += std::string(flags.empty() ? "" : " ") + "outlier";
        add_line(t.rows, {r.serial, mappers::state_word(r), d ? db::to_string(d->kind) : "", d ? db::to_string(d->quantity) : "",
                          number(d ? d->value_deg : std::nullopt), number(d ? d->u_deg : std::nullopt), number(d ? d->k : std::nullopt),
                          number(d ? d->expanded_u_deg : std::nullopt), number(limit), d ? d->rule : "", orientations(r),
                          d ? d->reason : "", d ? std::to_string(d->id) : "", std::to_string(r.sweep_id),
                          r.partner_sweep_id ? std::to_string(*r.partner_sweep_id) : "", std::to_string(r.run_id), r.estimator,
                          number(r.misalignment_deg), number(r.uncertainty_deg), number(r.offset_v), number(r.sensitivity_v_per_g),
                          flags, r.finished_utc, r.operator_name, r.station, i < extra.size() ? extra[i].first : "",
                          i < extra.size() ? extra[i].second : ""});
    }
    return t;
}

Table device_history(const std::string& serial, const std::vector<db::HistoryEntry>& entries) {
    Table t;
    t.title = "tiltbench device history: " + serial + ", newest first";
    t.about = {{"serial", serial}};
    t.columns = {{"sweep_id", "the sweep"},
                 {"run_id", "its run"},
                 {"started_utc", "when it started, UTC"},
                 {"finished_utc", "when it ended, UTC"},
                 {"status", "completed, failed, aborted, interrupted or running"},
                 {"station", "the station"},
                 {"lot", "the lot"},
                 {"part_number", "the part"},
                 {"profile", "the sweep's profile"},
                 {"operator", "who swept it"},
                 {"orientation_deg", "the orientation on the plate, deg"},
                 {"estimator", "the judging estimator (sine_fit when the sweep was not judged)"},
                 {"misalignment_deg", "its E, deg"},
                 {"uncertainty_1sigma_deg", "its u(E), deg (1 sigma)"},
                 {"offset_v", "the fitted offset A, V"},
                 {"sensitivity_v_per_g", "the fitted sensitivity B, V/g"},
                 {"verdict", "the state of the latest determination that used the sweep: PASS, FAIL, NO_VERDICT, PENDING or REVIEW"},
                 {"limit_deg", "the part's limit, deg"},
                 {"determination_id", "that determination"}};
    for (const auto& h : entries) {
        const std::string name = h.verdict ? h.verdict->estimator : est::kSineFit;
        const auto* e = find(h.estimates, name);
        const auto* a = e && e->offset_v ? e : find(h.estimates, est::kSineFit);
        const auto& s = h.sweep;
        add_line(t.rows, {std::to_string(s.id), std::to_string(s.run_id), s.started_utc, s.finished_utc, db::to_string(s.status),
                          s.station, s.lot, s.part_number, s.profile, s.operator_name, std::to_string(s.orientation_deg), name,
                          number(e && e->ok ? e->misalignment_deg : std::nullopt),
                          number(e && e->ok ? e->uncertainty_deg : std::nullopt), number(a && a->ok ? a->offset_v : std::nullopt),
                          number(a && a->ok ? a->sensitivity_v_per_g : std::nullopt),
                          h.determination ? mappers::upper_word(h.determination->state) : std::string(),
                          number(h.verdict ? std::optional<double>(h.verdict->limit_deg) : std::nullopt),
                          h.determination ? std::to_string(h.determination->id) : std::string()});
    }
    return t;
}

}  // namespace tiltbench::daemon::exports
