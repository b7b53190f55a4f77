// REST routes: one table (method, path, access, handler, OpenAPI text)
// drives dispatch and /openapi.json; the handlers are named member functions
// that see http::Request / http::Response only, never the server (server.hpp).
#include "tiltbench/daemon/api.hpp"
#include "tiltbench/daemon/determination.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <spdlog/spdlog.h>
#include <unordered_map>

#include "audit_log.hpp"
#include "http.hpp"
#include "web_page.hpp"
#include "figures.hpp"
#include "mappers.hpp"
#include "server.hpp"
#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/analysis.hpp"  // json_text
#include "tiltbench/daemon/campaign.hpp"
#include "tiltbench/daemon/csv.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/drivers/prompt.hpp"
#include "tiltbench/web/assets.hpp"
#include "certificate.hpp"
#include "metrics.hpp"
#include "tiltbench/central/replicator.hpp"
#include "tiltbench/daemon/build_info.hpp"

namespace tiltbench::daemon {

using nlohmann::json;
using http::Access;
using http::error;
using http::json_reply;


namespace {

constexpr std::size_t kEventBacklog = 4096;  // a whole paper-profile run (~5 events a point) replays


constexpr int kWorkers = 2;  // the server's pool, and as many read connections

// Read-only connections to the database, one per worker: reads run side by
// side (WAL), never behind one another nor behind the engine's writes. Each
// keeps the answers it wrote (JSON text, by request) until anything is
// committed to the database: PRAGMA data_version moves on every commit of
// another connection, and these connections commit nothing. So a cached
// answer is always the one a query would give now.
class Readers {
    struct Reader {
        std::unique_ptr<db::Store> store;
        std::int64_t version = -1;
        std::unordered_map<std::string, std::string> answers;
        std::size_t bytes = 0;
    };

public:
    static constexpr std::size_t kMaxCachedBytes = 4 << 20;  // a reader's answers, at most

    Readers(const std::string& path, int n) {
        db::OpenOptions o;
        o.read_only = true;
        o.check = false;      // the service checked the file when it opened it
        o.one_thread = true;  // a lease is one thread's at a time
        for (int i = 0; i < n; ++i) {
            Reader r;
            r.store = std::make_unique<db::Store>(db::Store::open(path, o));
            free_.push_back(std::move(r));
        }
    }
    class Lease {
    public:
        Lease(Readers& r, Reader s) : r_(r), s_(std::move(s)) {}
        ~Lease() { r_.give_back(std::move(s_)); }
        Lease(const Lease&) = delete;
        Lease& operator=(const Lease&) = delete;
        db::Store* operator->() const { return s_.store.get(); }
        // The answer for `key` as written since the last commit, or made now.
        template <class F>
        std::string cached(const std::string& key, F&& make) {
            // The version first: an answer made after it is as new as it, or newer.
            const auto v = s_.store->data_version();
            if (v != s_.version) {
                s_.answers.clear();
                s_.bytes = 0;
                s_.version = v;
            }
            if (const auto it = s_.answers.find(key); it != s_.answers.end()) return it->second;
            std::string text = make();
            if (s_.bytes + text.size() > kMaxCachedBytes) {
                s_.answers.clear();
                s_.bytes = 0;
            }
            s_.bytes += text.size();
            s_.answers.emplace(key, text);
            return text;
        }

    private:
        Readers& r_;
        Reader s_;
    };
    Lease lease() {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return !free_.empty(); });
        auto s = std::move(free_.back());
        free_.pop_back();
        return Lease(*this, std::move(s));
    }

private:
    void give_back(Reader s) {
        {
            std::lock_guard<std::mutex> lock(mu_);
            free_.push_back(std::move(s));
        }
        cv_.notify_one();
    }
    std::mutex mu_;
    std::condition_variable cv_;
    std::vector<Reader> free_;
};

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

http::Response engine_error(const EngineError& e) {
    switch (e.code()) {
        case EngineError::Code::busy: return error(409, "busy", e.what());
        case EngineError::Code::not_found: return error(404, "not_found", e.what());
        case EngineError::Code::not_paused: return error(409, "conflict", e.what());
        case EngineError::Code::bad_request: return error(400, "bad_request", e.what());
        case EngineError::Code::unavailable: return error(503, "storage_unavailable", e.what());
    }
    return error(500, "internal", e.what());
}

// What any handler may throw, as the answer it means.
http::Response answer_for(const std::exception_ptr& ep) {
    try {
        std::rethrow_exception(ep);
    } catch (const EngineError& e) {
        return engine_error(e);
    } catch (const db::NotFound& e) {
        return error(404, "not_found", e.what());
    } catch (const db::StoreError& e) {
        if (e.is_storage_fault()) return error(503, "storage_unavailable", e.what());
        return error(400, "bad_request", e.what());
    } catch (const std::exception& e) {
        return error(500, "internal", e.what());
    } catch (...) {
        return error(500, "internal", "internal error");
    }
}

// The 415 for a body that is not JSON by its Content-Type (none given: not
// JSON either; a client says what it sends).
std::optional<http::Response> not_json(const http::Request& rq) {
    if (rq.body.empty()) return std::nullopt;
    const auto type = rq.header("Content-Type");
    if (!type)
        return error(415, "unsupported_media_type",
                     rq.method + " " + rq.path + " takes a JSON body: say so with Content-Type: application/json");
    std::string t = type->substr(0, type->find(';'));
    while (!t.empty() && t.back() == ' ') t.pop_back();
    std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (t == "application/json") return std::nullopt;
    return error(415, "unsupported_media_type",
                 rq.method + " " + rq.path + " takes a JSON body (Content-Type: application/json), not " + t);
}

// A path id from the route's first capture, or the 400 that says what it must be.
std::optional<http::Response> bad_id(const http::Request& rq, std::int64_t& id, const char* what) {
    const auto v = requests::id_of(rq.captures.at(0));
    if (!v) return error(400, "bad_request", std::string("a ") + what + " id is a whole number");
    id = *v;
    return std::nullopt;
}

}  // namespace

// A connection to the file the service has already checked.
db::OpenOptions checked_already() {
    db::OpenOptions o;
    o.check = false;
    return o;
}

struct Api::Impl final : drv::PromptListener {
    const config::Station& station;
    Engine& engine;
    Bench& bench;
    std::string db_path, token, version;

    const central::Replicator* replicator = nullptr;  // to the lab database, if any
    Readers readers;
    // The audit log (its own connection): every state-changing request is
    // recorded after its answer is made, by the worker that made it.
    AuditLog audit_log;
    // Campaigns: their runner's own connection; remount prompts come here (this is its listener).
    db::Store campaign_store;
    Campaigns campaigns;

