// The station's REST service: the one route table (routes.hpp) drives
// dispatch, access, 405, metrics and /openapi.json; the read routes are the
// shared handlers (reads.hpp) over this station's store, the rest the
// station's own member functions, which see http::Request / http::Response
// only, never the server (server.hpp).
#include "tiltbench/daemon/api.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "answers.hpp"
#include "prompt_slot.hpp"
#include "audit_log.hpp"
#include "chain_watch.hpp"
#include "config_changes.hpp"
#include "events.hpp"
#include "http.hpp"
#include "mappers.hpp"
#include "metrics.hpp"
#include "people.hpp"
#include "signing.hpp"
#include "pool.hpp"
#include "reads.hpp"
#include "routes.hpp"
#include "server.hpp"
#include "web_page.hpp"
#include "tiltbench/central/replicator.hpp"
#include "tiltbench/daemon/publishing.hpp"
#include "tiltbench/config/config.hpp"
#include "json_writer.hpp"
#include "tiltbench/daemon/analysis.hpp"  // json_text
#include "tiltbench/daemon/build_info.hpp"
#include "tiltbench/daemon/campaign.hpp"
#include "tiltbench/daemon/determination.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/db/text.hpp"
#include "tiltbench/drivers/prompt.hpp"
#include "tiltbench/estimators/result.hpp"

namespace tiltbench::daemon {

using nlohmann::json;
using http::Privilege;
using http::error;
using http::json_reply;


namespace {

constexpr int kWorkers = 2;  // the server's pool, and as many read connections

// Read-only connections to the database, one per worker: reads run side by
// side (WAL), never behind one another nor behind the engine's writes. The
// answers they write are kept in one cache until anything is committed
// (reads::AnswerCache, on a read-only connection of its own).
struct Reader {
    std::unique_ptr<db::Store> store;
};
using Readers = Pool<Reader>;

db::OpenOptions read_only_checked() {
    db::OpenOptions o;
    o.read_only = true;
    o.check = false;      // the service checked the file when it opened it
    o.one_thread = true;  // a lease is one thread's at a time; the cache's own under its lock
    return o;
}

// The answer cache's connection: the event loops read its data_version, so
// it never waits on a lock (busy: the answer is not found, a worker makes it).
db::OpenOptions cache_probe_options() {
    auto o = read_only_checked();
    o.busy_timeout_ms = 0;
    return o;
}

std::vector<Reader> open_readers(const std::string& path, int n) {
    std::vector<Reader> out;
    for (int i = 0; i < n; ++i) out.push_back({std::make_unique<db::Store>(db::Store::open(path, read_only_checked()))});
    return out;
}

http::Limits server_limits(const config::Api& a) {
    http::Limits l;
    l.worker_threads = kWorkers;
    l.max_body_bytes = a.max_body_bytes;
    l.header_timeout_s = a.header_timeout_s;
    l.idle_timeout_s = a.idle_timeout_s;
    l.max_connections = a.max_connections;
    l.max_per_address = a.max_connections_per_address;
    l.allowed_hosts = a.allowed_hosts;
    return l;
}

}  // namespace

// A connection to the file the service has already checked.
db::OpenOptions checked_already() {
    db::OpenOptions o;
    o.check = false;
    return o;
}

struct Api::Impl final : drv::PromptListener, reads::Service {
    const config::Station& station;
    Engine& engine;
    Bench& bench;
    std::string db_path, token, version_;

    std::atomic<central::Replicator*> replicator{nullptr};  // to the lab database, if any (set before the engine runs)
    std::atomic<Publishing*> publishing{nullptr};       // to the factory, if any (told of progress from the engine's thread)
    Readers readers;
    db::Store cache_probe;      // the answer cache's own connection (its data_version)
    reads::AnswerCache answers;  // every reader's, and the event loops' (kept answers given without a worker)
    Events events;  // GET /events (before the campaigns: their prompts come here)
    // The audit log (its own connection): every state-changing request is
    // recorded after its answer is made, by the worker that made it.
    mutable AuditLog audit_log;  // thread-safe (its own lock); issuing a certificate on a read writes through it
    // Users, their tokens and sessions (their own connection): who is asking.
    People people;
    // The records' hash chain, walked at start and daily (/health).
    ChainWatch chain_watch;
    // Campaigns: their runner's own connection; remount prompts come here (this is its listener).
    db::Store campaign_store;
    Campaigns campaigns;

    PromptSlot prompt;  // the operator prompt waiting and the inclinometer's latest reading at it

    using Route = routes::Route;

