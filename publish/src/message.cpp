// The messages of the events (message.hpp), from the station's records.
#include "tiltbench/publish/message.hpp"

#include <tiltbench/db/run_state.hpp>
#include <tiltbench/db/store.hpp>

#include <nlohmann/json.hpp>

#include <cctype>
#include <map>

namespace tiltbench::publish {

using nlohmann::json;

namespace {

json opt(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }
json opt(const std::optional<std::int64_t>& v) { return v ? json(*v) : json(nullptr); }

// A path segment with every byte outside RFC 3986's unreserved set percent-encoded.
std::string segment(const std::string& s) {
    static const char* hex = "0123456789ABCDEF";
    std::string out;
    for (const unsigned char c : s) {
        if (std::isalnum(c) || c == '-' || c == '.' || c == '_' || c == '~') {
            out += static_cast<char>(c);
        } else {
            out += '%';
            out += hex[c >> 4];
            out += hex[c & 15];
        }
    }
    return out;
}

json signature_json(const db::SignatureRow& g) {
    return {{"id", g.id},           {"record_kind", g.record_kind},       {"record_key", g.record_key},
            {"user", g.user_name},  {"printed_name", g.printed_name},     {"role", g.role},
            {"meaning", db::to_string(g.meaning)}, {"comment", g.comment}, {"signed_utc", g.signed_utc},
            {"record_sha256", g.record_sha256}};
}

// The certificate as of the event: its number once issued (by then), and where to get it.
json certificate_json(const db::Determination& d, const std::optional<db::CertificateRow>& c, std::int64_t upto,
                      const Site& site) {
    if (c && c->id <= upto)
        return {{"number", c->number}, {"url", site.base_url + "/api/v1/certificates/" + segment(c->number) + "/document"}};
    return {{"number", nullptr},
            {"url", site.base_url + "/api/v1/devices/" + segment(d.serial) + "/certificate?sweep=" + std::to_string(d.sweep_id)}};
}

json determination_json(db::Store& store, std::int64_t id, const db::EventRow& e, const Site& site) {
    const auto r = store.determination_record(id);
    const auto& d = r.determination;
    json sigs = json::array();
    for (const auto& g : r.signatures)
        if (g.id <= e.signatures_upto) sigs.push_back(signature_json(g));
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
            {"expanded_u_deg", opt(d.expanded_u_deg)},
            {"k", opt(d.k)},
            {"limit_deg", opt(d.limit_deg)},
            {"rule", d.rule},
            {"false_accept_probability", opt(d.false_accept_probability)},
            {"estimator", d.estimator},
            {"run_id", d.run_id},
            {"sweep_id", d.sweep_id},
            {"sweep_ids", d.sweep_ids},
            {"supersedes", opt(d.supersedes)},
            {"decided_utc", d.decided_utc},
            {"signatures", sigs},
            {"certificate", certificate_json(d, r.certificate, e.certificates_upto, site)},
            {"url", site.base_url + "/api/v1/determinations/" + std::to_string(d.id)}};
}

json signature_event(db::Store& store, const db::EventRow& e, const Site& site) {
    const auto g = store.signature(e.subject_id);
    if (!g) throw db::NotFound("signature " + std::to_string(e.subject_id) + " of event " + std::to_string(e.seq) + " is not there");
    json out = {{"signature", signature_json(*g)}};
    if (g->record_kind == "determination") out["determination"] = determination_json(store, std::stoll(g->record_key), e, site);
    else out["lot"] = g->record_key;
    return out;
}

json lot_release_event(db::Store& store, const db::EventRow& e, const Site& site) {
    const auto g = store.signature(e.subject_id);
    if (!g) throw db::NotFound("signature " + std::to_string(e.subject_id) + " of event " + std::to_string(e.seq) + " is not there");
    json members = json::array();
    std::map<std::string, int> counts;
    std::string part;
    for (const auto& d : store.lot_members_at(g->record_key, e.determinations_upto)) {  // as they were when it was signed
        const std::string state = db::to_string(d.state);
        ++counts[state];
        if (part.empty()) part = d.part_number;
        members.push_back({{"serial", d.serial},
                           {"determination_id", d.id},
                           {"state", state},
                           {"value_deg", opt(d.value_deg)},
                           {"expanded_u_deg", opt(d.expanded_u_deg)}});
    }
    return {{"lot", g->record_key},
            {"part_number", part},
            {"signature", signature_json(*g)},
            {"members", members},
            {"counts", counts},
            {"url", site.base_url + "/api/v1/lots/" + segment(g->record_key)}};
}

json certificate_event(db::Store& store, const db::EventRow& e, const Site& site) {
    const auto c = store.certificate_by_id(e.subject_id);
    if (!c) throw db::NotFound("certificate " + std::to_string(e.subject_id) + " of event " + std::to_string(e.seq) + " is not there");
    const auto d = store.determination(c->determination_id);
    return {{"number", c->number},
            {"determination_id", c->determination_id},
            {"serial", d.serial},
            {"lot", d.lot},
            {"part_number", d.part_number},
            {"state", db::to_string(d.state)},
            {"replaces", c->replaces.empty() ? json(nullptr) : json(c->replaces)},
            {"issued_utc", c->issued_utc},
            {"issued_by", c->issued_by},
            {"url", site.base_url + "/api/v1/certificates/" + segment(c->number) + "/document"}};
}

// The run's sweeps as they were at its end (the event's detail: status, reason, finished, points), with who each was.
json run_end_event(db::Store& store, const db::EventRow& e, const Site& site) {
    const auto run = store.run(e.subject_id);
    const auto sweeps = store.sweeps_of_run(e.subject_id);
    const json detail = json::parse(e.detail_json, nullptr, false);
    std::map<std::int64_t, json> then;
    if (detail.is_object() && detail["sweeps"].is_array())
        for (const auto& s : detail["sweeps"]) then[s.value("id", std::int64_t{0})] = s;
    json list = json::array();
    std::string finished;
    std::vector<db::SweepStatus> statuses;
    for (const auto& s : sweeps) {
        const auto it = then.find(s.id);
        if (it == then.end()) continue;  // begun after the run's end (none is)
        const auto& t = it->second;
        const auto status = db::sweep_status(t.value("status", "")).value_or(s.status);
        statuses.push_back(status);
        const std::string fin = t["finished_utc"].is_string() ? t["finished_utc"].get<std::string>() : "";
        finished = std::max(finished, fin);
        list.push_back({{"id", s.id},
                        {"serial", s.serial},
                        {"channel", s.channel},
                        {"orientation_deg", s.orientation_deg},
                        {"status", db::to_string(status)},
                        {"reason", t.value("reason", "")},
                        {"points", t.value("points", 0)}});
    }
    return {{"run_id", run.id},
            {"state", db::to_string(db::run_state_of(statuses))},
            {"lot", run.lot},
            {"part_number", run.part_number},
            {"profile", run.profile},
            {"operator", run.operator_name},
            {"started_utc", run.started_utc},
            {"finished_utc", finished},
            {"sweeps", list},
            {"url", site.base_url + "/api/v1/runs/" + std::to_string(run.id)}};
}

json fault_event(const db::EventRow& e) {
    const json detail = json::parse(e.detail_json, nullptr, false);
    return {{"run_id", e.subject_id > 0 ? json(e.subject_id) : json(nullptr)},
            {"state", detail.is_object() ? detail.value("state", "") : ""},
            {"reason", detail.is_object() ? detail.value("reason", "") : ""}};
}

}  // namespace

std::string compose(db::Store& store, const db::EventRow& e, const Site& site) {
    json data;
    store.snapshot("compose the message of event " + std::to_string(e.seq), [&] {
        switch (e.kind) {
            case db::EventKind::determination: data = determination_json(store, e.subject_id, e, site); break;
            case db::EventKind::signature: data = signature_event(store, e, site); break;
            case db::EventKind::lot_release: data = lot_release_event(store, e, site); break;
            case db::EventKind::certificate: data = certificate_event(store, e, site); break;
            case db::EventKind::run_end: data = run_end_event(store, e, site); break;
            case db::EventKind::fault: data = fault_event(e); break;
        }
    });
    const json message = {{"schema", "tiltbench-event"},
                          {"schema_version", kSchemaVersion},
                          {"event", db::to_string(e.kind)},
                          {"delivery_id", e.delivery_id},
                          {"seq", e.seq},
                          {"station", site.station},
                          {"occurred_utc", e.occurred_utc},
                          {"data", data}};
    return message.dump();
}

}  // namespace tiltbench::publish