    // Events for /events: a numbered backlog and the clients' sinks.
    std::mutex ev_mu;
    std::deque<std::pair<std::uint64_t, std::string>> events;
    std::uint64_t next_event = 1;
    std::vector<std::shared_ptr<http::Sink>> listeners;

    std::mutex prompt_mu;
    std::optional<drv::Prompt> prompt;
    double prompt_angle = 0;

    using Handler = http::Response (Impl::*)(const http::Request&);
    // Blocking: may wait on the database or the engine, so it runs on the
    // server's worker pool; the others answer on the event loop at once.
    enum class Run { loop, pool };
    struct Route {
        const char* method;
        const char* path;  // OpenAPI form; each {name} segment is a capture
        Access access;
        Run run;
        Handler handle;
        const char* summary;
    };
    static const Route kRoutes[];

    http::Server server;  // last: stopped and gone before the rest

    Impl(const config::Station& s, Engine& e, Bench& b, std::string path, std::string tok, std::string ver)
        : station(s),
          engine(e),
          bench(b),
          db_path(std::move(path)),
          token(std::move(tok)),
          version(std::move(ver)),
          readers(db_path, kWorkers),
          audit_log(db::Store::open(db_path, checked_already())),
          campaign_store(db::Store::open(db_path, checked_already())),
          campaigns(engine, campaign_store, this),
          server(server_limits(s.api), [this](http::Request& rq) { return admit(rq); }) {
    }

    // Numbered into the backlog and pushed to every client; a client whose
    // sink refuses (gone, or too far behind) is let go.
    void emit(const std::string& type, const json& data) {
        std::lock_guard<std::mutex> lock(ev_mu);
        const auto n = next_event++;
        events.emplace_back(n, "id: " + std::to_string(n) + "\nevent: " + type + "\ndata: " + json_text(data) + "\n\n");
        while (events.size() > kEventBacklog) events.pop_front();
        const auto& text = events.back().second;
        listeners.erase(std::remove_if(listeners.begin(), listeners.end(), [&](const auto& l) { return !l->push(text); }),
                        listeners.end());
    }

    // The campaign runner first, while everything it reaches (the event
    // backlog its prompts go to, the server's clients) is still alive.
    ~Impl() override { campaigns.stop(); }

    // The route for a request's head, or the answer that refuses it before its body is read.
    http::Admission admit(http::Request& rq);

    void prompt_opened(const drv::Prompt& p) override {
        {
            std::lock_guard<std::mutex> lock(prompt_mu);
            prompt = p;
        }
        emit("prompt", mappers::prompt(p, std::nullopt));
    }
    void prompt_reading(std::uint64_t id, double angle_deg, bool within) override {
        {
            std::lock_guard<std::mutex> lock(prompt_mu);
            prompt_angle = angle_deg;
        }
        emit("prompt_reading", {{"id", id}, {"angle_deg", angle_deg}, {"within_tolerance", within}});
    }
    void prompt_closed(std::uint64_t id, const std::string& outcome) override {
        {
            std::lock_guard<std::mutex> lock(prompt_mu);
            if (prompt && prompt->id == id) prompt.reset();
        }
        emit("prompt_closed", {{"id", id}, {"outcome", outcome}});
    }

    // The 401 a request gets, or nothing when it may pass.
    std::optional<http::Response> refused(const http::Request& rq, Access access) const {
        if (access == Access::open || (access == Access::read && station.api.open_reads)) return std::nullopt;
        const auto h = rq.header("Authorization").value_or("");
        if (http::bearer_matches(h, token)) return std::nullopt;
        return error(401, "unauthorized",
                     h.empty() ? "this request needs Authorization: Bearer <token> (the token file of the service)"
                               : "the token is wrong");
    }

    // ---- the handlers, one a route ----------------------------------------------------

    http::Response health(const http::Request&) {
        std::uint64_t last_event;
        {
            std::lock_guard<std::mutex> lock(ev_mu);
            last_event = next_event - 1;
        }
        return json_reply(200, {{"status", "ok"}, {"version", version}, {"state", to_string(engine.progress().state)},
                                {"last_event_id", last_event}, {"replication", replication_json()}});
    }