    // What handlers use is above the server: one still running at a stop finds it until the server joins it.
    std::optional<Api::ConfigChanges> changes;  // none: the embedded default, nothing to change
    core::Mutex changes_mu;                     // one change at a time: each reads, adds to and writes the file
    RequestCounts http_requests;
    const std::chrono::steady_clock::time_point started = std::chrono::steady_clock::now();
    http::Server server;  // last: stopped and gone before the rest

    Impl(const config::Station& s, Engine& e, Bench& b, std::string path, std::string tok, std::string ver)
        : station(s),
          engine(e),
          bench(b),
          db_path(std::move(path)),
          token(std::move(tok)),
          version_(std::move(ver)),
          readers(open_readers(db_path, kWorkers)),
          cache_probe(db::Store::open(db_path, cache_probe_options())),
          answers(cache_probe),
          events(s.api.max_event_clients),
          audit_log(db::Store::open(db_path, checked_already())),
          people(db::Store::open(db_path, checked_already()), token),
          chain_watch(db_path),
          campaign_store(db::Store::open(db_path, checked_already())),
          campaigns(engine, campaign_store, this),
          server(server_limits(s.api), [this](http::Request& rq) { return admit(rq); }) {
    }

    void emit(const std::string& type, const json& data) { events.emit(type, data); }

    // The campaign runner first, while everything it reaches (the event
    // backlog its prompts go to, the server's clients) is still alive.
    ~Impl() override { campaigns.stop(); }

    // The route for a request's head, or the answer that refuses it before its body is read.
    http::Admission admit(http::Request& rq);

    // A read's answer the cache keeps (its route's key), given on the event
    // loop and counted as its handler's would be; none: a worker makes it.
    std::optional<http::Response> kept_answer(const Route& r, const http::Request& rq) {
        if (!r.key) return std::nullopt;
        const auto key = r.key(rq);
        const auto text = key ? answers.find(*key) : nullptr;
        if (!text) return std::nullopt;
        auto res = reads::kept_reply(text);
        count_request(std::string(r.method) + " " + r.path, res.status);
        return res;
    }

    void prompt_opened(const drv::Prompt& p) override {
        prompt.open(p);
        emit("prompt", mappers::prompt(p, std::nullopt));
    }
    void prompt_reading(std::uint64_t id, double angle_deg, bool within) override {
        prompt.reading(angle_deg);
        emit("prompt_reading", {{"id", id}, {"angle_deg", angle_deg}, {"within_tolerance", within}});
    }
    void prompt_closed(std::uint64_t id, const std::string& outcome) override {
        prompt.close(id);
        emit("prompt_closed", {{"id", id}, {"outcome", outcome}});
    }

    // Who asks (`who`), and the 401 or 403 the request gets, or nothing when
    // it may pass. An open route does not look at credentials at all.
    std::optional<http::Response> refused(const http::Request& rq, const Route& r, Principal& who) {
        if (r.privilege == Privilege::open) return std::nullopt;
        auto identified = people.identify(rq.header("Authorization").value_or(""));
        if (auto* no = std::get_if<http::Response>(&identified)) return std::move(*no);
        who = std::get<Principal>(identified);
        if (who.via == Principal::Via::none) {
            if (r.privilege == Privilege::read && station.api.open_reads) return std::nullopt;
            return error(401, "unauthorized",
                         "this request needs Authorization: Bearer <token>: a user's token, a session's (POST /api/v1/sessions), "
                         "or the service's token file");
        }
        const bool names_user = r.privilege == Privilege::own && !rq.captures.empty();
        return forbidden(who, r.privilege, std::string(r.method) + " " + r.path, names_user ? rq.captures.front() : "");
    }

    // ---- the handlers, one a route ----------------------------------------------------

    // Asked every few seconds by every monitor and page: written straight
    // (keys in nlohmann's sorted order, as before), the chain's part the
    // text its watch keeps from its last walk.
    http::Response health(const http::Request&) {
        JsonWriter w(512);
        w.begin_object().key("chain").raw(chain_watch.status_text());
        w.field("last_event_id", static_cast<std::int64_t>(events.last_id()));
        w.key("publish").raw(publishing ? json_text(publishing.load()->status_json()) : "null");
        w.key("replication").raw(replicator.load() ? json_text(replication_json()) : "null");
        w.field("state", to_string(engine.state())).field("status", "ok").field("version", version_).end_object();
        http::Response r;
        r.body = w.take();
        return r;
    }
    json replication_json() const {
        const auto* r = replicator.load();
        return r ? mappers::replication(r->status()) : json(nullptr);
    }

