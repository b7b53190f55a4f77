#include "mappers.hpp"

#include <algorithm>
#include <map>
#include <sstream>

#include "json_writer.hpp"
#include "tiltbench/central/replicator.hpp"
#include "tiltbench/daemon/campaign.hpp"
#include "tiltbench/daemon/csv.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/estimators/reversal.hpp"

namespace tiltbench::daemon::mappers {

using nlohmann::json;

namespace {
json opt(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }
json opt_id(const std::optional<std::int64_t>& v) { return v ? json(*v) : json(nullptr); }

// The paper's order (est::kEstimatorNames), then any other (reversal) by name.
int paper_rank(const std::string& name) {
    int i = 0;
    for (const char* n : est::kEstimatorNames) {
        if (name == n) return i;
        ++i;
    }
    return i;
}

json instrument(const db::Instrument& i) {
    return {{"model", i.model}, {"serial", i.serial}, {"calibration_due", i.calibration_due}};
}
}  // namespace

std::vector<db::EstimateRow> in_paper_order(std::vector<db::EstimateRow> rows) {
    std::stable_sort(rows.begin(), rows.end(), [](const auto& a, const auto& b) {
        const int ra = paper_rank(a.estimator), rb = paper_rank(b.estimator);
        return ra != rb ? ra < rb : a.estimator < b.estimator;
    });
    return rows;
}

namespace {
json opt_bool(const std::optional<bool>& v) { return v ? json(*v) : json(nullptr); }

}  // namespace

json estimate(const db::EstimateRow& e) {
    json j = {{"estimator", e.estimator},          {"ok", e.ok},
              {"misalignment_deg", opt(e.misalignment_deg)}, {"uncertainty_deg", opt(e.uncertainty_deg)},
              {"offset_v", opt(e.offset_v)},        {"sensitivity_v_per_g", opt(e.sensitivity_v_per_g)},
              {"informative", opt_bool(e.informative)}, {"flags", e.flag_list()},
              {"fixture_offset_applied_deg", opt(e.fixture_offset_deg)},
              {"fixture_offset_id", opt_id(e.fixture_offset_id)}};
    if (!e.result_json.empty()) j["result"] = json::parse(e.result_json, nullptr, false);
    return j;
}

json verdict(const std::optional<db::Verdict>& v) {
    if (!v) return nullptr;
    return {{"pass", v->pass}, {"limit_deg", v->limit_deg}, {"estimator", v->estimator},
            {"misalignment_deg", opt(v->misalignment_deg)}, {"reason", v->reason}, {"rule", v->rule},
            {"expanded_uncertainty_deg", opt(v->expanded_uncertainty_deg)}};
}

json fixture_offset(const db::FixtureOffset& o) {
    return {{"id", o.id},
            {"offset_deg", o.offset_deg},
            {"uncertainty_deg", o.uncertainty_deg},
            {"measured_utc", o.measured_utc},
            {"age_days", o.age_days},
            {"run_id", opt_id(o.run_id)},
            {"partner_run_id", opt_id(o.partner_run_id)},
            {"devices", o.devices},
            {"chi2", opt(o.chi2)},
            {"dof", o.dof ? json(*o.dof) : json(nullptr)},
            {"p_value", opt(o.p_value)},
            {"consistent", opt_bool(o.consistent)}};
}

json progress(const Progress& p) {
    return {{"state", to_string(p.state)}, {"run_id", p.run_id},       {"sweep_ids", p.sweep_ids},
            {"devices", p.devices},        {"profile", p.profile},     {"point", p.point},
            {"points_total", p.points_total}, {"target_deg", p.target_deg}, {"angle_deg", p.angle_deg},
            {"reason", p.reason},
            // No run since the service started: nothing has elapsed (not the time since the clock's origin).
            {"elapsed_s", p.run_id == 0 ? 0.0 : p.now_s - p.started_s}};
}

json prompt(const drv::Prompt& p, std::optional<double> angle_deg) {
    json j = {{"id", p.id}, {"text", p.text}, {"target_deg", p.target_deg}, {"tolerance_deg", p.tolerance_deg},
              {"settle_s", p.settle_s}, {"kind", p.kind}};
    if (p.orientation_deg) j["orientation_deg"] = *p.orientation_deg;
    if (angle_deg && p.kind == "tilt") j["angle_deg"] = *angle_deg;
    return j;
}

json sweep(const db::SweepRow& s, const std::vector<db::EstimateRow>& estimates, const std::optional<db::Verdict>& v) {
    json e = json::array();
    for (const auto& r : in_paper_order(estimates)) e.push_back(estimate(r));
    return {{"id", s.id},
            {"device", s.serial},
            {"channel", s.channel},
            {"orientation_deg", s.orientation_deg},
            {"status", db::to_string(s.status)},
            {"reason", s.reason},
            {"started_utc", s.started_utc},
            {"finished_utc", s.finished_utc},
            {"points", s.points},
            {"points_planned", s.points_planned ? json(*s.points_planned) : json(nullptr)},
            {"partner_sweep_id", opt_id(s.partner_sweep_id)},
            {"estimates", e},
            {"verdict", verdict(v)}};
}

json run_record(const db::RunRow& r) {
    return {{"station", r.station},
            {"fixture", r.fixture},
            {"lot", r.lot},
            {"part_number", r.part_number},
            {"operator", r.operator_name},
            {"started_by", r.started_by},
            {"profile", r.profile},
            {"started_utc", r.started_utc},
            {"judged", r.judged},
            {"software_version", r.software_version},
            {"git_commit", r.git_commit},
            {"config_hash", r.config_hash},
            {"inclinometer", instrument(r.inclinometer)},
            {"fixture_instrument", instrument(r.fixture_instrument)},
            {"calibration_override", r.calibration_override},
            {"customer", r.receipt.customer},
            {"received_date", r.receipt.received_date},
            {"item_condition", r.receipt.condition},
            {"points_planned", r.points_planned ? json(*r.points_planned) : json(nullptr)}};
}

// {"id": 12, "state": "pass"}, or null: a sweep's latest determination in a list of sweeps.
static json determination_ref(const std::optional<db::DeterminationRef>& d) {
    if (!d) return nullptr;
    return {{"id", d->id}, {"state", db::to_string(d->state)}};
}

std::string upper_word(db::DeterminationState s) {
    std::string w = db::to_string(s);
    for (auto& c : w) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    return w;
}

json run_summary(const db::RunSummary& r) {
    json sweeps = json::array();
    for (const auto& m : r.sweeps)
        sweeps.push_back({{"sweep_id", m.sweep_id}, {"device", m.serial}, {"channel", m.channel},
                          {"status", db::to_string(m.status)}, {"verdict", verdict(m.verdict)},
                          {"determination", determination_ref(m.determination)}});
    return {{"id", r.id},           {"started_utc", r.started_utc}, {"station", r.station},
            {"lot", r.lot},         {"part_number", r.part_number}, {"profile", r.profile},
            {"operator", r.operator_name}, {"state", r.state},      {"orientation_deg", r.orientation_deg},
            {"judged", r.judged},   {"sweeps", sweeps}};
}

json device_summary(const db::DeviceSummary& d) {
    return {{"serial", d.serial},     {"part_number", d.part_number}, {"created_utc", d.created_utc},
            {"sweeps", d.sweeps},     {"last_utc", d.last_utc},       {"last_lot", d.last_lot},
            {"last_state", d.last_state ? json(db::to_string(*d.last_state)) : json(nullptr)},
            {"last_pass", d.last_pass ? json(*d.last_pass) : json(nullptr)}};
}

std::string device_history(const std::string& serial, const db::Page& page, const std::vector<db::HistoryEntry>& entries) {
    JsonWriter w(256 + 900 * entries.size());
    w.begin_object().field("serial", serial).field("limit", page.limit).field("offset", page.offset).key("sweeps").begin_array();
    for (const auto& h : entries) {
        w.begin_object()
            .field("sweep_id", h.sweep.id)
            .field("run_id", h.sweep.run_id)
            .field("status", db::to_string(h.sweep.status))
            .field("started_utc", h.sweep.started_utc)
            .field("station", h.sweep.station)
            .field("orientation_deg", h.sweep.orientation_deg)
            .field("lot", h.sweep.lot)
            .field("part_number", h.sweep.part_number)
            .field("profile", h.sweep.profile)
            .field("operator", h.sweep.operator_name)
            .field("judged", h.sweep.judged)
            .key("estimates")
            .begin_array();
        for (const auto& e : in_paper_order(h.estimates)) {  // as estimate() shows one (no result: history lists, a run shows)
            w.begin_object()
                .field("estimator", e.estimator)
                .field("ok", e.ok)
                .field("misalignment_deg", e.misalignment_deg)
                .field("uncertainty_deg", e.uncertainty_deg)
                .field("offset_v", e.offset_v)
                .field("sensitivity_v_per_g", e.sensitivity_v_per_g)
                .field("informative", e.informative)
                .key("flags")
                .begin_array();
            for (const auto& f : e.flag_list()) w.value(f);
            w.end_array()
                .field("fixture_offset_applied_deg", e.fixture_offset_deg)
                .field("fixture_offset_id", e.fixture_offset_id)
                .end_object();
        }
        w.end_array().key("verdict");
        if (const auto& v = h.verdict)  // as verdict() shows one
            w.begin_object()
                .field("pass", v->pass)
                .field("limit_deg", v->limit_deg)
                .field("estimator", v->estimator)
                .field("misalignment_deg", v->misalignment_deg)
                .field("reason", v->reason)
                .field("rule", v->rule)
                .field("expanded_uncertainty_deg", v->expanded_uncertainty_deg)
                .end_object();
        else
            w.null();
        w.key("determination");
        if (const auto& d = h.determination)
            w.begin_object().field("id", d->id).field("state", db::to_string(d->state)).end_object();
        else
            w.null();
        w.end_object();
    }
    w.end_array().end_object();
    return w.take();
}

namespace {
std::string pass_word(const std::optional<db::Verdict>& v) { return v ? (v->pass ? "PASS" : "FAIL") : ""; }
}  // namespace

json lot_summary(const db::LotSummary& l) {
    return {{"lot", l.name},           {"part_number", l.part_number}, {"devices", l.devices},
            {"sweeps", l.sweeps},      {"created_utc", l.created_utc}, {"first_utc", l.first_utc},
            {"last_utc", l.last_utc},  {"judged", l.judged},           {"passed", l.passed},
            {"yield", opt(l.yield)}};
}

namespace {
json estimator_statistics(const db::EstimatorStatistics& e) {
    json outliers = json::array();
    for (const auto& o : e.outliers)
        outliers.push_back({{"serial", o.serial}, {"sweep_id", o.sweep_id}, {"misalignment_deg", o.misalignment_deg}, {"z", o.z},
                            {"u_deg", o.u_deg}});
    return {{"devices", e.devices},
            {"mean_deg", opt(e.mean_deg)},
            {"stddev_deg", opt(e.stddev_deg)},
            {"mean_abs_deg", opt(e.mean_abs_deg)},
            {"median_deg", opt(e.median_deg)},
            {"mad_deg", opt(e.mad_deg)},
            {"min_deg", opt(e.min_deg)},
            {"max_deg", opt(e.max_deg)},
            {"orientation_deg", e.orientation_deg ? json(*e.orientation_deg) : json(nullptr)},
            {"left_out", e.left_out},
            {"outliers", outliers}};
}
}  // namespace

json lot_statistics(const db::LotStatistics& s) {
    json estimators = json::object();
    for (const auto& e : s.estimators) estimators[e.estimator] = estimator_statistics(e);
    json failures = json::array();
    for (const auto& f : s.failures)
        failures.push_back({{"serial", f.serial}, {"sweep_id", f.sweep_id}, {"misalignment_deg", opt(f.misalignment_deg)}});
    json retests = json::array();
    for (const auto& r : s.retests)
        retests.push_back({{"serial", r.serial}, {"used_sweep_id", r.used_sweep_id}, {"earlier_sweep_ids", r.earlier_sweep_ids}});
    return {{"lot", s.lot},
            {"part_number", s.part_number},
            {"devices", s.devices},
            {"policy", "each device's latest determination in the lot counts (its plan: a single sweep, a reversal pair or a "
                       "two-axis campaign; only pass and fail are judged); its earlier decided ones are listed as retests"},
            {"spec",
             {{"estimator", s.judging_estimator.empty() ? json(nullptr) : json(s.judging_estimator)},
              {"limit_deg", opt(s.limit_deg)},
              {"limits_deg", s.limits_deg},
              {"judged", s.judged},
              {"passed", s.passed},
              {"yield", opt(s.yield)},
              {"cpk", opt(s.cpk)},
              {"failures", failures},
              {"unjudged", s.unjudged},
              {"undecided", [&] {
                   json u = json::array();
                   for (const auto& d : s.undecided)
                       u.push_back({{"serial", d.serial}, {"determination_id", d.determination_id},
                                    {"state", db::to_string(d.state)}, {"reason", d.reason}});
                   return u;
               }()}}},
            {"outlier_rule",
             {{"method", "standardised residual from the robust centre with each value's own u: "
                         "z = (x - median) / sqrt((MAD / 0.6745)^2 + u^2)"},
              {"threshold", s.outlier_z},
              {"min_devices", db::kMinOutlierDevices}}},
            {"retests", retests},
            {"judged", estimator_statistics(s.judged_values)},
            {"estimators", estimators}};
}

json lot_trend(const db::LotTrend& t) {
    return {{"lot", t.lot},           {"first_utc", t.first_utc}, {"last_utc", t.last_utc},
            {"estimator", t.estimator}, {"quantity", t.quantity}, {"devices", t.devices},   {"judged", t.judged},
            {"passed", t.passed},     {"mean_deg", opt(t.mean_deg)}, {"stddev_deg", opt(t.stddev_deg)},
            {"yield", opt(t.yield)},  {"cpk", opt(t.cpk)},         {"limit_deg", opt(t.limit_deg)}};
}

std::string state_word(const db::LotDeviceRow& r) {
    return r.determination ? upper_word(r.determination->state) : pass_word(r.verdict);
}

json lot_device(const db::LotDeviceRow& r) {
    json d = nullptr;
    if (r.determination) d = determination(*r.determination);
    return {{"serial", r.serial},
            {"determination", d},
            {"result", state_word(r)},
            {"sweep_id", r.sweep_id},
            {"run_id", r.run_id},
            {"estimator", r.estimator},
            {"misalignment_deg", opt(r.misalignment_deg)},
            {"uncertainty_deg", opt(r.uncertainty_deg)},
            {"offset_v", opt(r.offset_v)},
            {"sensitivity_v_per_g", opt(r.sensitivity_v_per_g)},
            {"verdict", verdict(r.verdict)},
            {"finished_utc", r.finished_utc},
            {"operator", r.operator_name},
            {"station", r.station}};
}

json replication(const central::ReplicationStatus& r) {
    json out = {{"server", r.server},
                {"connected", r.connected},
                {"backlog_rows", r.backlog_rows},
                {"oldest_age_s", r.oldest_age_s ? json(*r.oldest_age_s) : json(nullptr)},
                {"sent_rows", r.sent_rows},
                {"sent_batches", r.sent_batches},
                {"failures", r.failures},
                {"last_error", r.last_error}};
    out["last_sent_utc"] = r.last_sent_unix_s ? json(db::utc_at(*r.last_sent_unix_s)) : json(nullptr);
    return out;
}

json chain_report(const db::ChainReport& r) {
    return {{"intact", r.intact()},
            {"links", r.links},
            {"rows", r.rows},
            {"pending", r.pending},
            {"break", r.intact() ? json(nullptr) : json{{"table", r.table}, {"row", r.key}, {"link", r.seq}, {"problem", r.problem}}}};
}

json audit_entry(const db::AuditEntry& a) {
    json out = {{"id", a.id},          {"time_utc", a.time_utc}, {"user", a.user}, {"client", a.client},
                {"action", a.action},  {"run_id", opt_id(a.run_id)}, {"outcome", a.outcome},
                {"status", a.status},  {"reason", a.reason},
                {"detail", json::parse(a.detail_json, nullptr, false).is_discarded() ? json(a.detail_json)
                                                                                      : json::parse(a.detail_json, nullptr, false)}};
    if (!a.station.empty()) out["station"] = a.station;  // the lab's: whose entry it is
    return out;
}

json misalignment_vector(const std::optional<db::Store::ReversalResult>& x, const std::optional<db::Store::ReversalResult>& y) {
    const auto axis_json = [](const std::optional<db::Store::ReversalResult>& r) -> json {
        if (!r) return nullptr;
        return {{"misalignment_deg", r->misalignment_deg}, {"uncertainty_deg", r->uncertainty_deg},
                {"sweep_id", r->sweep_id}, {"run_id", r->run_id}, {"started_utc", r->started_utc}};
    };
    json out = {{"x", axis_json(x)}, {"y", axis_json(y)}, {"vector", nullptr}};
    if (x && y) {
        const auto v = est::misalignment_vector(x->misalignment_deg, x->uncertainty_deg, y->misalignment_deg, y->uncertainty_deg);
        out["vector"] = {{"ex_deg", v.ex_deg}, {"ex_u_deg", v.ex_u_deg}, {"ey_deg", v.ey_deg}, {"ey_u_deg", v.ey_u_deg},
                         {"magnitude_deg", v.magnitude_deg}, {"magnitude_u_deg", v.magnitude_u_deg},
                         {"direction_deg", v.direction_deg}, {"direction_u_deg", v.direction_u_deg},
                         {"cov_magnitude_direction_deg2", v.cov_magnitude_direction_deg2}, {"resolved", v.resolved}};
    } else {
        out["reason"] = std::string("needs a consistent reversal pair at ") + (x ? "" : "0/180 deg") +
                        (!x && !y ? " and at " : "") + (y ? "" : "90/270 deg");
    }
    return out;
}

json device_vector(const std::string& serial, const std::vector<db::Store::ReversalResult>& reversals) {
    std::optional<db::Store::ReversalResult> x, y;
    for (const auto& r : reversals) {
        if (r.flags.find("pair_inconsistent") != std::string::npos) continue;
        auto& axis = r.orientation_deg % 180 == 0 ? x : y;
        if (!axis) axis = r;
    }
    json out = {{"serial", serial}};
    out.update(misalignment_vector(x, y));
    return out;
}

json determination(const db::Determination& d) {
    const auto opt = [](const std::optional<double>& v) { return v ? json(*v) : json(nullptr); };
    auto detail = json::parse(d.detail_json, nullptr, false);
    if (detail.is_discarded()) detail = json::object();
    return {{"id", d.id},
            {"serial", d.serial},
            {"lot", d.lot},
            {"part_number", d.part_number},
            {"kind", db::to_string(d.kind)},
            {"state", db::to_string(d.state)},
            {"reason", d.reason},
            {"quantity", db::to_string(d.quantity)},
            {"value_deg", opt(d.value_deg)},
            {"u_deg", opt(d.u_deg)},
            {"U_deg", opt(d.expanded_u_deg)},
            {"k", opt(d.k)},
            {"limit_deg", opt(d.limit_deg)},
            {"rule", d.rule},
            {"false_accept_probability", opt(d.false_accept_probability)},
            {"estimator", d.estimator},
            {"sweeps", d.sweep_ids},
            {"sweep_id", d.sweep_id},
            {"run_id", d.run_id},
            {"supersedes", d.supersedes ? json(*d.supersedes) : json(nullptr)},
            {"decided_utc", d.decided_utc},
            {"detail", detail}};
}

json certificate(const db::CertificateRow& c) {
    const auto or_null = [](const std::string& v) { return v.empty() ? json(nullptr) : json(v); };
    json j = {{"number", c.number},         {"determination_id", c.determination_id}, {"replaces", or_null(c.replaces)},
              {"replaced_by", or_null(c.replaced_by)}, {"issued_utc", c.issued_utc},  {"issued_by", c.issued_by}};
    if (!c.station.empty()) j["station"] = c.station;
    return j;
}

nlohmann::json campaign(const CampaignStatus& st, db::Store& store,
                        const std::function<std::string(std::int64_t, db::RunState)>& shown_state) {
    const auto& c = st.record;
    const auto asked = json::parse(c.request_json, nullptr, false);
    json out = {{"id", c.id}, {"state", st.state}, {"step", st.step}, {"steps", c.orientations_deg.size()},
                {"orientations_deg", c.orientations_deg}, {"station", c.station}, {"created_utc", c.created_utc},
                {"ended_utc", c.end_state ? json(c.ended_utc) : json(nullptr)}, {"reason", c.end_reason},
                {"prompt", st.prompt ? prompt(*st.prompt, std::nullopt) : json(nullptr)}};
    for (const char* k : {"devices", "lot", "part_number", "profile", "operator"})
        if (asked.is_object() && asked.contains(k)) out[k] = asked[k];
    json runs = json::array();
    std::map<std::string, std::pair<std::optional<db::Store::ReversalResult>, std::optional<db::Store::ReversalResult>>> axes;
    for (std::size_t i = 0; i < c.run_ids.size(); ++i) {
        const auto sweeps = store.sweeps_of_run(c.run_ids[i]);
        const auto state = shown_state(c.run_ids[i], db::run_state_of(sweeps));
        runs.push_back({{"step", i}, {"orientation_deg", c.orientations_deg[i]}, {"run_id", c.run_ids[i]}, {"state", state}});
        for (const auto& sw : sweeps)
            for (const auto& e : store.estimates(sw.id)) {
                if (e.estimator != est::kReversal || !e.ok || !e.misalignment_deg || !e.uncertainty_deg ||
                    e.has_flag("pair_inconsistent"))
                    continue;
                auto& axis = sw.orientation_deg % 180 == 0 ? axes[sw.serial].first : axes[sw.serial].second;
                axis = db::Store::ReversalResult{sw.id, c.run_ids[i], sw.orientation_deg, *e.misalignment_deg,
                                                 *e.uncertainty_deg, e.flags, sw.started_utc};
            }
    }
    out["runs"] = runs;
    json results = json::array();
    if (out.contains("devices"))
        for (const auto& d : out["devices"]) {
            const auto serial = d.get<std::string>();
            json r = {{"serial", serial}};
            r.update(misalignment_vector(axes[serial].first, axes[serial].second));
            results.push_back(std::move(r));
        }
    out["results"] = results;
    return out;
}

}  // namespace tiltbench::daemon::mappers