    // Where the station's records stand in the lab database: null when the
    // station replicates to none.
    json replication_json() const {
        if (!replicator) return nullptr;
        const auto r = replicator->status();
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

    http::Response station_info(const http::Request&) {
        json drivers = json::array();
        const std::pair<const char*, drv::Device*> devs[] = {
            {"fixture", bench.fixture.get()}, {"inclinometer", bench.inclinometer.get()}, {"accelerometer", bench.accelerometer.get()}};
        for (const auto& [role, d] : devs) {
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
        // The measured pace (what `tiltbench plan --station` plans with).
        out["timing"] = nullptr;
        if (const auto t = readers.lease()->latest_timing())
            out["timing"] = {{"run_id", t->run_id}, {"sweep_id", t->sweep_id}, {"points", t->points},
                             {"seconds_per_point", t->seconds_per_point}, {"samples_per_point", t->samples_per_point}};
        return json_reply(200, out);
    }

    // The fixture's zero offset as reversal pairs measured it: the current one
    // (the latest from a pair not found inconsistent), whether later sweeps
    // apply it, and every one measured (the inconsistent ones flagged).
    json fixture_json(bool with_history) {
        auto db = readers.lease();
        json out = {{"name", station.fixture_name},
                    {"apply", station.fixture_offset.apply},
                    {"max_age_days", station.fixture_offset.max_age_days},
                    {"bound_deg", station.fixture_offset.bound_deg},
                    {"current", nullptr},
                    {"unmeasured", true}};
        const auto id = db->find_fixture(station.name, station.fixture_name);
        if (id)
            if (const auto cur = db->current_fixture_offset(*id)) {
                out["current"] = mappers::fixture_offset(*cur);
                out["current"]["stale"] = cur->age_days > station.fixture_offset.max_age_days;
                out["unmeasured"] = cur->age_days > station.fixture_offset.max_age_days || !station.fixture_offset.apply;
            }
        if (with_history) {
            json h = json::array();
            if (id)
                for (const auto& o : db->fixture_offsets(*id)) h.push_back(mappers::fixture_offset(o));
            out["history"] = std::move(h);
        }
        return out;
    }

    http::Response fixture(const http::Request&) { return json_reply(200, fixture_json(true)); }

    http::Response start_sweep(const http::Request& rq) {
        const auto parsed = requests::sweep_request(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        if (const auto c = campaigns.active())
            return error(409, "busy", "campaign " + std::to_string(*c) + " is in progress and starts its own runs (POST /api/v1/campaigns/" +
                                          std::to_string(*c) + "/abort ends it)");
        const auto id = engine.start(*parsed.value);
        auto res = json_reply(202, {{"id", id}, {"state", to_string(engine.progress().state)}});
        res.headers.emplace_back("Location", "/api/v1/sweeps/" + std::to_string(id));
        return res;
    }

    http::Response run(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "sweep")) return *bad;
        // The engine's state first, then the snapshot: what the state says is
        // done (the estimates of a completed run) is then in the snapshot.
        const auto p = engine.progress();
        auto store = readers.lease();
        // One snapshot: the sweeps, their estimates and verdicts as of one moment.
        std::vector<db::SweepRow> sweeps;
        std::vector<std::pair<std::vector<db::EstimateRow>, std::optional<db::Verdict>>> judged;
        std::vector<db::Determination> determinations;
        db::RunRow record;
        store->read_transaction("read run " + std::to_string(id), [&] {
            sweeps = store->sweeps_of_run(id);
            record = store->run(id);
            for (const auto& s : sweeps) judged.emplace_back(store->estimates(s.id), store->verdict(s.id));
            determinations = store->run_determinations(id);
        });
        json out = mappers::run_record(record);
        out["id"] = id;
        out["sweeps"] = json::array();
        std::string state = stored_run_state(sweeps);
        if (p.run_id == id) {
            state = to_string(p.state);
            out["progress"] = mappers::progress(p);
        }
        out["state"] = state;
        out["profile"] = sweeps.front().profile;
        out["operator"] = sweeps.front().operator_name;
        out["config_hash"] = sweeps.front().config_hash;
        for (std::size_t i = 0; i < sweeps.size(); ++i)
            out["sweeps"].push_back(mappers::sweep(sweeps[i], judged[i].first, judged[i].second));
        out["determinations"] = json::array();
        for (const auto& d : determinations) out["determinations"].push_back(mappers::determination(d));
        return json_reply(200, out);
    }

    // GET /devices/{serial}/determinations: newest first.
    http::Response device_determinations(const http::Request& rq) {
        const auto page = requests::page(rq.param);
        if (!page.value) return error(400, page.code, page.error);
        auto store = readers.lease();
        json list = json::array();
        for (const auto& d : store->device_determinations(rq.captures.at(0), page.value->limit)) list.push_back(mappers::determination(d));
        return json_reply(200, {{"serial", rq.captures.at(0)}, {"determinations", list}});
    }

    http::Response determination(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "determination")) return *bad;
        auto store = readers.lease();
        auto out = mappers::determination(store->determination(id));
        const auto by = store->superseded_by(id);
        out["superseded_by"] = by ? json(*by) : json(nullptr);
        return json_reply(200, out);
    }

    // POST /determinations/{id}/review {"decision": "accept" | "reject", "note"}: an engineer's answer to a
    // determination in review, a new determination that supersedes it (audited as every write is).
    http::Response review_determination(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "determination")) return *bad;
        const auto parsed = requests::review_request(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        // The audit log's connection writes it (the engine's is the engine's own).
        return audit_log.with_store([&](db::Store& store) { return review(store, id, *parsed.value, rq.client); });
    }

    http::Response review(db::Store& store, std::int64_t id, const requests::Review& asked, const std::string& client) {
        const auto d = store.determination(id);  // NotFound: 404
        if (d.state != db::DeterminationState::review)
            return error(409, "conflict", "determination " + std::to_string(id) + " is " + db::to_string(d.state) +
                                              ", not in review: only a determination in review takes an answer");
        if (const auto by = store.superseded_by(id))
            return error(409, "conflict", "determination " + std::to_string(id) + " is superseded by " + std::to_string(*by) +
                                              ": answer the latest");
        const auto answer = determination::reviewed(d, asked.accept, asked.note, client);
        const auto made = store.add_determination(answer);
        auto res = json_reply(201, mappers::determination(store.determination(made)));
        res.headers.emplace_back("Location", "/api/v1/determinations/" + std::to_string(made));
        return res;
    }

    http::Response points_csv(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "sweep")) return *bad;
        auto store = readers.lease();
        // One snapshot: every column's points as of one moment, even while the run goes on.
        std::vector<db::SweepRow> sweeps;
        std::vector<std::vector<db::PointRow>> pts;
        db::RunRow record;
        store->read_transaction("read the points of run " + std::to_string(id), [&] {
            sweeps = store->sweeps_of_run(id);
            record = store->run(id);
            for (const auto& s : sweeps) pts.push_back(store->points(s.id));
        });
        http::Response res;
        res.content_type = "text/csv";
        res.body = mappers::points_csv(id, record, sweeps, pts);
        return res;
    }

    http::Response pause(const http::Request& rq) { return control(rq, "pause"); }
    http::Response resume(const http::Request& rq) { return control(rq, "resume"); }
    http::Response abort(const http::Request& rq) { return control(rq, "abort"); }
    http::Response analyse(const http::Request& rq) { return control(rq, "analyse"); }

    http::Response control(const http::Request& rq, const std::string& action) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "sweep")) return *bad;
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
        return json_reply(200, {{"id", id}, {"state", to_string(engine.progress().state)}});
    }

    http::Response current_prompt(const http::Request&) {
        if (const auto p = campaigns.prompt()) return json_reply(200, mappers::prompt(*p, std::nullopt));
        std::lock_guard<std::mutex> lock(prompt_mu);
        if (!prompt) return error(404, "no_prompt", "no prompt is waiting");
        return json_reply(200, mappers::prompt(*prompt, prompt_angle));
    }

    http::Response answer_prompt(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "prompt")) return *bad;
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

    http::Response device_history(const http::Request& rq) {
        const auto page = requests::page(rq.param);
        if (!page.value) return error(400, page.code, page.error);
        const std::string& serial = rq.captures.at(0);
        http::Response res;
        auto db = readers.lease();
        const auto key = "history " + std::to_string(page.value->limit) + " " + std::to_string(page.value->offset) + " " + serial;
        res.body = db.cached(key, [&] { return mappers::device_history(serial, *page.value, db->device_history(serial, *page.value)); });
        return res;
    }

    http::Response runs(const http::Request& rq) {
        const auto f = requests::run_filter(rq.param);
        if (!f.value) return error(400, f.code, f.error);
        auto store = readers.lease();
        const auto rows = store->runs(*f.value);
        const auto p = engine.progress();
        json list = json::array();
        for (const auto& r : rows) {
            auto j = mappers::run_summary(r);
            if (r.state == db::to_string(db::RunState::running))  // the engine's word while it runs it, as /sweeps/{id} says
                j["state"] = r.id == p.run_id ? to_string(p.state) : station_run_state(db::RunState::running);
            list.push_back(std::move(j));
        }
        const bool more = static_cast<std::int64_t>(rows.size()) == f.value->limit && !rows.empty();
        return json_reply(200, {{"runs", list}, {"limit", f.value->limit},
                                {"next_before", more ? json(rows.back().id) : json(nullptr)}});
    }

    http::Response run_config(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "sweep")) return *bad;
        auto store = readers.lease();
        const auto record = store->run(id);
        http::Response res;
        res.body = record.config_json;  // as stored: its hash is config_hash
        res.headers.emplace_back("X-Config-Hash", record.config_hash);
        return res;
    }

    http::Response devices(const http::Request& rq) {
        const auto q = requests::device_query(rq.param);
        if (!q.value) return error(400, q.code, q.error);
        auto store = readers.lease();
        const auto rows = store->devices(q.value->prefix, q.value->after, q.value->limit);
        json list = json::array();
        for (const auto& d : rows) list.push_back(mappers::device_summary(d));
        const bool more = static_cast<std::int64_t>(rows.size()) == q.value->limit && !rows.empty();
        return json_reply(200, {{"devices", list}, {"prefix", q.value->prefix}, {"limit", q.value->limit},
                                {"next_after", more ? json(rows.back().serial) : json(nullptr)}});
    }

    http::Response device_history_csv(const http::Request& rq) {
        const std::string& serial = rq.captures.at(0);
        auto store = readers.lease();
        http::Response res;
        res.content_type = "text/csv";
        res.body = mappers::device_history_csv(serial, store->device_history(serial, {requests::kMaxPageOffset, 0}));
        return res;
    }

    // A campaign: its record, state, runs, the remount prompt waiting, and per
    // device what its pairs gave (the reversal at 0/180 and 90/270, the vector).
    json campaign_json(const CampaignStatus& st) {
        const auto& c = st.record;
        const auto asked = json::parse(c.request_json, nullptr, false);
        json out = {{"id", c.id}, {"state", st.state}, {"step", st.step}, {"steps", c.orientations_deg.size()},
                    {"orientations_deg", c.orientations_deg}, {"station", c.station}, {"created_utc", c.created_utc},
                    {"ended_utc", c.end_state ? json(c.ended_utc) : json(nullptr)}, {"reason", c.end_reason},
                    {"prompt", st.prompt ? mappers::prompt(*st.prompt, std::nullopt) : json(nullptr)}};
        for (const char* k : {"devices", "lot", "part_number", "profile", "operator"})
            if (asked.is_object() && asked.contains(k)) out[k] = asked[k];
        const auto p = engine.progress();
        auto store = readers.lease();
        json runs = json::array();
        std::map<std::string, std::pair<std::optional<db::Store::ReversalResult>, std::optional<db::Store::ReversalResult>>> axes;
        for (std::size_t i = 0; i < c.run_ids.size(); ++i) {
            const auto sweeps = store->sweeps_of_run(c.run_ids[i]);
            std::string state = stored_run_state(sweeps);
            const bool live = p.state != State::idle && !ended(p.state);
            if (p.run_id == c.run_ids[i] && live) state = to_string(p.state);  // the engine's word while it runs it
            runs.push_back({{"step", i}, {"orientation_deg", c.orientations_deg[i]}, {"run_id", c.run_ids[i]}, {"state", state}});
            for (const auto& sw : sweeps)
                for (const auto& e : store->estimates(sw.id)) {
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
                r.update(mappers::misalignment_vector(axes[serial].first, axes[serial].second));
                results.push_back(std::move(r));
            }
        out["results"] = results;
        return out;
    }

    http::Response start_campaign(const http::Request& rq) {
        const auto parsed = requests::campaign_request(rq.body);
        if (!parsed.value) return error(400, parsed.code, parsed.error);
        const auto id = campaigns.start(*parsed.value);
        auto res = json_reply(202, campaign_json(campaigns.status(id)));
        res.headers.emplace_back("Location", "/api/v1/campaigns/" + std::to_string(id));
        return res;
    }

    http::Response campaign(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "campaign")) return *bad;
        return json_reply(200, campaign_json(campaigns.status(id)));
    }

    http::Response campaign_list(const http::Request& rq) {
        const auto page = requests::page(rq.param);
        if (!page.value) return error(400, page.code, page.error);
        std::vector<db::CampaignRow> rows;
        {
            auto store = readers.lease();
            rows = store->campaigns(page.value->limit);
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
        if (auto bad = bad_id(rq, id, "campaign")) return *bad;
        campaigns.resume(id);
        return json_reply(202, campaign_json(campaigns.status(id)));
    }

    http::Response abort_campaign(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "campaign")) return *bad;
        campaigns.abort(id, "campaign aborted by the operator");
        campaigns.wait_idle(30.0);  // the run in progress stops at once: its point is dropped, every committed one kept
        return json_reply(200, campaign_json(campaigns.status(id)));
    }

    // One of the paper's figures of a run's sweep (?device=SERIAL, default the
    // first), drawn from its stored points by the same analysis the engine ran.
    http::Response sweep_plot(const http::Request& rq) {
        std::int64_t id = 0;
        if (auto bad = bad_id(rq, id, "sweep")) return *bad;
        const std::string& file = rq.captures.at(1);
        if (auto bad = figures::unknown_sweep_figure(file)) return *bad;
        std::vector<db::SweepRow> sweeps;
        auto store = readers.lease();
        store->read_transaction("read the sweeps of run " + std::to_string(id), [&] { sweeps = store->sweeps_of_run(id); });
        http::Response missing;
        const db::SweepRow* chosen = figures::sweep_of(rq, id, sweeps, missing);
        if (!chosen) return missing;
        // The analysis is most of the cost (~25 ms for 2001 points, the figure itself < 1 ms): the
        // answer is kept until the next commit (a live run's next point), as the JSON answers are.
        const auto text = store.cached("plot " + file + " " + std::to_string(chosen->id), [&] {
            std::vector<db::PointRow> pts;
            std::string config_json;
            store->read_transaction("read the points of sweep " + std::to_string(chosen->id), [&] {
                pts = store->points(chosen->id);
                config_json = store->run(id).config_json;
            });
            return figures::sweep_svg_or_why(file, *chosen, pts, config_json);
        });
        return figures::sweep_figure_reply(chosen->id, text);
    }

    // GET /devices/{serial}/certificate[?sweep=ID]: the sweep asked for, else the
    // device's latest completed one.
    http::Response certificate(const http::Request& rq) {
        const std::string& serial = rq.captures.at(0);
        std::int64_t asked = 0;
        if (auto bad = asked_sweep(rq, asked)) return *bad;
        CertificateInput in;
        std::vector<db::PointRow> pts;
        bool found = false;
        {
            auto store = readers.lease();
            store->read_transaction("read the certificate of " + serial, [&] {
                // The device's judgement: its latest determination (of the sweep asked for, when one is),
                // whose judged sweep the certificate shows.
                const auto dets = store->device_determinations(serial);  // NotFound: no device
                for (const auto& d : dets)
                    if (!asked || std::find(d.sweep_ids.begin(), d.sweep_ids.end(), asked) != d.sweep_ids.end()) {
                        in.determination = d;
                        break;
                    }
                const auto shown = asked ? asked : in.determination ? in.determination->sweep_id : 0;
                for (const auto& h : store->device_history(serial, {requests::kMaxPageOffset, 0})) {  // newest first
                    if (shown ? h.sweep.id != shown : h.sweep.status != db::SweepStatus::completed) continue;
                    in.sweep = h.sweep;
                    found = true;
                    break;
                }
                if (!found) return;
                in.estimates = mappers::in_paper_order(store->estimates(in.sweep.id));  // with their results (budgets, dof)
                in.verdict = store->verdict(in.sweep.id);
                in.run = store->run(in.sweep.run_id);
                if (in.sweep.partner_sweep_id) in.partner = store->sweep(*in.sweep.partner_sweep_id);
                pts = store->points(in.sweep.id);
            });
        }
        if (!found)
            return error(404, "not_found",
                         asked ? "device '" + serial + "' has no sweep " + std::to_string(asked)
                               : "device '" + serial + "' has no completed sweep to certify");
        in.software_version = version;
        in.issued_by = "station " + station.name;
        return certificate_reply(std::move(in), pts);
    }


    http::Response lot_histogram(const http::Request& rq) {
        const std::string& name = rq.captures.at(0);
        std::string estimator;
        if (auto bad = figures::estimator_of(rq, estimator, "")) return *bad;
        db::LotStatistics stats;
        std::vector<db::LotDeviceRow> rows;
        {
            auto store = readers.lease();
            store->read_transaction("read lot " + name, [&] {
                std::vector<std::string> all(std::begin(est::kResultNames), std::end(est::kResultNames));
                stats = store->lot_statistics(name, all);
                if (estimator.empty()) estimator = stats.judging_estimator.empty() ? est::kSineFit : stats.judging_estimator;
                rows = store->lot_devices(name, estimator);
            });
        }
        return figures::lot_histogram(name, estimator, stats, rows);
    }

    http::Response device_history_plot(const http::Request& rq) {
        const std::string& serial = rq.captures.at(0);
        std::vector<db::HistoryEntry> rows;
        {
            auto store = readers.lease();
            rows = store->device_history(serial, {requests::kMaxPageOffset, 0});
        }
        return figures::device_history(rq, serial, rows);
    }

    http::Response part_trend_plot(const http::Request& rq) {
        const auto f = requests::lot_filter(rq.param);  // since/until
        if (!f.value) return error(400, f.code, f.error);
        const std::string& part = rq.captures.at(0);
        std::vector<db::LotTrend> trend;
        {
            auto store = readers.lease();
            trend = store->part_trend(part, f.value->range);
        }
        const auto* limit = station.limit(part);
        return figures::part_trend(part, trend, limit ? std::optional<double>(limit->max_abs_misalignment_deg) : std::nullopt);
    }

    // ---- the web page: one document for every page path, its assets ----------

    http::Response web_page(const http::Request&) { return pages::document(); }
    http::Response web_asset(const http::Request& rq) { return pages::asset(rq.captures.at(0)); }

    http::Response device_vector(const http::Request& rq) {
        const std::string& serial = rq.captures.at(0);
        auto store = readers.lease();
        return json_reply(200, mappers::device_vector(serial, store->device_reversals(serial)));
    }

    http::Response lots(const http::Request& rq) {
        const auto f = requests::lot_filter(rq.param);
        if (!f.value) return error(400, f.code, f.error);
        auto store = readers.lease();
        json list = json::array();
        for (const auto& l : store->lots(*f.value)) list.push_back(mappers::lot_summary(l));
        return json_reply(200, {{"lots", list}, {"limit", f.value->page.limit}, {"offset", f.value->page.offset}});
    }

    http::Response lot(const http::Request& rq) {
        const auto q = requests::lot_query(rq.param);
        if (!q.value) return error(400, q.code, q.error);
        const std::string& name = rq.captures.at(0);
        auto store = readers.lease();
        auto out = mappers::lot_statistics(store->lot_statistics(name, q.value->estimators, q.value->range, q.value->outlier_z));
        out["since_utc"] = q.value->range.from_utc;
        out["until_utc"] = q.value->range.to_utc;
        return json_reply(200, out);
    }

    http::Response lot_export(const http::Request& rq, bool csv) {
        const std::string& name = rq.captures.at(0);
        std::string estimator;
        if (const auto e = rq.param("estimator")) {
            const auto q = requests::lot_query(rq.param);
            if (!q.value) return error(400, q.code, q.error);
            estimator = *e;
        }
        auto store = readers.lease();
        const auto rows = store->lot_devices(name, estimator);
        if (csv) {
            http::Response res;
            res.content_type = "text/csv";
            res.body = mappers::lot_devices_csv(name, rows);
            return res;
        }
        json list = json::array();
        for (const auto& r : rows) list.push_back(mappers::lot_device(r));
        return json_reply(200, {{"lot", name}, {"devices", list}});
    }
    http::Response lot_devices_csv(const http::Request& rq) { return lot_export(rq, true); }
    http::Response lot_devices_json(const http::Request& rq) { return lot_export(rq, false); }

    http::Response part_lots(const http::Request& rq) {
        const auto f = requests::lot_filter(rq.param);  // since/until
        if (!f.value) return error(400, f.code, f.error);
        const std::string& part = rq.captures.at(0);
        auto store = readers.lease();
        json list = json::array();
        for (const auto& t : store->part_trend(part, f.value->range)) list.push_back(mappers::lot_trend(t));
        const auto* limit = station.limit(part);
        return json_reply(200, {{"part_number", part},
                                {"limit_deg", limit ? json(limit->max_abs_misalignment_deg) : json(nullptr)},
                                {"lots", list}});
    }

    http::Response audit(const http::Request& rq) {
        const auto f = requests::audit_filter(rq.param);
        if (!f.value) return error(400, f.code, f.error);
        auto store = readers.lease();
        const auto rows = store->audit(*f.value);
        json list = json::array();
        for (const auto& a : rows) list.push_back(mappers::audit_entry(a));
        const bool more = static_cast<std::int64_t>(rows.size()) == f.value->limit && !rows.empty();
        return json_reply(200, {{"entries", list}, {"limit", f.value->limit},
                                {"next_before", more ? json(rows.back().id) : json(nullptr)}});
    }

    // What a state-changing request asked and what came of it, in the audit log.
    void record(const Route& route, const http::Request& rq, const http::Response& res) {
        db::AuditEntry a;
        a.client = rq.client;
        a.action = rq.method + " " + rq.path;
        a.status = res.status;
        a.outcome = res.status < 300 ? "ok" : res.status < 500 ? "refused" : "failed";
        const auto body = json::parse(res.body, nullptr, false);
        const auto asked = json::parse(rq.body, nullptr, false);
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
                const auto run = readers.lease()->run(*a.run_id);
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
        std::uint64_t from;
        {
            std::lock_guard<std::mutex> lock(ev_mu);
            listeners.erase(std::remove_if(listeners.begin(), listeners.end(), [](const auto& l) { return !l->alive(); }),
                            listeners.end());
            if (listeners.size() >= static_cast<std::size_t>(station.api.max_event_clients))
                return error(503, "too_many_clients",
                             "the event stream has " + std::to_string(listeners.size()) +
                                 " clients, the most it takes (api.max_event_clients); close one and retry");
            from = after ? std::min<std::uint64_t>(static_cast<std::uint64_t>(*after) + 1, next_event) : next_event;
        }
        http::Response res;
        res.content_type = "text/event-stream";
        res.headers.emplace_back("Cache-Control", "no-cache");
        res.heartbeat = ": keep-alive\n\n";
        // The backlog after `from`, then every new event: under one lock, so none falls between.
        res.open = [this, from](std::shared_ptr<http::Sink> sink) {
            std::lock_guard<std::mutex> lock(ev_mu);
            for (const auto& [n, text] : events)
                if (n >= from && !sink->push(text)) return;
            listeners.push_back(std::move(sink));
        };
        return res;
    }

    http::Response openapi(const http::Request&);

    http::Response dispatch(const Route& route, const http::Request& rq) {
        http::Response res;
        try {
            if (auto no = not_json(rq)) res = std::move(*no);  // one rule for every body
            else res = (this->*route.handle)(rq);
        } catch (...) {
            res = answer_for(std::current_exception());
        }
        if (route.access == Access::write) record(route, rq, res);
        count_request(std::string(route.method) + " " + route.path, res.status);
        return res;
    }

    // ---- GET /metrics --------------------------------------------------------

    std::mutex http_mu;
    std::map<std::pair<std::string, int>, std::uint64_t> http_requests;  // under http_mu
    const std::chrono::steady_clock::time_point started = std::chrono::steady_clock::now();

    void count_request(const std::string& route, int status) {
        std::lock_guard<std::mutex> lock(http_mu);
        ++http_requests[{route, status}];
    }

    http::Response metrics(const http::Request&) {
        ServiceMetrics m;
        m.version = version;
        m.git_commit = tiltbench::git_commit();
        m.station = station.name;
        m.state = engine.progress().state;
        m.engine = engine.metrics();
        {
            std::lock_guard<std::mutex> lock(http_mu);
            m.http_requests = http_requests;
        }
        for (const auto& [bus, h] : bench.ctx->request_latency) m.modbus_latency[bus] = h->snapshot();
        {
            std::lock_guard<std::mutex> lock(ev_mu);
            m.event_clients = static_cast<std::size_t>(
                std::count_if(listeners.begin(), listeners.end(), [](const auto& l) { return l->alive(); }));
        }
        std::error_code ec;
        for (const auto& f : {db_path, db_path + "-wal"}) {
            const auto n = std::filesystem::file_size(f, ec);
            if (!ec) m.database_bytes += static_cast<std::int64_t>(n);
        }
        m.uptime_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
        if (replicator) {
            const auto r = replicator->status();
            m.replication = ServiceMetrics::Replication{r.connected, r.backlog_rows, r.sent_rows, r.failures, r.oldest_age_s.value_or(0.0)};
        }
        http::Response res;
        res.content_type = "text/plain; version=0.0.4; charset=utf-8";
        res.body = prometheus_text(m);
        return res;
    }
};