    http::Response station_info(const http::Request&) {
        json drivers = json::array();
        const std::pair<const char*, drv::Device*> devs[] = {{"fixture", bench.fixture.get()},
                                                             {"inclinometer", bench.inclinometer.get()},
                                                             {"accelerometer", bench.accelerometer.get()},
                                                             {"environment", bench.environment.get()}};
        for (const auto& [role, d] : devs) {
            if (!d) continue;  // no room sensor configured
            const auto info = d->describe();
            json checks = json::array();
            for (const auto& c : d->check_results())
                checks.push_back({{"name", c.name}, {"ok", c.ok}, {"configured", c.configured}, {"detail", c.detail}});
            drivers.push_back({{"role", role}, {"type", info.type}, {"make", info.make}, {"model", info.model},
                               {"address", info.address}, {"connected", d->is_open()}, {"checks", checks}});
        }
        const auto p = engine.progress();
        json out = {{"name", station.name}, {"fixture", station.fixture_name}, {"drivers", drivers},
                    {"duts", station.duts.size()}, {"state", to_string(p.state)}, {"last_error", p.reason},
                    {"progress", mappers::progress(p)}};
        // What a sweep here runs against, as the effective config has it.
        const auto& eff = station.effective;
        out["dut_slots"] = eff.value("duts", json::array());
        out["profiles"] = eff.value("profiles", json::array());
        out["default_profile"] = station.default_profile;
        out["parts"] = eff.value("limits", json::array());  // part number, spec limit, judging estimator
        // A simulated bench: the DUTs' true parameters, the truth its results are checked against.
        if (station.accelerometer.is_object() && station.accelerometer.value("type", "") == "sim")
            out["simulated_duts"] = station.accelerometer.value("duts", json::array());
        out["fixture_offset"] = fixture_json(false);
        out["replication"] = replication_json();
        out["publish"] = publishing ? publishing.load()->status_json() : json::array();
        // The measured pace (what `tiltbench plan --station` plans with).
        out["timing"] = nullptr;
        if (const auto t = readers.lease()->store->latest_timing())
            out["timing"] = {{"run_id", t->run_id}, {"sweep_id", t->sweep_id}, {"points", t->points},
                             {"seconds_per_point", t->seconds_per_point}, {"samples_per_point", t->samples_per_point}};
        return json_reply(200, out);
    }

    // The fixture's zero offset as reversal pairs measured it: the current one
    // (the latest from a pair not found inconsistent), whether later sweeps
    // apply it, and every one measured (the inconsistent ones flagged).
    json fixture_json(bool with_history) {
        auto lease = readers.lease();
        auto& db = *lease->store;
        json out = {{"name", station.fixture_name},
                    {"apply", station.fixture_offset.apply},
                    {"max_age_days", station.fixture_offset.max_age_days},
                    {"bound_deg", station.fixture_offset.bound_deg},
                    {"current", nullptr},
                    {"unmeasured", true}};
        const auto id = db.find_fixture(station.name, station.fixture_name);
        if (id)
            if (const auto cur = db.current_fixture_offset(*id)) {
                out["current"] = mappers::fixture_offset(*cur);
                out["current"]["stale"] = cur->age_days > station.fixture_offset.max_age_days;
                out["unmeasured"] = cur->age_days > station.fixture_offset.max_age_days || !station.fixture_offset.apply;
            }
        if (with_history) {
            json h = json::array();
            if (id)
                for (const auto& o : db.fixture_offsets(*id)) h.push_back(mappers::fixture_offset(o));
            out["history"] = std::move(h);
        }
        return out;
    }

    http::Response fixture(const http::Request&) { return json_reply(200, fixture_json(true)); }

    // The user a run records: who started it, and its operator unless the request names one.
    static void started_by(SweepRequest& rq, const Principal& who) {
        rq.started_by = who.name;
        const bool person = who.via != Principal::Via::none && who.via != Principal::Via::token_file;
        if (rq.operator_name.empty() && person) rq.operator_name = who.name;
    }

