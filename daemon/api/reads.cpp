// The read routes of both services (reads.hpp): the station's handlers and
// the lab's were twins; these are the one copy, reading db::Records.
#include "reads.hpp"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <map>

#include "certificate.hpp"
#include "exports.hpp"
#include "figures.hpp"
#include "mappers.hpp"
#include "signing.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/estimators/result.hpp"

namespace tiltbench::daemon::reads {

using nlohmann::json;
using http::error;
using http::json_reply;

std::optional<double> Service::part_limit(const std::string&, const std::vector<db::LotTrend>& trend) const {
    std::optional<double> limit;
    for (const auto& t : trend)
        if (t.limit_deg) limit = t.limit_deg;  // the latest lot's
    return limit;
}

std::string shown_state(const Service& service, std::int64_t run_id, db::RunState stored, const std::optional<LiveRun>& live) {
    if (live && live->run_id == run_id) return live->state;
    return service.stored_state_word(stored);
}

std::int64_t AnswerCache::version_now() {
    std::int64_t v = -1;
    try {
        v = probe_->data_version();
    } catch (const std::exception&) {
        v = -1;  // unknown: nothing is found, nothing kept
    }
    if (v != version_) {
        recent_.clear();
        index_.clear();
        bytes_ = 0;
        version_ = v;
    }
    return v;
}

std::shared_ptr<const std::string> AnswerCache::find(const std::string& key) {
    std::lock_guard<std::mutex> lock(mu_);
    if (version_now() < 0) return nullptr;
    const auto it = index_.find(key);
    if (it == index_.end()) return nullptr;
    recent_.splice(recent_.begin(), recent_, it->second);  // now the most recent
    ++counts_.found;
    return it->second->text;
}

std::shared_ptr<const std::string> AnswerCache::get(const std::string& key, const std::function<std::string()>& make) {
    // The version first: an answer made after it is as new as it, or newer.
    std::int64_t before = -1;
    {
        std::lock_guard<std::mutex> lock(mu_);
        before = version_now();
        if (const auto it = before < 0 ? index_.end() : index_.find(key); it != index_.end()) {
            recent_.splice(recent_.begin(), recent_, it->second);
            ++counts_.got;
            return it->second->text;
        }
    }
    auto text = std::make_shared<const std::string>(make());
    std::lock_guard<std::mutex> lock(mu_);
    ++counts_.made;
    // Kept only if nothing was committed while it was made: then it is the answer as of `before`, which is now.
    if (before >= 0 && version_now() == before) keep(key, text);
    return text;
}

void AnswerCache::keep(const std::string& key, std::shared_ptr<const std::string> text) {
    const std::size_t size = key.size() + text->size();
    if (size > max_bytes_ || index_.count(key)) return;  // too large; or another thread kept it meanwhile
    while (bytes_ + size > max_bytes_ && !recent_.empty()) forget_oldest();
    recent_.push_front({key, std::move(text)});
    index_.emplace(key, recent_.begin());
    bytes_ += size;
}

void AnswerCache::forget_oldest() {
    const Answer& a = recent_.back();
    bytes_ -= a.key.size() + a.text->size();
    index_.erase(a.key);
    recent_.pop_back();
}

std::size_t AnswerCache::bytes() const {
    std::lock_guard<std::mutex> lock(mu_);
    return bytes_;
}

std::size_t AnswerCache::answers() const {
    std::lock_guard<std::mutex> lock(mu_);
    return index_.size();
}

AnswerCache::Counts AnswerCache::counts() const {
    std::lock_guard<std::mutex> lock(mu_);
    Counts c = counts_;
    c.answers = index_.size();
    c.bytes = bytes_;
    return c;
}

std::optional<http::Response> bad_id(const http::Request& rq, std::int64_t& id, const char* what) {
    const auto v = requests::id_of(rq.captures.at(0));
    if (!v) return error(400, "bad_request", std::string("a ") + what + " id is a whole number");
    id = *v;
    return std::nullopt;
}

namespace {

http::Response text_reply(std::string body, const char* type = "application/json") {
    http::Response res;
    res.content_type = type;
    res.body = std::move(body);
    return res;
}

}  // namespace

// ---- runs ---------------------------------------------------------------------------------------

http::Response runs(Reads& r, const http::Request& rq) {
    const auto f = requests::run_filter(rq.param);
    if (!f.value) return error(400, f.code, f.error);
    const auto rows = r.records.runs(*f.value);
    const auto live = r.service.live_run();  // after the rows: a run started since is not theirs
    json list = json::array();
    for (const auto& row : rows) {
        auto j = mappers::run_summary(row);
        j["state"] = shown_state(r.service, row.id, db::run_state(row.state).value_or(db::RunState::failed), live);
        list.push_back(std::move(j));
    }
    const bool more = static_cast<std::int64_t>(rows.size()) == f.value->limit && !rows.empty();
    return json_reply(200, {{"runs", list}, {"limit", f.value->limit}, {"next_before", more ? json(rows.back().id) : json(nullptr)}});
}

http::Response run(Reads& r, const http::Request& rq) {
    std::int64_t id = 0;
    if (auto bad = bad_id(rq, id, "sweep")) return *bad;
    // The engine's word first, then the records: what it says is done (the
    // estimates of a completed run) is then in them.
    const auto live = r.service.live_run();
    const auto rec = r.records.run_record(id);
    json out = mappers::run_record(rec.run);
    out["id"] = id;
    std::vector<db::SweepRow> rows;
    for (const auto& s : rec.sweeps) rows.push_back(s.sweep);
    out["state"] = shown_state(r.service, id, db::run_state_of(rows), live);
    if (live && live->run_id == id) out["progress"] = live->progress;
    out["sweeps"] = json::array();
    for (const auto& s : rec.sweeps) out["sweeps"].push_back(mappers::sweep(s.sweep, s.estimates, s.verdict));
    out["determinations"] = json::array();
    for (const auto& d : rec.determinations) out["determinations"].push_back(mappers::determination(d));
    return json_reply(200, out);
}

http::Response run_config(Reads& r, const http::Request& rq) {
    std::int64_t id = 0;
    if (auto bad = bad_id(rq, id, "sweep")) return *bad;
    const auto record = r.records.run(id);
    auto res = text_reply(record.config_json);  // as stored: its hash is config_hash
    res.headers.emplace_back("X-Config-Hash", record.config_hash);
    return res;
}

namespace {
exports::Table points_table(Reads& r, std::int64_t id) {
    const auto p = r.records.run_points(id);  // every column's points as of one moment, even while the run goes on
    return exports::points(id, p.run, p.sweeps, p.points);
}
// The CSV as the request's form asks (?metadata=, ?bom=), or its 400.
http::Response csv_reply(const http::Request& rq, const std::function<exports::Table()>& make) {
    exports::Form form;
    if (auto bad = exports::form_of(rq, form)) return *bad;
    return text_reply(exports::csv(make(), form), "text/csv; charset=utf-8");
}
// The sidecar of the CSV at the request's path less "-metadata.json".
http::Response csv_metadata_reply(const http::Request& rq, const exports::Table& t) {
    const std::string csv_path = rq.path.substr(0, rq.path.size() - std::string("-metadata.json").size());
    return json_reply(200, exports::metadata(t, csv_path));
}
}  // namespace

http::Response points_csv(Reads& r, const http::Request& rq) {
    std::int64_t id = 0;
    if (auto bad = bad_id(rq, id, "sweep")) return *bad;
    return csv_reply(rq, [&] { return points_table(r, id); });
}

http::Response points_csv_metadata(Reads& r, const http::Request& rq) {
    std::int64_t id = 0;
    if (auto bad = bad_id(rq, id, "sweep")) return *bad;
    return csv_metadata_reply(rq, points_table(r, id));
}

// One of the paper's figures of a run's sweep (?device=SERIAL, default the
// first), drawn from its stored points by the same analysis the engine ran.
namespace {
// The sweep of run `id` a request names (?device=, else the first), or nullptr with the 404 in `missing`.
const db::SweepRow* chosen_sweep(Reads& r, const http::Request& rq, std::int64_t id, std::vector<db::SweepRow>& sweeps,
                                 http::Response& missing) {
    try {
        sweeps = r.records.sweeps_of_run(id);
    } catch (const db::NotFound&) {  // none: the run's own lookup below says whether there is such a run
        sweeps.clear();
    }
    if (sweeps.empty()) {
        r.records.run(id);  // NotFound: no such run
        // Begun, its sweeps not yet (preflight): as a sweep with too few points, its figures come with its points.
        missing = error(409, "conflict", "run " + std::to_string(id) + " has begun no sweep yet: its figures come with its points");
        return nullptr;
    }
    return figures::sweep_of(rq, id, sweeps, missing);
}
// A sweep's points and its run's stored config, as of one moment.
std::pair<std::vector<db::PointRow>, std::string> sweep_points(Reads& r, std::int64_t run_id, std::int64_t sweep_id) {
    std::pair<std::vector<db::PointRow>, std::string> out;
    r.records.snapshot("read the points of sweep " + std::to_string(sweep_id), [&] {
        out.first = r.records.points(sweep_id);
        out.second = r.records.run(run_id).config_json;
    });
    return out;
}
}  // namespace

http::Response sweep_plot(Reads& r, const http::Request& rq) {
    std::int64_t id = 0;
    if (auto bad = bad_id(rq, id, "sweep")) return *bad;
    const std::string& file = rq.captures.at(1);
    if (auto bad = figures::unknown_sweep_figure(file)) return *bad;
    std::vector<db::SweepRow> sweeps;
    http::Response missing;
    const db::SweepRow* chosen = chosen_sweep(r, rq, id, sweeps, missing);
    if (!chosen) return missing;
    // ?from_deg=&to_deg=: the x axis spans at least these (a live run's whole profile).
    std::optional<std::pair<double, double>> range;
    if (rq.param("from_deg") || rq.param("to_deg")) {
        const auto from = requests::number_of(rq.param("from_deg").value_or("")), to = requests::number_of(rq.param("to_deg").value_or(""));
        if (!from || !to || !(*from < *to) || std::fabs(*from) > 720 || std::fabs(*to) > 720)
            return error(400, "bad_request", "from_deg and to_deg: two angles in deg, from below to, within +-720");
        range = std::pair{*from, *to};
    }
    // The analysis is most of the cost (~25 ms for 2001 points, the figure itself < 1 ms): a
    // station keeps the answer until the next commit (a live run's next point).
    const std::string key = "plot " + file + " " + std::to_string(chosen->id) +
                            (range ? " " + std::to_string(range->first) + " " + std::to_string(range->second) : "");
    const auto text = r.cached(key, [&] {
        const auto [pts, config_json] = sweep_points(r, id, chosen->id);
        return figures::sweep_svg_or_why(file, *chosen, pts, config_json, range);
    });
    return figures::sweep_figure_reply(chosen->id, *text);
}

http::Response sweep_fit(Reads& r, const http::Request& rq) {
    std::int64_t id = 0;
    if (auto bad = bad_id(rq, id, "sweep")) return *bad;
    std::vector<db::SweepRow> sweeps;
    http::Response missing;
    const db::SweepRow* chosen = chosen_sweep(r, rq, id, sweeps, missing);
    if (!chosen) return missing;
    const auto text = r.cached("fit " + std::to_string(chosen->id), [&] {
        const auto [pts, config_json] = sweep_points(r, id, chosen->id);
        return figures::sweep_fit_or_why(*chosen, pts, config_json);
    });
    if (text->rfind('{', 0) != 0)
        return error(409, "conflict", "sweep " + std::to_string(chosen->id) + " has no fit yet: " + *text);
    return kept_reply(text);
}

// ---- devices ------------------------------------------------------------------------------------

namespace {

// Why a determination's certificate is not issued when asked for ('' : it is): it must be neither
// pending nor in review (pass, fail and no verdict are issued) and be the device's latest in its lot.
std::string not_issuable(const db::DeterminationRecord& j) {
    const auto& d = j.determination;
    const std::string id = std::to_string(d.id);
    if (d.state == db::DeterminationState::pending)
        return "determination " + id + " is pending (its plan waits for the rest of its sweeps): no certificate is issued yet";
    if (d.state == db::DeterminationState::review)
        return "determination " + id + " is in review (an engineer answers it first): no certificate is issued yet";
    if (j.superseded_by)
        return "determination " + id + " was superseded by determination " + std::to_string(*j.superseded_by) +
               " before a certificate was issued for it: the device's certificate is the later one's";
    return "";
}

// The certificate of `judged` (a determination record) on the sweep `d`: its signatures checked,
// its certificate as issued (issued now when it may be and the service issues), else why it is a draft.
http::Response judged_certificate(Reads& r, const http::Request& rq, CertificateInput in, db::DeviceSweep d,
                                  std::optional<db::DeterminationRecord> judged, const std::string& serial) {
    if (judged) {
        const auto now = signing::record_sha256(signing::canonical_determination(judged->determination));
        for (const auto& g : judged->signatures) in.signatures.push_back({g, g.record_sha256 == now});
    }
    if (r.service.approval_required(d.run.part_number)) {  // issued once approved (issue 31)
        const auto missing = judged ? signing::approval_missing(*judged)
                                    : "device " + serial + " has no determination to approve";
        if (!missing.empty())
            return error(409, "not_approved", "part " + d.run.part_number + " needs an approval before its certificates are issued: " + missing);
    }
    if (!judged) {
        in.draft_reason = "sweep " + std::to_string(d.sweep.id) +
                          " is judged by no determination (its run has no lot, or its plan is not complete): this is a record of the "
                          "measurement, not a certificate";
    } else if ((in.certificate = judged->certificate)) {
    } else if ((in.draft_reason = not_issuable(*judged)).empty()) {
        in.certificate = r.service.issue_certificate(judged->determination.id, rq, r.user);
        if (!in.certificate)
            in.draft_reason = "its station has not issued it yet (a station issues a determination's certificate when first asked "
                              "for it, and this copy of its records has none)";
    }
    in.run = std::move(d.run);
    in.sweep = std::move(d.sweep);
    in.estimates = mappers::in_paper_order(std::move(d.estimates));
    in.verdict = std::move(d.verdict);
    in.partner = std::move(d.partner);
    in.software_version = r.service.version();
    in.issued_by = r.service.issued_by();
    return certificate_reply(std::move(in), d.points);
}

}  // namespace

// GET /devices/{serial}/certificate[?sweep=ID]: the device's judgement (its
// latest determination, of the sweep asked for when one is) and the sweep it
// judged, else the one asked for, else its latest completed one.
http::Response certificate(Reads& r, const http::Request& rq) {
    const std::string& serial = rq.captures.at(0);
    std::int64_t asked = 0;
    if (auto bad = asked_sweep(rq, asked)) return *bad;
    CertificateInput in;
    db::DeviceSweep d;
    std::optional<db::DeterminationRecord> judged;
    r.records.snapshot("read the certificate of " + serial, [&] {
        for (auto& x : r.records.device_determinations(serial))  // NotFound: no device
            if (!asked || std::find(x.sweep_ids.begin(), x.sweep_ids.end(), asked) != x.sweep_ids.end()) {
                in.determination = std::move(x);
                break;
            }
        if (in.determination) judged = r.records.determination_record(in.determination->id);
        d = r.records.device_sweep(serial, asked ? asked : in.determination ? in.determination->sweep_id : 0);
    });
    return judged_certificate(r, rq, std::move(in), std::move(d), std::move(judged), serial);
}

namespace {

// The certificate numbered as the path says, or the 404 that says none is.
std::optional<db::CertificateRow> numbered(Reads& r, const http::Request& rq, http::Response& missing) {
    const std::string& number = rq.captures.at(0);
    auto c = r.records.certificate(number);
    if (!c) missing = error(404, "not_found", "no certificate " + number + " is issued");
    return c;
}

}  // namespace

// GET /certificates/{number}: the issued certificate as a record.
http::Response certificate_record(Reads& r, const http::Request& rq) {
    http::Response missing;
    const auto c = numbered(r, rq, missing);
    if (!c) return missing;
    const auto judged = r.records.determination_record(c->determination_id);
    const auto& d = judged.determination;
    auto j = mappers::certificate(*c);
    j["serial"] = d.serial;
    j["lot"] = d.lot;
    j["part_number"] = d.part_number;
    j["state"] = db::to_string(d.state);
    j["document"] = "/api/v1/certificates/" + c->number + "/document";
    return json_reply(200, j);
}

// GET /certificates/{number}/document: the issued certificate as HTML, as its device's route shows it.
http::Response certificate_document(Reads& r, const http::Request& rq) {
    http::Response missing;
    CertificateInput in;
    db::DeviceSweep d;
    std::optional<db::DeterminationRecord> judged;
    r.records.snapshot("read certificate " + rq.captures.at(0), [&] {
        const auto c = numbered(r, rq, missing);
        if (!c) return;
        judged = r.records.determination_record(c->determination_id);
        in.determination = judged->determination;
        d = r.records.device_sweep(judged->determination.serial, judged->determination.sweep_id);
    });
    if (!judged) return missing;
    const std::string serial = judged->determination.serial;
    return judged_certificate(r, rq, std::move(in), std::move(d), std::move(judged), serial);
}

http::Response devices(Reads& r, const http::Request& rq) {
    const auto q = requests::device_query(rq.param);
    if (!q.value) return error(400, q.code, q.error);
    const auto rows = r.records.devices(q.value->prefix, q.value->after, q.value->limit);
    json list = json::array();
    for (const auto& d : rows) list.push_back(mappers::device_summary(d));
    const bool more = static_cast<std::int64_t>(rows.size()) == q.value->limit && !rows.empty();
    return json_reply(200, {{"devices", list}, {"prefix", q.value->prefix}, {"limit", q.value->limit},
                            {"next_after", more ? json(rows.back().serial) : json(nullptr)}});
}

std::optional<std::string> device_history_key(const http::Request& rq) {
    const auto page = requests::page(rq.param);
    if (!page.value) return std::nullopt;
    return "history " + std::to_string(page.value->limit) + " " + std::to_string(page.value->offset) + " " + rq.captures.at(0);
}

http::Response kept_reply(std::shared_ptr<const std::string> text) {
    http::Response res;
    res.shared_body = std::move(text);
    return res;
}

http::Response device_history(Reads& r, const http::Request& rq) {
    const auto page = requests::page(rq.param);
    if (!page.value) return error(400, page.code, page.error);
    const std::string& serial = rq.captures.at(0);
    return kept_reply(r.cached(*device_history_key(rq),
                               [&] { return mappers::device_history(serial, *page.value, r.records.device_history(serial, *page.value)); }));
}

namespace {
exports::Table history_table(Reads& r, const std::string& serial) {
    return exports::device_history(serial, r.records.device_history(serial, {requests::kMaxPageOffset, 0}));
}
}  // namespace

http::Response device_history_csv(Reads& r, const http::Request& rq) {
    return csv_reply(rq, [&] { return history_table(r, rq.captures.at(0)); });
}

http::Response device_history_csv_metadata(Reads& r, const http::Request& rq) {
    return csv_metadata_reply(rq, history_table(r, rq.captures.at(0)));
}

http::Response device_history_plot(Reads& r, const http::Request& rq) {
    const std::string& serial = rq.captures.at(0);
    return figures::device_history(rq, serial, r.records.device_history(serial, {requests::kMaxPageOffset, 0}));
}

http::Response device_determinations(Reads& r, const http::Request& rq) {
    const auto page = requests::page(rq.param);
    if (!page.value) return error(400, page.code, page.error);
    json list = json::array();
    for (const auto& d : r.records.device_determinations(rq.captures.at(0), page.value->limit)) list.push_back(mappers::determination(d));
    return json_reply(200, {{"serial", rq.captures.at(0)}, {"determinations", list}});
}

// GET /determinations: the engineer's queue. ?state=review,no_verdict,... (default review and no_verdict),
// ?unsigned=1 only those nobody signed, ?limit (default 100).
http::Response determinations(Reads& r, const http::Request& rq) {
    const auto page = requests::page(rq.param);
    if (!page.value) return error(400, page.code, page.error);
    std::vector<db::DeterminationState> states;
    const std::string asked = rq.param("state").value_or("review,no_verdict");
    for (std::size_t at = 0; at <= asked.size();) {
        const auto comma = std::min(asked.find(',', at), asked.size());
        const auto word = asked.substr(at, comma - at);
        const auto st = db::determination_state(word);
        if (!st) return error(400, "bad_request", "state: '" + word + "' is not one of pass, fail, no_verdict, pending, review");
        states.push_back(*st);
        at = comma + 1;
    }
    const auto u = rq.param("unsigned").value_or("0");
    if (u != "0" && u != "1") return error(400, "bad_request", "unsigned: '" + u + "' is not 0 or 1");
    json list = json::array();
    for (const auto& d : r.records.open_determinations(states, u == "1", rq.param("limit") ? page.value->limit : 100))
        list.push_back(mappers::determination(d));
    return json_reply(200, {{"determinations", list}});
}

http::Response determination(Reads& r, const http::Request& rq) {
    std::int64_t id = 0;
    if (auto bad = bad_id(rq, id, "determination")) return *bad;
    const auto d = r.records.determination_record(id);
    auto out = mappers::determination(d.determination);
    out["superseded_by"] = d.superseded_by ? json(*d.superseded_by) : json(nullptr);
    out["record_sha256"] = signing::record_sha256(signing::canonical_determination(d.determination));
    out["signatures"] = signing::signatures_json(d.signatures, out["record_sha256"].get<std::string>());
    out["certificate"] = d.certificate ? mappers::certificate(*d.certificate) : json(nullptr);
    return json_reply(200, out);
}

http::Response device_vector(Reads& r, const http::Request& rq) {
    const std::string& serial = rq.captures.at(0);
    return json_reply(200, mappers::device_vector(serial, r.records.device_reversals(serial)));
}

// ---- lots and parts -----------------------------------------------------------------------------

http::Response lots(Reads& r, const http::Request& rq) {
    const auto f = requests::lot_filter(rq.param);
    if (!f.value) return error(400, f.code, f.error);
    json list = json::array();
    for (const auto& l : r.records.lots(*f.value)) list.push_back(mappers::lot_summary(l));
    return json_reply(200, {{"lots", list}, {"limit", f.value->page.limit}, {"offset", f.value->page.offset}});
}

namespace {

// A lot's release: its signatures, each valid while the lot's members hash as they did when signed.
json lot_release(Reads& r, const std::string& lot) {
    std::vector<db::SignatureRow> sigs;
    std::vector<db::LotDeviceRow> members;
    r.records.snapshot("read the release of lot '" + lot + "'", [&] {
        sigs = r.records.lot_signatures(lot);
        if (!sigs.empty()) members = r.records.lot_devices(lot);
    });
    const auto now = sigs.empty() ? std::string() : signing::record_sha256(signing::canonical_lot(lot, std::move(members)));
    return {{"record_sha256", sigs.empty() ? json(nullptr) : json(now)}, {"signatures", signing::signatures_json(sigs, now)}};
}

}  // namespace

http::Response lot(Reads& r, const http::Request& rq) {
    const auto q = requests::lot_query(rq.param);
    if (!q.value) return error(400, q.code, q.error);
    auto out = mappers::lot_statistics(r.records.lot_statistics(rq.captures.at(0), q.value->estimators, q.value->range, q.value->outlier_z));
    out["since_utc"] = q.value->range.from_utc;
    out["until_utc"] = q.value->range.to_utc;
    out["release"] = lot_release(r, rq.captures.at(0));
    return json_reply(200, out);
}

namespace {

// What an export shows of each member's determination besides it: its
// signatures (each as a JSON signature with "valid") and its certificate.
struct MemberSigning {
    json signatures = json::array();
    json certificate = nullptr;
};

// One determination record a member (an export, not a hot path; issue 34 may make it one read).
std::map<std::int64_t, MemberSigning> members_signing(Reads& r, const std::vector<db::LotDeviceRow>& rows) {
    std::map<std::int64_t, MemberSigning> out;
    for (const auto& row : rows) {
        if (!row.determination) continue;
        const auto rec = r.records.determination_record(row.determination->id);
        auto& m = out[row.determination->id];
        m.signatures = signing::signatures_json(rec.signatures, signing::record_sha256(signing::canonical_determination(rec.determination)));
        if (rec.certificate) m.certificate = rec.certificate->number;
    }
    return out;
}

// A signature list as one CSV cell: "approved by Emil Example 2026-...Z; reviewed by ... (VOID: changed since)".
std::string signatures_cell(const json& signatures) {
    std::string out;
    for (const auto& g : signatures)
        out += (out.empty() ? "" : "; ") + g.value("meaning", "") + " by " + g.value("printed_name", "") + " " + g.value("signed_utc", "") +
               (g.value("valid", false) ? "" : " (VOID: changed since)");
    return out;
}

// A lot's CSV table: its rows, each row's signatures and certificate, the release and the outliers.
exports::Table lot_table(const std::string& name, const std::vector<db::LotDeviceRow>& rows,
                         const std::map<std::int64_t, MemberSigning>& signing, const json& release,
                         const std::vector<std::string>& outliers) {
    std::vector<std::pair<std::string, std::string>> extra;  // per row: signatures, certificate
    for (const auto& row : rows) {
        const auto it = row.determination ? signing.find(row.determination->id) : signing.end();
        if (it == signing.end()) extra.emplace_back("", "");
        else extra.emplace_back(signatures_cell(it->second.signatures), it->second.certificate.is_string() ? it->second.certificate.get<std::string>() : "");
    }
    return exports::lot_devices(name, rows, extra, signatures_cell(release["signatures"]), outliers);
}

enum class LotForm { json, csv, csv_metadata };

http::Response lot_export(Reads& r, const http::Request& rq, LotForm as) {
    const std::string& name = rq.captures.at(0);
    std::string estimator;
    if (const auto e = rq.param("estimator")) {
        const auto q = requests::lot_query(rq.param);
        if (!q.value) return error(400, q.code, q.error);
        estimator = *e;
    }
    exports::Form form;
    if (as == LotForm::csv)
        if (auto bad = exports::form_of(rq, form)) return *bad;
    std::vector<db::LotDeviceRow> rows;
    std::map<std::int64_t, MemberSigning> signing;
    std::vector<std::string> outliers;
    r.records.snapshot("export lot '" + name + "'", [&] {
        rows = r.records.lot_devices(name, estimator);
        signing = members_signing(r, rows);
        if (as == LotForm::json || rows.empty()) return;
        for (const auto& e : r.records.lot_statistics(name, {rows.front().estimator}, {}).estimators)
            for (const auto& o : e.outliers) outliers.push_back(o.serial);
    });
    const auto release = lot_release(r, name);
    if (as == LotForm::csv) return text_reply(exports::csv(lot_table(name, rows, signing, release, outliers), form), "text/csv; charset=utf-8");
    if (as == LotForm::csv_metadata) return csv_metadata_reply(rq, lot_table(name, rows, signing, release, outliers));
    json list = json::array();
    for (const auto& row : rows) {
        auto j = mappers::lot_device(row);
        const auto it = row.determination ? signing.find(row.determination->id) : signing.end();
        j["signatures"] = it == signing.end() ? json::array() : it->second.signatures;
        j["certificate"] = it == signing.end() ? json(nullptr) : it->second.certificate;
        list.push_back(std::move(j));
    }
    return json_reply(200, {{"lot", name}, {"devices", list}, {"release", release}});
}

}  // namespace

http::Response lot_devices_csv(Reads& r, const http::Request& rq) { return lot_export(r, rq, LotForm::csv); }
http::Response lot_devices_csv_metadata(Reads& r, const http::Request& rq) { return lot_export(r, rq, LotForm::csv_metadata); }
http::Response lot_devices_json(Reads& r, const http::Request& rq) { return lot_export(r, rq, LotForm::json); }

http::Response lot_histogram(Reads& r, const http::Request& rq) {
    const std::string& name = rq.captures.at(0);
    std::string estimator;
    if (auto bad = figures::estimator_of(rq, estimator, "")) return *bad;
    db::LotStatistics stats;
    std::vector<db::LotDeviceRow> rows;
    r.records.snapshot("read lot " + name, [&] {
        stats = r.records.lot_statistics(name, {std::begin(est::kResultNames), std::end(est::kResultNames)});
        if (estimator.empty()) estimator = stats.judging_estimator.empty() ? est::kSineFit : stats.judging_estimator;
        rows = r.records.lot_devices(name, estimator);
    });
    return figures::lot_histogram(name, estimator, stats, rows);
}

http::Response part_lots(Reads& r, const http::Request& rq) {
    const auto f = requests::lot_filter(rq.param);  // since/until
    if (!f.value) return error(400, f.code, f.error);
    const std::string& part = rq.captures.at(0);
    const auto trend = r.records.part_trend(part, f.value->range);
    json list = json::array();
    for (const auto& t : trend) list.push_back(mappers::lot_trend(t));
    const auto limit = r.service.part_limit(part, trend);
    return json_reply(200, {{"part_number", part}, {"limit_deg", limit ? json(*limit) : json(nullptr)}, {"lots", list},
                            {"charts", figures::trend_charts_json(figures::trend_charts(trend))}});
}

http::Response part_trend_plot(Reads& r, const http::Request& rq) {
    const auto f = requests::lot_filter(rq.param);  // since/until
    if (!f.value) return error(400, f.code, f.error);
    const std::string& part = rq.captures.at(0);
    const auto trend = r.records.part_trend(part, f.value->range);
    return figures::part_trend(rq, part, trend, r.service.part_limit(part, trend));
}

// ---- the audit log --------------------------------------------------------------------------------

http::Response audit(Reads& r, const http::Request& rq) {
    const auto f = requests::audit_filter(rq.param);
    if (!f.value) return error(400, f.code, f.error);
    const auto rows = r.records.audit(*f.value);
    json list = json::array();
    for (const auto& a : rows) list.push_back(mappers::audit_entry(a));
    const bool more = static_cast<std::int64_t>(rows.size()) == f.value->limit && !rows.empty();
    return json_reply(200, {{"entries", list}, {"limit", f.value->limit}, {"next_before", more ? json(rows.back().id) : json(nullptr)}});
}

}  // namespace tiltbench::daemon::reads