// The API: every route, once. Dispatch (admit) and /openapi.json both read this list.

const Api::Impl::Route Api::Impl::kRoutes[] = {
    {"GET", "/api/v1/health", Access::open, Run::loop, &Impl::health, "Liveness, version and the last event id"},
    {"GET", "/api/v1/station", Access::read, Run::pool, &Impl::station_info,
     "Drivers and their state with the checks of their last open (a preset's checks: name, ok, configured, detail), the engine state, DUT slots, profiles, parts with their spec limits (and a simulated "
     "bench's true DUT parameters)"},
    {"GET", "/api/v1/fixture", Access::read, Run::pool, &Impl::fixture,
     "The fixture's zero offset: the current one (latest consistent reversal pair), its age, whether sweeps apply it, "
     "and every one measured"},
    {"GET", "/api/v1/sweeps", Access::read, Run::pool, &Impl::runs,
     "Runs, newest first: ?lot, device, part, station, state, since, until (UTC), limit, before=RUN_ID (the cursor: "
     "next_before of the last page)"},
    {"POST", "/api/v1/sweeps", Access::write, Run::pool, &Impl::start_sweep,
     "Start a sweep of up to 8 devices (202; 409 while another runs); a part needs a spec limit unless \"verdict\": false, "
     "an overdue calibration a \"calibration_override\" reason"},
    {"GET", "/api/v1/sweeps/{id}", Access::read, Run::pool, &Impl::run,
     "A run: its record (lot, part, operator, instruments, software, config hash), state, progress, estimates, verdicts"},
    {"GET", "/api/v1/sweeps/{id}/config", Access::read, Run::pool, &Impl::run_config,
     "The effective config a run stored (presets expanded), whose hash is its config_hash"},
    {"GET", "/api/v1/sweeps/{id}/points.csv", Access::read, Run::pool, &Impl::points_csv,
     "Every raw point of a run as CSV: # metadata lines, then columns <serial>_v, _v_std, _v_n per device"},
    {"GET", "/api/v1/sweeps/{id}/plots/{plot}", Access::read, Run::pool, &Impl::sweep_plot,
     "A figure of one device's sweep as SVG: fit.svg (points, +-1 sigma, the sine fit), residuals.svg, derivative.svg "
     "(dV/dtheta, its zero crossings), reciprocal.svg; ?device=SERIAL (default the first)"},
    {"POST", "/api/v1/sweeps/{id}/pause", Access::write, Run::pool, &Impl::pause, "Pause after the current point"},
    {"POST", "/api/v1/sweeps/{id}/resume", Access::write, Run::pool, &Impl::resume, "Resume a paused or interrupted run"},
    {"POST", "/api/v1/sweeps/{id}/abort", Access::write, Run::pool, &Impl::abort, "Abort: stop the fixture, keep every point"},
    {"POST", "/api/v1/sweeps/{id}/analyse", Access::write, Run::pool, &Impl::analyse,
     "Analyse again the sweeps whose points are all in but whose estimates are not"},
    {"GET", "/api/v1/campaigns", Access::read, Run::pool, &Impl::campaign_list,
     "Campaigns, newest first: the devices swept at several orientations, their runs and state; ?limit"},
    {"POST", "/api/v1/campaigns", Access::write, Run::pool, &Impl::start_campaign,
     "Start a campaign (202): a sweep's fields and \"orientations\": [0, 90, 180, 270] (the order; reversal pairs); "
     "between runs the operator is prompted to remount (kind \"remount\")"},
    {"GET", "/api/v1/campaigns/{id}", Access::read, Run::pool, &Impl::campaign,
     "A campaign: state (running, remount, interrupted, completed, aborted, failed), its runs, the prompt waiting, and per "
     "device the reversals and the misalignment vector"},
    {"POST", "/api/v1/campaigns/{id}/resume", Access::write, Run::pool, &Impl::resume_campaign,
     "Continue a campaign a stop cut off: the run it was in, then the rest"},
    {"POST", "/api/v1/campaigns/{id}/abort", Access::write, Run::pool, &Impl::abort_campaign,
     "End a campaign: its run in progress aborted (every point kept)"},
    {"GET", "/api/v1/prompts/current", Access::read, Run::loop, &Impl::current_prompt, "The operator prompt waiting, if any"},
    {"POST", "/api/v1/prompts/{id}", Access::write, Run::pool, &Impl::answer_prompt,
     "Answer a prompt: {\"action\": \"done\" (take the point) | \"abort\" (stop the run)}"},
    {"GET", "/api/v1/devices", Access::read, Run::pool, &Impl::devices,
     "Devices by serial: ?prefix, after=SERIAL (the cursor: next_after), limit"},
    {"GET", "/api/v1/devices/{serial}/history", Access::read, Run::pool, &Impl::device_history,
     "Every sweep of a device, newest first"},
    {"GET", "/api/v1/devices/{serial}/determinations", Access::read, Run::pool, &Impl::device_determinations,
     "A device's determinations, newest first: each plan's (single, reversal, two_axis) state, quantity with u, U and k, "
     "rule and sweeps; ?limit"},
    {"GET", "/api/v1/determinations/{id}", Access::read, Run::pool, &Impl::determination,
     "A determination: kind, state (pass, fail, no_verdict, pending, review) with its reason, the quantity judged with "
     "u, U, k, the rule and false-accept probability, its sweeps, what it supersedes and what supersedes it"},
    {"POST", "/api/v1/determinations/{id}/review", Access::write, Run::pool, &Impl::review_determination,
     "An engineer's answer to a determination in review: {\"decision\": \"accept\" | \"reject\", \"note\"}; a new "
     "determination supersedes it (201)"},
    {"GET", "/api/v1/devices/{serial}/vector", Access::read, Run::pool, &Impl::device_vector,
     "The misalignment vector (E_x, E_y), its magnitude and direction with their covariance, from the device's latest "
     "consistent reversal pairs at 0/180 and 90/270 deg"},
    {"GET", "/api/v1/devices/{serial}/plots/history.svg", Access::read, Run::pool, &Impl::device_history_plot,
     "A device's E with +-1 u over its sweeps in time order, coloured by verdict, the spec limits; ?estimator (default "
     "the one its latest verdict judged by)"},
    {"GET", "/api/v1/devices/{serial}/certificate", Access::read, Run::pool, &Impl::certificate,
     "A device's certificate as HTML that prints on A4: record, instruments and their calibration, every estimate with "
     "U = k u (GUM), reversal and fixture offset, the verdict and its rule, the fit; ?sweep=ID (default its latest "
     "completed sweep)"},
    {"GET", "/api/v1/devices/{serial}/history.csv", Access::read, Run::pool, &Impl::device_history_csv,
     "A device's history as CSV: E, u(E), A, B, verdict per sweep"},
    {"GET", "/api/v1/lots", Access::read, Run::pool, &Impl::lots,
     "Lots, latest activity first, with their time span, devices, sweeps and yield: ?part, since, until, limit, offset"},
    {"GET", "/api/v1/lots/{lot}", Access::read, Run::pool, &Impl::lot,
     "Lot statistics: per estimator (robust outliers by modified z-score), the spec (yield, Cpk, failures), retests; "
     "?estimator, z, since, until"},
    {"GET", "/api/v1/lots/{lot}/devices.csv", Access::read, Run::pool, &Impl::lot_devices_csv,
     "A lot's export: one row per device (its latest determination): its state, value, u, U, rule, the judged sweep's E, u(E), A, B, time, operator, station"},
    {"GET", "/api/v1/lots/{lot}/plots/histogram.svg", Access::read, Run::pool, &Impl::lot_histogram,
     "A histogram of the lot's judged values (each device's latest determination), the spec limits, the outliers named; "
     "?estimator (default the judging one)"},
    {"GET", "/api/v1/lots/{lot}/devices.json", Access::read, Run::pool, &Impl::lot_devices_json, "The same as JSON"},
    {"GET", "/api/v1/parts/{part}/lots", Access::read, Run::pool, &Impl::part_lots,
     "A part's lots in time order with mean, sd, yield and Cpk of the judging estimator: a control chart"},
    {"GET", "/api/v1/parts/{part}/plots/trend.svg", Access::read, Run::pool, &Impl::part_trend_plot,
     "A control chart of a part: each lot's mean E +- sd in time order, its yield above, the centre line and spec limits; "
     "?since, until"},
    {"GET", "/api/v1/audit", Access::read, Run::pool, &Impl::audit,
     "The audit log, newest first: every state-changing request, its client, outcome and reason; ?since, until, run, "
     "before, limit"},
    {"GET", "/api/v1/events", Access::read, Run::loop, &Impl::event_stream,
     "Server-sent events: state, progress, prompts; each has an id, and Last-Event-ID or ?after=N replays the backlog "
     "after it (503 beyond api.max_event_clients)"},
    {"GET", "/api/v1/openapi.json", Access::open, Run::loop, &Impl::openapi, "This document"},
    {"GET", "/metrics", Access::read, Run::loop, &Impl::metrics,
     "Prometheus metrics (text format 0.0.4): engine state, runs ended by state, points taken, faults by device and kind, "
     "settle times, HTTP requests by route and status, event clients, database size"},
    // The station web page (not JSON): its data comes from the routes above, with the token when they need it.
    {"GET", "/", Access::open, Run::loop, &Impl::web_page, "The station web page: state, drivers, start a sweep, prompts, results"},
    {"GET", "/runs/{id}", Access::open, Run::loop, &Impl::web_page, "The web page of a run"},
    {"GET", "/devices/{serial}", Access::open, Run::loop, &Impl::web_page, "The web page of a device"},
    {"GET", "/lots/{lot}", Access::open, Run::loop, &Impl::web_page, "The web page of a lot"},
    {"GET", "/parts/{part}", Access::open, Run::loop, &Impl::web_page, "The web page of a part"},
    {"GET", "/assets/{name}", Access::open, Run::loop, &Impl::web_asset, "The web page's script and style"},
};