    http::Response start_sweep(const http::Request& rq, const Principal& who) {
        auto parsed = requests::sweep_request(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        started_by(*parsed.value, who);
        if (const auto c = campaigns.active())
            return error(409, "busy", "campaign " + std::to_string(*c) + " is in progress and starts its own runs (POST /api/v1/campaigns/" +
                                          std::to_string(*c) + "/abort ends it)");
        const auto id = engine.start(*parsed.value);
        auto res = json_reply(202, {{"id", id}, {"state", to_string(engine.progress().state)}});
        res.headers.emplace_back("Location", "/api/v1/sweeps/" + std::to_string(id));
        return res;
    }

    // POST /determinations/{id}/review {"decision": "accept" | "reject", "note"}: an engineer's answer to a
    // determination in review, a new determination that supersedes it (audited as every write is).
    http::Response review_determination(const http::Request& rq, const Principal& who) {
        std::int64_t id = 0;
        if (auto bad = reads::bad_id(rq, id, "determination")) return *bad;
        const auto parsed = requests::review_request(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        // The audit log's connection writes it (the engine's is the engine's own).
        return audit_log.with_store([&](db::Store& store) { return review(store, id, *parsed.value, who.name); });
    }

    // POST /determinations/{id}/signatures, /lots/{lot}/signatures: written on the audit log's connection.
    http::Response sign(routes::Own o, const http::Request& rq, const Principal& who) {
        const auto parsed = requests::signing_request(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        if (o == routes::Own::sign_lot)
            return audit_log.with_store([&](db::Store& s) { return signing::sign_lot(s, people, who, rq.captures.at(0), *parsed.value); });
        std::int64_t id = 0;
        if (auto bad = reads::bad_id(rq, id, "determination")) return *bad;
        return audit_log.with_store([&](db::Store& s) { return signing::sign_determination(s, people, who, id, *parsed.value); });
    }

    http::Response review(db::Store& store, std::int64_t id, const requests::Review& asked, const std::string& reviewer) {
        const auto d = store.determination(id);  // NotFound: 404
        if (d.state != db::DeterminationState::review)
            return error(409, "conflict", "determination " + std::to_string(id) + " is " + db::to_string(d.state) +
                                              ", not in review: only a determination in review takes an answer");
        if (const auto by = store.superseded_by(id))
            return error(409, "conflict", "determination " + std::to_string(id) + " is superseded by " + std::to_string(*by) +
                                              ": answer the latest");
        const auto answer = determination::reviewed(d, asked.accept, asked.note, reviewer);
        const auto made = store.add_determination(answer);
        auto res = json_reply(201, mappers::determination(store.determination(made)));
        res.headers.emplace_back("Location", "/api/v1/determinations/" + std::to_string(made));
        return res;
    }


    http::Response control(const http::Request& rq, const std::string& action) {
        std::int64_t id = 0;
        if (auto bad = reads::bad_id(rq, id, "sweep")) return *bad;
        const auto p = engine.progress();
        const bool live = p.run_id == id && !ended(p.state);
        if (action == "resume" && live) {
            engine.resume();
        } else if (action == "resume" || action == "analyse") {
            if (live) return error(409, "conflict", "run " + std::to_string(id) + " is " + to_string(p.state));
            if (action == "resume") engine.resume_interrupted(id);
            else engine.analyse_run(id);
        } else if (!live) {
            return error(409, "conflict", "run " + std::to_string(id) + " is not in progress");
        } else if (action == "pause") {
            engine.pause();
        } else {
            engine.abort();
        }
        return json_reply(200, {{"id", id}, {"was", to_string(p.state)}, {"state", to_string(engine.progress().state)}});
    }

    http::Response current_prompt(const http::Request&) {
        if (const auto p = campaigns.prompt()) return json_reply(200, mappers::prompt(*p, std::nullopt));
        const auto waiting = prompt.waiting();
        if (!waiting) return error(404, "no_prompt", "no prompt is waiting");
        return json_reply(200, mappers::prompt(waiting->first, waiting->second));
    }

    http::Response answer_prompt(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = reads::bad_id(rq, id, "prompt")) return *bad;
        const auto parsed = requests::prompt_action(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        const std::string& action = *parsed.value;
        const auto uid = static_cast<std::uint64_t>(id);
        const auto not_waiting = error(404, "not_found", "prompt " + std::to_string(id) + " is not the one waiting");
        if (campaigns.holds_prompt(uid)) {  // a campaign's, between runs (answered twice: not waiting)
            if (!campaigns.answer(uid, action == "done")) return not_waiting;
            return json_reply(200, {{"id", id}, {"action", action}, {"kind", "remount"}});
        }
        auto* fixture = dynamic_cast<drv::PromptFixture*>(bench.fixture.get());
        if (!fixture) return error(409, "conflict", "this station's fixture is not operated by prompts");
        const auto open = fixture->current();
        if (!open || open->id != uid) return not_waiting;
        if (action == "abort") {
            // The operator gave up at the prompt: the run stops (every point kept), not a fault to retry.
            try {
                engine.abort("aborted by the operator at prompt " + std::to_string(id) + " (" + open->text + ")");
            } catch (const EngineError&) {
            }
            fixture->abort(uid);
        } else if (!fixture->confirm(uid)) {
            return not_waiting;
        }
        return json_reply(200, {{"id", id}, {"action", action}, {"kind", "tilt"}});
    }

    // A campaign as mappers::campaign shows it, its runs' states as this service words them.
    json campaign_json(const CampaignStatus& st) {
        const auto live = live_run();
        auto lease = readers.lease();
        return mappers::campaign(st, *lease->store, [&](std::int64_t run, db::RunState stored) {
            return reads::shown_state(*this, run, stored, live);
        });
    }

    http::Response start_campaign(const http::Request& rq, const Principal& who) {
        auto parsed = requests::campaign_request(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        started_by(parsed.value->sweep, who);
        const auto id = campaigns.start(*parsed.value);
        auto res = json_reply(202, campaign_json(campaigns.status(id)));
        res.headers.emplace_back("Location", "/api/v1/campaigns/" + std::to_string(id));
        return res;
    }

    http::Response campaign(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = reads::bad_id(rq, id, "campaign")) return *bad;
        return json_reply(200, campaign_json(campaigns.status(id)));
    }

    http::Response campaign_list(const http::Request& rq) {
        const auto page = requests::page(rq.param);
        if (!page.value) return error(400, page.code, page.error);
        std::vector<db::CampaignRow> rows;
        {
            rows = readers.lease()->store->campaigns(page.value->limit);
        }
        json list = json::array();
        for (const auto& r : rows) {
            auto j = campaign_json(campaigns.status(r.id));
            j.erase("results");
            list.push_back(std::move(j));
        }
        return json_reply(200, {{"campaigns", list}});
    }

    http::Response resume_campaign(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = reads::bad_id(rq, id, "campaign")) return *bad;
        campaigns.resume(id);
        return json_reply(202, campaign_json(campaigns.status(id)));
    }

    http::Response abort_campaign(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = reads::bad_id(rq, id, "campaign")) return *bad;
        campaigns.abort(id, "campaign aborted by the operator");
        campaigns.wait_idle(30.0);  // the run in progress stops at once: its point is dropped, every committed one kept
        return json_reply(200, campaign_json(campaigns.status(id)));
    }

    // What a state-changing request asked and what came of it, in the audit log.
    void record(const Route& route, const http::Request& rq, const http::Response& res, const Principal& who) {
        db::AuditEntry a;
        a.client = rq.client;
        a.user = who.name;
        a.action = rq.method + " " + rq.path;
        a.status = res.status;
        a.outcome = res.status < 300 ? "ok" : res.status < 500 ? "refused" : "failed";
        const auto body = json::parse(res.body, nullptr, false);
        auto asked = json::parse(rq.body, nullptr, false);
        if (asked.is_object())  // a secret is never written down: that one was given, not what it was
            for (const char* secret : {"password", "pin"})
                if (asked.contains(secret)) asked[secret] = "(given)";
        if (route.own == routes::Own::sign_in && asked.is_object() && asked.contains("name") && asked["name"].is_string()) {
            const auto tried = db::normalised_text(asked["name"].get<std::string>());  // who tried to sign in
            a.user = tried.size() <= db::kMaxTextBytes && !db::text_problem(tried, db::TextKind::name) ? tried : "(not a name)";
        }
        if (res.status >= 300 && body.is_object()) a.reason = body.value("detail", "");
        if (!asked.is_discarded()) a.detail_json = json_text(asked);
        else if (!rq.body.empty()) a.detail_json = json_text(json{{"body_bytes", rq.body.size()}});
        const std::string_view path = route.path;
        if (path.rfind("/api/v1/sweeps/{id}", 0) == 0) {
            if (const auto id = requests::id_of(rq.captures.at(0))) a.run_id = *id;
        } else if (path == "/api/v1/sweeps" && res.status < 300 && body.is_object() && body.contains("id")) {
            a.run_id = body["id"].get<std::int64_t>();
        } else if (path.rfind("/api/v1/prompts/", 0) == 0) {
            if (const auto id = engine.progress().run_id) a.run_id = id;
        }
        a.time_utc = db::utc_now();
        if (path == "/api/v1/sweeps" && a.run_id) {
            try {  // what the run went ahead on that a reviewer should see
                const auto run = readers.lease()->store->run(*a.run_id);
                if (!run.calibration_override.empty()) a.reason = "calibration overdue, overridden: " + run.calibration_override;
                if (!run.judged) a.reason += std::string(a.reason.empty() ? "" : "; ") + "started without a verdict (\"verdict\": false)";
            } catch (const std::exception& e) {
                spdlog::warn("the audit entry of run {}: its record could not be read: {}", *a.run_id, e.what());
            }
        }
        audit_log.add(std::move(a));
    }

    // From the next event, or replayed from the backlog after the one a client
    // saw last (Last-Event-ID on a reconnect, ?after=N from a GET /health taken
    // before it started a run): nothing falls between.
    http::Response event_stream(const http::Request& rq) {
        const std::string seen = rq.header("Last-Event-ID").value_or(rq.param("after").value_or(""));
        std::optional<std::int64_t> after;
        if (!seen.empty()) {
            after = requests::id_of(seen);
            if (!after) return error(400, "bad_request", "Last-Event-ID (or after) must be an event id, a whole number");
        }
        return events.stream(after ? std::optional<std::uint64_t>(static_cast<std::uint64_t>(*after)) : std::nullopt);
    }

    http::Response openapi(const http::Request&) { return json_reply(200, routes::openapi()); }

    // Every request that is not a GET is in the audit log, whatever its answer.
    http::Response dispatch(const Route& route, const http::Request& rq, const Principal& who) {
        http::Response res;
        try {
            if (auto no = http::not_json(rq)) res = std::move(*no);  // one rule for every body
            else res = answer(route, rq, who);
        } catch (...) {
            res = answer_for(std::current_exception());
        }
        if (rq.method != "GET") record(route, rq, res, who);
        count_request(std::string(route.method) + " " + route.path, res.status);
        return res;
    }

    http::Response answer(const Route& route, const http::Request& rq, const Principal& who) {
        if (route.serves == routes::Serves::both) {
            auto lease = readers.lease();
            reads::Reads r{*lease->store, *this, &answers, who.name};
            return route.read(r, rq);
        }
        return own(route.own, rq, who);
    }

    // The station's own handler of a route (routes::Own).
    http::Response own(routes::Own o, const http::Request& rq, const Principal& who) {
        using routes::Own;
        switch (o) {
            case Own::health: return health(rq);
            case Own::station_info: return station_info(rq);
            case Own::openapi: return openapi(rq);
            case Own::web_page: return pages::document();
            case Own::web_asset: return pages::asset(rq.captures.at(0));
            case Own::metrics: return metrics(rq);
            case Own::event_stream: return event_stream(rq);
            case Own::fixture: return fixture(rq);
            case Own::start_sweep: return start_sweep(rq, who);
            case Own::pause: return control(rq, "pause");
            case Own::resume: return control(rq, "resume");
            case Own::abort: return control(rq, "abort");
            case Own::analyse: return control(rq, "analyse");
            case Own::campaign_list: return campaign_list(rq);
            case Own::start_campaign: return start_campaign(rq, who);
            case Own::campaign: return campaign(rq);
            case Own::resume_campaign: return resume_campaign(rq);
            case Own::abort_campaign: return abort_campaign(rq);
            case Own::current_prompt: return current_prompt(rq);
            case Own::answer_prompt: return answer_prompt(rq);
            case Own::review_determination: return review_determination(rq, who);
            case Own::users: return people.list_users();
            case Own::add_user: return people.add_user(rq);
            case Own::set_password: return people.set_password(rq);
            case Own::disable_user: return people.set_disabled(rq, true);
            case Own::enable_user: return people.set_disabled(rq, false);
            case Own::add_token: return people.add_token(rq);
            case Own::sign_in: return people.sign_in(rq);
            case Own::whoami: return people.whoami(who);
            case Own::sign_out: return people.sign_out(who);
            case Own::verify_chain: {
                auto report = readers.lease()->store->verify_chain();
                auto j = mappers::chain_report(report);
                j["station"] = station.name;
                return json_reply(200, {{"stations", json::array({j})}});
            }
            case Own::sign_determination:
            case Own::sign_lot: return sign(o, rq, who);
            case Own::config_show: return config_changes::show(changes ? &*changes : nullptr, station);
            case Own::config_part: return change(config::ChangeKind::part, rq);
            case Own::config_profile: return change(config::ChangeKind::profile, rq);
            case Own::config_instrument: return change(config::ChangeKind::instrument, rq);
            case Own::config_laboratory: return change(config::ChangeKind::laboratory, rq);
            case Own::config_station: return change(config::ChangeKind::station, rq);
            case Own::publish_status: return json_reply(200, {{"publishers", publishing ? publishing.load()->status_json() : json::array()}});
            case Own::publish_dead_letters: return publish_dead_letters(rq);
            case Own::publish_retry: return publish_retry(rq);
            case Own::none: break;
        }
        return error(500, "internal", std::string("no handler for ") + rq.method + " " + rq.path);
    }

    // A change is kept only while the station is idle, and the engine stays
    // closed from then until the reload it sends: a run started between the
    // answer and the reload would run on the old config, and the reload,
    // finding it busy, would leave the change kept but not applied.
    http::Response change(config::ChangeKind kind, const http::Request& rq) {
        core::Lock lock(changes_mu);
        const std::string why_busy = changes ? close_for_reload() : std::string();
        auto res = config_changes::put(changes ? &*changes : nullptr, kind, rq.captures.empty() ? "" : rq.captures.at(0), rq, why_busy);
        if (changes && why_busy.empty() && res.status != 200) engine.reopen();
        return res;
    }
    std::string busy() const {  // why the station is not idle, '' when it is
        if (const auto c = campaigns.active()) return "campaign " + std::to_string(*c) + " is running";
        return engine.busy_reason();
    }
    std::string close_for_reload() {  // a campaign started meanwhile reopens it
        if (const auto c = campaigns.active()) return "campaign " + std::to_string(*c) + " is running";
        if (auto why = engine.close_for_reload(); !why.empty()) return why;
        if (const auto c = campaigns.active()) {
            engine.reopen();
            return "campaign " + std::to_string(*c) + " is running";
        }
        return {};
    }

    // ---- what the station adds to its records (reads::Service) ----------------

    const std::string& version() const override { return version_; }
    std::string issued_by() const override { return "station " + station.name; }
    std::optional<reads::LiveRun> live_run() const override {
        const auto p = engine.progress();
        if (!p.run_id || p.state == State::idle) return std::nullopt;
        return reads::LiveRun{p.run_id, to_string(p.state), mappers::progress(p)};
    }
    std::string stored_state_word(db::RunState s) const override { return station_run_state(s); }
    std::optional<double> part_limit(const std::string& part, const std::vector<db::LotTrend>&) const override {
        const auto* limit = station.limit(part);
        return limit ? std::optional<double>(limit->max_abs_misalignment_deg) : std::nullopt;
    }
    bool approval_required(const std::string& part) const override {
        const auto* limit = station.limit(part);
        return limit && limit->approval_required;
    }
    // Numbered and stored on the audit log's connection; its issue audited once.
    std::optional<db::CertificateRow> issue_certificate(std::int64_t determination_id, const http::Request& rq,
                                                        const std::string& user) const override {
        bool issued_now = false;
        auto c = audit_log.with_store(
            [&](db::Store& s) { return s.issue_certificate(determination_id, station.name, user, &issued_now); });
        if (issued_now) {
            db::AuditEntry a;
            a.time_utc = c.issued_utc;
            a.client = rq.client;
            a.user = user;
            a.action = "issue certificate " + c.number;
            a.status = 200;
            a.detail_json = json{{"certificate", c.number}, {"determination_id", determination_id},
                                 {"replaces", c.replaces.empty() ? json(nullptr) : json(c.replaces)}}.dump();
            audit_log.add(std::move(a));
        }
        return c;
    }

    // ---- GET /metrics --------------------------------------------------------


    void count_request(const std::string& route, int status) { http_requests.count(route, status); }

    Publishing& publisher_named(const std::string& name) {
        if (!publishing || !publishing.load()->has(name)) throw db::NotFound("no publisher is named " + name + " (config \"publish\")");
        return *publishing.load();
    }
    http::Response publish_dead_letters(const http::Request& rq) {
        const auto& name = rq.captures.at(0);
        return json_reply(200, {{"publisher", name}, {"dead_letters", publisher_named(name).dead_letters_json(name)}});
    }
    http::Response publish_retry(const http::Request& rq) {
        const auto& name = rq.captures.at(0);
        return json_reply(200, {{"publisher", name}, {"dead_letters_retried", publisher_named(name).retry(name)}});
    }

    http::Response metrics(const http::Request&) {
        ServiceMetrics m;
        m.version = version_;
        m.git_commit = tiltbench::git_commit();
        m.station = station.name;
        m.state = engine.progress().state;
        m.engine = engine.metrics();
        m.http_requests = http_requests.snapshot();
        for (const auto& [bus, h] : bench.ctx->request_latency) m.modbus_latency[bus] = h->snapshot();
        m.event_clients = events.clients();
        const auto kept = answers.counts();
        m.answers_found = kept.found;
        m.answers_got = kept.got;
        m.answers_made = kept.made;
        m.answers_kept = kept.answers;
        m.answers_kept_bytes = kept.bytes;
        std::error_code ec;
        for (const auto& f : {db_path, db_path + "-wal"}) {
            const auto n = std::filesystem::file_size(f, ec);
            if (!ec) m.database_bytes += static_cast<std::int64_t>(n);
        }
        m.uptime_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
        if (const auto* rep = replicator.load()) {
            const auto r = rep->status();
            m.replication = ServiceMetrics::Replication{r.connected, r.backlog_rows, r.sent_rows, r.failures, r.oldest_age_s.value_or(0.0)};
        }
        if (publishing) m.publishers = publishing.load()->statuses();
        http::Response res;
        res.content_type = "text/plain; version=0.0.4; charset=utf-8";
        res.body = prometheus_text(m);
        return res;
    }
};

http::Admission Api::Impl::admit(http::Request& rq) {
    bool path_known = false;
    for (const auto& r : routes::all()) {
        if (!http::path_matches(r.path, rq.path, rq.captures)) continue;
        path_known = true;
        if (rq.method != r.method) continue;
        Principal who;
        if (auto no = refused(rq, r, who)) {
            count_request(std::string(r.method) + " " + r.path, no->status);
            if (rq.method != "GET") record(r, rq, *no, who);  // who tried what, refused at the head
            return {std::move(*no), {}, false};
        }
        if (auto kept = kept_answer(r, rq)) return {std::move(*kept), {}, false};
        return {std::nullopt, [this, &r, who](const http::Request& q) { return dispatch(r, q, who); }, r.run == routes::Run::pool};
    }
    if (path_known) {
        auto res = error(405, "method_not_allowed", rq.method + " is not a method of " + rq.path);
        std::string allow;
        std::vector<std::string> caps;
        for (const auto& r : routes::all())
            if (http::path_matches(r.path, rq.path, caps)) allow += (allow.empty() ? "" : ", ") + std::string(r.method);
        res.headers.emplace_back("Allow", allow);
        count_request("unmatched", 405);
        return {std::move(res), {}, false};
    }
    count_request("unmatched", 404);  // not the path: a scanner's paths would make a metric of each
    return {error(404, "not_found", "no such route: " + rq.path), {}, false};
}

Api::Api(const config::Station& station, Engine& engine, Bench& bench, std::string database_path, std::string token,
         std::string version)
    : impl_(std::make_unique<Impl>(station, engine, bench, std::move(database_path), std::move(token), std::move(version))) {
    if (auto* f = dynamic_cast<drv::PromptFixture*>(bench.fixture.get())) f->attach(bench.inclinometer.get(), impl_.get());
    engine.on_progress([impl = impl_.get()](const Progress& p) {
        impl->emit("progress", mappers::progress(p));
        if (Publishing* pub = impl->publishing.load()) pub->progress(p);
        if (auto* r = impl->replicator.load()) r->in_run(std::string_view(station_state_word(p)) == "running");
    });
}

Api::~Api() {
    impl_->engine.on_progress(nullptr);  // no more events into sinks the server is about to drop
    stop();
}

int Api::bind(const std::string& address, int port, std::string& err) { return impl_->server.bind(address, port, err); }
void Api::serve() { impl_->server.serve(); }
void Api::stop() { impl_->server.stop(); }
double Api::heartbeat_s() const { return impl_->server.heartbeat_s(); }
std::size_t Api::write_kept_audit() { return impl_->audit_log.write_kept(); }
std::string Api::busy_reason() const { return impl_->busy(); }
std::string Api::close_for_reload() { return impl_->close_for_reload(); }
void Api::reopen() { impl_->engine.reopen(); }
void Api::audit(const db::AuditEntry& entry) { impl_->audit_log.add(entry); }

void Api::post_to_loop(std::function<void()> f) { impl_->server.post_to_loop(std::move(f)); }
void Api::replicating(central::Replicator* replicator) { impl_->replicator = replicator; }
void Api::publishing(Publishing* p) { impl_->publishing = p; }
void Api::config_changes(ConfigChanges c) { impl_->changes = std::move(c); }

std::vector<std::string> Api::routes() {
    std::vector<std::string> out;
    for (const auto& r : routes::all()) out.push_back(std::string(r.method) + " " + r.path);
    return out;
}

}  // namespace tiltbench::daemon