http::Admission Api::Impl::admit(http::Request& rq) {
    bool path_known = false;
    for (const auto& r : kRoutes) {
        if (!http::path_matches(r.path, rq.path, rq.captures)) continue;
        path_known = true;
        if (rq.method != r.method) continue;
        if (auto no = refused(rq, r.access)) {
            count_request(std::string(r.method) + " " + r.path, no->status);
            return {std::move(*no), {}, false};
        }
        return {std::nullopt, [this, &r](const http::Request& q) { return dispatch(r, q); }, r.run == Run::pool};
    }
    if (path_known) {
        auto res = error(405, "method_not_allowed", rq.method + " is not a method of " + rq.path);
        std::string allow;
        std::vector<std::string> caps;
        for (const auto& r : kRoutes)
            if (http::path_matches(r.path, rq.path, caps)) allow += (allow.empty() ? "" : ", ") + std::string(r.method);
        res.headers.emplace_back("Allow", allow);
        count_request("unmatched", 405);
        return {std::move(res), {}, false};
    }
    count_request("unmatched", 404);  // not the path: a scanner's paths would make a metric of each
    return {error(404, "not_found", "no such route: " + rq.path), {}, false};
}

http::Response Api::Impl::openapi(const http::Request&) {
    json paths = json::object();
    for (const auto& r : kRoutes) {
        std::string method = r.method;
        std::transform(method.begin(), method.end(), method.begin(), ::tolower);
        json op = {{"summary", r.summary},
                   {"responses", {{"200", {{"description", "OK"}}}, {"4XX", {{"description", "{\"error\", \"detail\"}"}}}}}};
        if (r.access == Access::write) op["security"] = json::array({{{"bearer", json::array()}}});
        paths[r.path][method] = op;
    }
    return json_reply(200, {{"openapi", "3.0.3"},
                            {"info", {{"title", "tiltbench"}, {"version", "1"}}},
                            {"components", {{"securitySchemes", {{"bearer", {{"type", "http"}, {"scheme", "bearer"}}}}}}},
                            {"paths", paths}});
}

Api::Api(const config::Station& station, Engine& engine, Bench& bench, std::string database_path, std::string token,
         std::string version)
    : impl_(std::make_unique<Impl>(station, engine, bench, std::move(database_path), std::move(token), std::move(version))) {
    if (auto* f = dynamic_cast<drv::PromptFixture*>(bench.fixture.get())) f->attach(bench.inclinometer.get(), impl_.get());
    engine.on_progress([impl = impl_.get()](const Progress& p) { impl->emit("progress", mappers::progress(p)); });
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

std::string Api::busy_reason() const {
    if (const auto c = impl_->campaigns.active()) return "campaign " + std::to_string(*c) + " is running";
    return impl_->engine.busy_reason();
}

void Api::post_to_loop(std::function<void()> f) { impl_->server.post_to_loop(std::move(f)); }
void Api::replicating(const central::Replicator* replicator) { impl_->replicator = replicator; }

std::vector<std::string> Api::routes() {
    std::vector<std::string> out;
    for (const auto& r : Impl::kRoutes) out.push_back(std::string(r.method) + " " + r.path);
    return out;
}

std::string load_or_create_token(const std::string& path) {
    constexpr std::size_t kMinTokenChars = 16, kMaxTokenChars = 4096;
    struct stat st {};
    if (::stat(path.c_str(), &st) == 0) {
        if (!S_ISREG(st.st_mode))
            throw std::runtime_error("token file " + path + " is not a regular file (a directory, a device, ...): "
                                     "give the path of a file, or remove it and one is made");
        // Like ssh with its keys: a token others can read is no secret.
        if (st.st_mode & (S_IROTH | S_IWOTH | S_IWGRP)) {
            char mode[8];
            std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
            throw std::runtime_error("token file " + path + " has mode " + mode +
                                     ": others can read or change it; chmod 600 " + path + " (or 640 for a group)");
        }
        std::ifstream in(path);
        std::string t;
        if (!in || !std::getline(in, t)) throw std::runtime_error("token file " + path + " cannot be read or is empty");
        while (!t.empty() && std::isspace(static_cast<unsigned char>(t.back()))) t.pop_back();
        std::size_t lead = 0;
        while (lead < t.size() && std::isspace(static_cast<unsigned char>(t[lead]))) ++lead;
        t.erase(0, lead);
        for (std::size_t i = 0; i < t.size(); ++i) {
            const auto c = static_cast<unsigned char>(t[i]);
            if (c < 0x21 || c > 0x7E)
                throw std::runtime_error("token file " + path + ": character " + std::to_string(i + 1) +
                                         " of the token is not printable ASCII (a token is one word of 16 to 4096 "
                                         "visible characters)");
        }
        if (t.size() < kMinTokenChars || t.size() > kMaxTokenChars)
            throw std::runtime_error("token file " + path + " holds a token of " + std::to_string(t.size()) +
                                     " characters; it needs 16 to 4096 visible characters");
        return t;
    }
    std::random_device rd;
    static const char* hex = "0123456789abcdef";
    std::string t;
    for (int i = 0; i < 32; ++i) {
        const unsigned b = rd() & 0xFF;
        t += hex[b >> 4];
        t += hex[b & 0xF];
    }
    const mode_t old = ::umask(077);
    std::ofstream out(path);
    ::umask(old);
    if (!out) throw std::runtime_error("cannot create the token file " + path + ": " + std::strerror(errno));
    out << t << "\n";
    out.close();
    ::chmod(path.c_str(), 0600);
    return t;
}

}  // namespace tiltbench::daemon
