// REST routes. (httplib.h pulls in <resolv.h>: no Eigen in this file.)
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/api.hpp"

#include <httplib.h>
#include <sys/stat.h>

#include <cctype>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/drivers/json_reader.hpp"
#include "tiltbench/drivers/prompt.hpp"

namespace tiltbench::daemon {

using nlohmann::json;

namespace {

using requests::kDefaultPageLimit;
using requests::kMaxPageLimit;
constexpr std::size_t kEventBacklog = 4096;  // a whole paper-profile run (~5 events a point) replays
constexpr int kWorkerThreads = 8;

struct Route {
    const char* method;
    const char* path;  // OpenAPI form
    const char* summary;
};
const Route kRoutes[] = {
    {"GET", "/api/v1/health", "Liveness and version"},
    {"GET", "/api/v1/station", "Drivers, their state, the engine state"},
    {"POST", "/api/v1/sweeps", "Start a sweep of up to 8 devices (202; 409 while another runs)"},
    {"GET", "/api/v1/sweeps/{id}", "A run: state, progress, points so far, estimates, verdicts"},
    {"GET", "/api/v1/sweeps/{id}/points.csv", "Every raw point of a run as CSV"},
    {"POST", "/api/v1/sweeps/{id}/pause", "Pause after the current point"},
    {"POST", "/api/v1/sweeps/{id}/resume", "Resume a paused or interrupted run"},
    {"POST", "/api/v1/sweeps/{id}/abort", "Abort: stop the fixture, keep every point"},
    {"POST", "/api/v1/sweeps/{id}/analyse", "Analyse again the sweeps whose points are all in but whose estimates are not"},
    {"GET", "/api/v1/prompts/current", "The operator prompt waiting, if any"},
    {"POST", "/api/v1/prompts/{id}", "Answer a prompt: {\"action\": \"done\" (take the point) | \"abort\" (stop the run)}"},
    {"GET", "/api/v1/devices/{serial}/history", "Every sweep of a device, newest first"},
    {"GET", "/api/v1/lots", "Lots with counts and last activity"},
    {"GET", "/api/v1/lots/{lot}", "Lot statistics per estimator"},
    {"GET", "/api/v1/events", "Server-sent events: state, progress, prompts; each has an id, and Last-Event-ID or ?after=N replays the backlog after it"},
    {"GET", "/api/v1/openapi.json", "This document"},
};

void reply(httplib::Response& res, int status, const json& body) {
    res.status = status;
    res.set_content(json_text(body), "application/json");
}
void error(httplib::Response& res, int status, const std::string& code, const std::string& detail) {
    reply(res, status, {{"error", code}, {"detail", detail}});
}

json opt(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }

json estimate_row_json(const db::EstimateRow& e) {
    json j = {{"estimator", e.estimator}, {"ok", e.ok}, {"misalignment_deg", opt(e.misalignment_deg)},
              {"uncertainty_deg", opt(e.uncertainty_deg)}};
    if (!e.result_json.empty()) j["result"] = json::parse(e.result_json, nullptr, false);
    return j;
}

json verdict_json(const std::optional<db::Verdict>& v) {
    if (!v) return nullptr;
    return {{"pass", v->pass}, {"limit_deg", v->limit_deg}, {"estimator", v->estimator},
            {"misalignment_deg", opt(v->misalignment_deg)}};
}

json progress_json(const Progress& p) {
    return {{"state", to_string(p.state)}, {"run_id", p.run_id},       {"sweep_ids", p.sweep_ids},
            {"devices", p.devices},        {"profile", p.profile},     {"point", p.point},
            {"points_total", p.points_total}, {"target_deg", p.target_deg}, {"angle_deg", p.angle_deg},
            {"reason", p.reason},          {"elapsed_s", p.now_s - p.started_s}};
}

bool constant_time_equal(const std::string& a, const std::string& b) {
    if (a.size() != b.size()) return false;
    unsigned char d = 0;
    for (std::size_t i = 0; i < a.size(); ++i) d |= static_cast<unsigned char>(a[i] ^ b[i]);
    return d == 0;
}

}  // namespace

struct Api::Impl final : drv::PromptListener {
    const config::Station& station;
    Engine& engine;
    Bench& bench;
    std::string db_path, token, version;
    httplib::Server svr;

    std::mutex store_mu;
    std::unique_ptr<db::Store> store;  // the API's own connection (WAL: readers beside the engine)

    // Events for /events: a numbered backlog and a condition variable.
    std::mutex ev_mu;
    std::condition_variable ev_cv;
    std::deque<std::pair<std::uint64_t, std::string>> events;
    std::uint64_t next_event = 1;
    bool stopping = false;

    std::mutex prompt_mu;
    std::optional<drv::Prompt> prompt;
    double prompt_angle = 0;

    Impl(const config::Station& s, Engine& e, Bench& b, std::string path, std::string tok, std::string ver)
        : station(s), engine(e), bench(b), db_path(std::move(path)), token(std::move(tok)), version(std::move(ver)) {
        store = std::make_unique<db::Store>(db::Store::open(db_path));
    }

    void emit(const std::string& type, const json& data) {
        {
            std::lock_guard<std::mutex> lock(ev_mu);
            const auto n = next_event++;
            events.emplace_back(n, "id: " + std::to_string(n) + "\nevent: " + type + "\ndata: " + json_text(data) + "\n\n");
            while (events.size() > kEventBacklog) events.pop_front();
        }
        ev_cv.notify_all();
    }

    void prompt_opened(const drv::Prompt& p) override {
        {
            std::lock_guard<std::mutex> lock(prompt_mu);
            prompt = p;
        }
        emit("prompt", prompt_json(p, std::nullopt));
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
    static json prompt_json(const drv::Prompt& p, std::optional<double> angle) {
        json j = {{"id", p.id}, {"text", p.text}, {"target_deg", p.target_deg}, {"tolerance_deg", p.tolerance_deg},
                  {"settle_s", p.settle_s}};
        if (angle) j["angle_deg"] = *angle;
        return j;
    }

    bool authorised(const httplib::Request& req, httplib::Response& res, bool mutating) {
        if (!mutating && station.api.open_reads) return true;
        const auto h = req.get_header_value("Authorization");
        const std::string prefix = "Bearer ";
        if (h.rfind(prefix, 0) == 0 && constant_time_equal(h.substr(prefix.size()), token)) return true;
        error(res, 401, "unauthorized",
              h.empty() ? "this request needs Authorization: Bearer <token> (the token file of the service)"
                        : "the token is wrong");
        return false;
    }

    static bool id_of(const std::string& s, std::int64_t& id) {
        const auto v = requests::id_of(s);
        if (v) id = *v;
        return v.has_value();
    }

    static requests::Query query_of(const httplib::Request& req) {
        return [&req](const std::string& key) -> std::optional<std::string> {
            if (!req.has_param(key.c_str())) return std::nullopt;
            return req.get_param_value(key.c_str());
        };
    }

    static bool page_of(const httplib::Request& req, httplib::Response& res, db::Page& page) {
        const auto p = requests::page(query_of(req));
        if (!p.value) {
            error(res, 400, p.code, p.error);
            return false;
        }
        page = *p.value;
        return true;
    }

    void engine_error(httplib::Response& res, const EngineError& e) {
        switch (e.code()) {
            case EngineError::Code::busy: return error(res, 409, "busy", e.what());
            case EngineError::Code::not_found: return error(res, 404, "not_found", e.what());
            case EngineError::Code::not_paused: return error(res, 409, "conflict", e.what());
            case EngineError::Code::bad_request: return error(res, 400, "bad_request", e.what());
            case EngineError::Code::unavailable: return error(res, 503, "storage_unavailable", e.what());
        }
    }

    json run_json(std::int64_t run_id) {
        std::lock_guard<std::mutex> lock(store_mu);
        const auto sweeps = store->sweeps_of_run(run_id);
        json out = {{"id", run_id}, {"sweeps", json::array()}};
        const auto p = engine.progress();
        std::string state = stored_run_state(sweeps);
        if (p.run_id == run_id) {
            state = to_string(p.state);
            out["progress"] = progress_json(p);
        }
        out["state"] = state;
        out["profile"] = sweeps.front().profile;
        out["operator"] = sweeps.front().operator_name;
        out["config_hash"] = sweeps.front().config_hash;
        for (const auto& s : sweeps) {
            json e = json::array();
            for (const auto& r : store->estimates(s.id)) e.push_back(estimate_row_json(r));
            std::optional<db::Verdict> verdict;
            for (const auto& h : store->device_history(s.serial, {kMaxPageLimit, 0}))
                if (h.sweep.id == s.id) verdict = h.verdict;
            out["sweeps"].push_back({{"id", s.id},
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
                                     {"verdict", verdict_json(verdict)}});
        }
        return out;
    }

    void routes_setup() {
        svr.set_payload_max_length(station.api.max_body_bytes);
        svr.set_tcp_nodelay(true);  // else small answers wait out the peer's delayed ACK (40 ms)
        svr.new_task_queue = [] { return new httplib::ThreadPool(kWorkerThreads); };
        svr.set_error_handler([](const httplib::Request&, httplib::Response& res) {
            if (!res.body.empty()) return;
            if (res.status == 413) return error(res, 413, "too_large", "the request body is larger than the limit");
            if (res.status == 404) return error(res, 404, "not_found", "no such route");
            error(res, res.status, "error", "request refused");
        });
        svr.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
            std::string what = "internal error";
            try {
                std::rethrow_exception(ep);
            } catch (const db::StoreError& e) {
                if (e.is_storage_fault()) return error(res, 503, "storage_unavailable", e.what());
                what = e.what();
            } catch (const std::exception& e) {
                what = e.what();
            } catch (...) {
            }
            error(res, 500, "internal", what);
        });

        svr.Get("/api/v1/health", [this](const httplib::Request&, httplib::Response& res) {
            std::uint64_t last_event;
            {
                std::lock_guard<std::mutex> lock(ev_mu);
                last_event = next_event - 1;
            }
            reply(res, 200, {{"status", "ok"}, {"version", version}, {"state", to_string(engine.progress().state)},
                             {"last_event_id", last_event}});
        });

        svr.Get("/api/v1/station", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            json drivers = json::array();
            const std::pair<const char*, drv::Device*> devs[] = {
                {"fixture", bench.fixture.get()}, {"inclinometer", bench.inclinometer.get()}, {"accelerometer", bench.accelerometer.get()}};
            for (const auto& [role, d] : devs) {
                const auto info = d->describe();
                drivers.push_back({{"role", role}, {"type", info.type}, {"make", info.make}, {"model", info.model},
                                   {"address", info.address}, {"connected", d->is_open()}});
            }
            const auto p = engine.progress();
            reply(res, 200, {{"name", station.name}, {"fixture", station.fixture_name}, {"drivers", drivers},
                             {"duts", station.duts.size()}, {"state", to_string(p.state)}, {"last_error", p.reason},
                             {"progress", progress_json(p)}});
        });

        svr.Post("/api/v1/sweeps", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, true)) return;
            const auto parsed = requests::sweep_request(req.body);
            if (!parsed.value) return error(res, 400, parsed.code, parsed.error);
            const SweepRequest& rq = *parsed.value;
            try {
                std::lock_guard<std::mutex> lock(store_mu);  // start() writes through the engine's store
                const auto id = engine.start(rq);
                res.set_header("Location", "/api/v1/sweeps/" + std::to_string(id));
                reply(res, 202, {{"id", id}, {"state", to_string(engine.progress().state)}});
            } catch (const EngineError& e) {
                engine_error(res, e);
            }
        });

        svr.Get(R"(/api/v1/sweeps/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            std::int64_t id = 0;
            if (!id_of(req.matches[1], id)) return error(res, 400, "bad_request", "a sweep id is a whole number");
            try {
                reply(res, 200, run_json(id));
            } catch (const db::NotFound& e) {
                error(res, 404, "not_found", e.what());
            }
        });

        svr.Get(R"(/api/v1/sweeps/([^/]+)/points\.csv)", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            std::int64_t id = 0;
            if (!id_of(req.matches[1], id)) return error(res, 400, "bad_request", "a sweep id is a whole number");
            try {
                std::lock_guard<std::mutex> lock(store_mu);
                const auto sweeps = store->sweeps_of_run(id);
                std::vector<std::vector<db::PointRow>> pts;
                std::ostringstream csv;
                csv << "# tiltbench run " << id << ", profile " << sweeps.front().profile << "\n";
                csv << "seq,target_deg,angle_deg,angle_deg_std";
                for (const auto& s : sweeps) {
                    pts.push_back(store->points(s.id));
                    csv << "," << s.channel << "_v," << s.channel << "_v_std," << s.channel << "_v_n";
                }
                csv << "\n";
                csv.precision(9);
                for (std::size_t k = 0; !pts.empty() && k < pts[0].size(); ++k) {
                    const auto& p0 = pts[0][k];
                    csv << p0.seq << "," << p0.target_deg << "," << p0.angle_deg << "," << p0.angle_std_deg;
                    for (const auto& col : pts) {
                        if (k < col.size()) csv << "," << col[k].output_v << "," << col[k].output_std_v << "," << col[k].samples;
                        else csv << ",,,";
                    }
                    csv << "\n";
                }
                res.set_content(csv.str(), "text/csv");
            } catch (const db::NotFound& e) {
                error(res, 404, "not_found", e.what());
            }
        });

        svr.Post(R"(/api/v1/sweeps/([^/]+)/(pause|resume|abort|analyse))", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, true)) return;
            std::int64_t id = 0;
            if (!id_of(req.matches[1], id)) return error(res, 400, "bad_request", "a sweep id is a whole number");
            const std::string action = req.matches[2];
            try {
                const auto p = engine.progress();
                const bool live = p.run_id == id && p.state != State::completed && p.state != State::failed &&
                                  p.state != State::aborted && p.state != State::interrupted;
                if (action == "resume" && live) {
                    engine.resume();
                } else if (action == "resume" || action == "analyse") {
                    if (live) return error(res, 409, "conflict", "run " + std::to_string(id) + " is " + to_string(p.state));
                    std::lock_guard<std::mutex> lock(store_mu);
                    if (action == "resume") engine.resume_interrupted(id);
                    else engine.analyse_run(id);
                } else if (!live) {
                    return error(res, 409, "conflict", "run " + std::to_string(id) + " is not in progress");
                } else if (action == "pause") {
                    engine.pause();
                } else {
                    engine.abort();
                }
                reply(res, 200, {{"id", id}, {"state", to_string(engine.progress().state)}});
            } catch (const EngineError& e) {
                engine_error(res, e);
            }
        });

        svr.Get("/api/v1/prompts/current", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            std::lock_guard<std::mutex> lock(prompt_mu);
            if (!prompt) return error(res, 404, "no_prompt", "no prompt is waiting");
            reply(res, 200, prompt_json(*prompt, prompt_angle));
        });

        svr.Post(R"(/api/v1/prompts/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, true)) return;
            std::int64_t id = 0;
            if (!id_of(req.matches[1], id)) return error(res, 400, "bad_request", "a prompt id is a whole number");
            const auto parsed = requests::prompt_action(req.body);
            if (!parsed.value) return error(res, 400, parsed.code, parsed.error);
            const std::string& action = *parsed.value;
            auto* fixture = dynamic_cast<drv::PromptFixture*>(bench.fixture.get());
            if (!fixture) return error(res, 409, "conflict", "this station's fixture is not operated by prompts");
            const auto uid = static_cast<std::uint64_t>(id);
            const auto open = fixture->current();
            if (!open || open->id != uid) return error(res, 404, "not_found", "prompt " + std::to_string(id) + " is not the one waiting");
            if (action == "abort") {
                // The operator gave up at the prompt: the run stops (every point kept), not a fault to retry.
                try {
                    engine.abort("aborted by the operator at prompt " + std::to_string(id) + " (" + open->text + ")");
                } catch (const EngineError&) {
                }
                fixture->abort(uid);
            } else if (!fixture->confirm(uid)) {
                return error(res, 404, "not_found", "prompt " + std::to_string(id) + " is not the one waiting");
            }
            reply(res, 200, {{"id", id}, {"action", action}});
        });

        svr.Get(R"(/api/v1/devices/([^/]+)/history)", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            db::Page page{kDefaultPageLimit, 0};
            if (!page_of(req, res, page)) return;
            try {
                std::lock_guard<std::mutex> lock(store_mu);
                json list = json::array();
                for (const auto& h : store->device_history(req.matches[1], page)) {
                    json e = json::array();
                    for (const auto& r : h.estimates) e.push_back(estimate_row_json(r));
                    list.push_back({{"sweep_id", h.sweep.id},
                                    {"run_id", h.sweep.run_id},
                                    {"status", h.sweep.status},
                                    {"started_utc", h.sweep.started_utc},
                                    {"station", h.sweep.station},
                                    {"orientation_deg", h.sweep.orientation_deg},
                                    {"lot", h.lot ? json(*h.lot) : json(nullptr)},
                                    {"estimates", e},
                                    {"verdict", verdict_json(h.verdict)}});
                }
                reply(res, 200, {{"serial", std::string(req.matches[1])}, {"limit", page.limit}, {"offset", page.offset}, {"sweeps", list}});
            } catch (const db::NotFound& e) {
                error(res, 404, "not_found", e.what());
            }
        });

        svr.Get("/api/v1/lots", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            db::Page page{kDefaultPageLimit, 0};
            if (!page_of(req, res, page)) return;
            std::lock_guard<std::mutex> lock(store_mu);
            json list = json::array();
            for (const auto& l : store->lots(page))
                list.push_back({{"lot", l.name}, {"part_number", l.part_number}, {"devices", l.devices}, {"sweeps", l.sweeps},
                                {"created_utc", l.created_utc}, {"last_activity_utc", l.last_activity_utc}});
            reply(res, 200, {{"lots", list}, {"limit", page.limit}, {"offset", page.offset}});
        });

        svr.Get(R"(/api/v1/lots/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            const auto q = requests::lot_query(query_of(req));
            if (!q.value) return error(res, 400, q.code, q.error);
            const auto& names = q.value->estimators;
            const double k = q.value->outlier_k;
            const db::DateRange& range = q.value->range;
            try {
                std::lock_guard<std::mutex> lock(store_mu);
                json stats = json::object();
                for (const auto& n : names) {
                    const auto s = store->lot_statistics(req.matches[1], n, k, range);
                    json outliers = json::array();
                    for (const auto& [serial, e] : s.outliers) outliers.push_back({{"serial", serial}, {"misalignment_deg", e}});
                    stats[n] = {{"devices", s.devices}, {"mean_deg", s.mean_deg}, {"stddev_deg", s.stddev_deg},
                                {"mean_abs_deg", s.mean_abs_deg}, {"median_deg", s.median_deg}, {"min_deg", s.min_deg},
                                {"max_deg", s.max_deg}, {"judged", s.judged}, {"passed", s.passed},
                                {"yield", s.yield ? json(*s.yield) : json(nullptr)}, {"outlier_k", s.outlier_k},
                                {"outliers", outliers}};
                }
                reply(res, 200, {{"lot", std::string(req.matches[1])}, {"from_utc", range.from_utc}, {"to_utc", range.to_utc},
                                 {"estimators", stats}});
            } catch (const db::NotFound& e) {
                error(res, 404, "not_found", e.what());
            }
        });

        svr.Get("/api/v1/events", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, false)) return;
            // From the next event, or replayed from the backlog after the one a
            // client saw last (Last-Event-ID on a reconnect, ?after=N from a
            // GET /health taken before it started a run): nothing falls between.
            std::optional<std::int64_t> after;
            const std::string seen = req.has_header("Last-Event-ID") ? req.get_header_value("Last-Event-ID")
                                     : req.has_param("after")      ? req.get_param_value("after")
                                                                   : "";
            if (!seen.empty()) {
                after = requests::id_of(seen);
                if (!after) return error(res, 400, "bad_request", "Last-Event-ID (or after) must be an event id, a whole number");
            }
            std::uint64_t from;
            {
                std::lock_guard<std::mutex> lock(ev_mu);
                from = after ? std::min<std::uint64_t>(static_cast<std::uint64_t>(*after) + 1, next_event) : next_event;
            }
            res.set_header("Cache-Control", "no-cache");
            res.set_chunked_content_provider("text/event-stream", [this, from](std::size_t, httplib::DataSink& sink) mutable {
                std::unique_lock<std::mutex> lock(ev_mu);
                ev_cv.wait_for(lock, std::chrono::seconds(1), [&] { return stopping || next_event > from; });
                if (stopping) return false;
                std::string out;
                for (const auto& [n, text] : events)
                    if (n >= from) out += text;
                from = next_event;
                lock.unlock();
                if (out.empty()) out = ": keep-alive\n\n";
                return sink.write(out.data(), out.size());
            });
        });

        svr.Get("/api/v1/openapi.json", [](const httplib::Request&, httplib::Response& res) {
            json paths = json::object();
            for (const auto& r : kRoutes) {
                std::string method = r.method;
                std::transform(method.begin(), method.end(), method.begin(), ::tolower);
                json op = {{"summary", r.summary}, {"responses", {{"200", {{"description", "OK"}}}, {"4XX", {{"description", "{\"error\", \"detail\"}"}}}}}};
                if (std::string(r.method) == "POST") op["security"] = json::array({{{"bearer", json::array()}}});
                paths[r.path][method] = op;
            }
            reply(res, 200, {{"openapi", "3.0.3"},
                             {"info", {{"title", "tiltbench"}, {"version", "1"}}},
                             {"components", {{"securitySchemes", {{"bearer", {{"type", "http"}, {"scheme", "bearer"}}}}}}},
                             {"paths", paths}});
        });
    }
};

Api::Api(const config::Station& station, Engine& engine, Bench& bench, std::string database_path, std::string token,
         std::string version)
    : impl_(std::make_unique<Impl>(station, engine, bench, std::move(database_path), std::move(token), std::move(version))) {
    impl_->routes_setup();
    if (auto* f = dynamic_cast<drv::PromptFixture*>(bench.fixture.get())) f->attach(bench.inclinometer.get(), impl_.get());
    engine.on_progress([impl = impl_.get()](const Progress& p) { impl->emit("progress", progress_json(p)); });
}

Api::~Api() {
    stop();
    impl_->engine.on_progress(nullptr);
}

int Api::bind(const std::string& address, int port, std::string& err) {
    const int bound = port == 0 ? impl_->svr.bind_to_any_port(address) : (impl_->svr.bind_to_port(address, port) ? port : -1);
    if (bound < 0) err = "cannot listen on " + address + ":" + std::to_string(port) + " (in use, or not an address of this machine)";
    return bound;
}

void Api::serve() { impl_->svr.listen_after_bind(); }

void Api::stop() {
    {
        std::lock_guard<std::mutex> lock(impl_->ev_mu);
        impl_->stopping = true;
    }
    impl_->ev_cv.notify_all();
    impl_->svr.stop();
}

std::vector<std::string> Api::routes() {
    std::vector<std::string> out;
    for (const auto& r : kRoutes) out.push_back(std::string(r.method) + " " + r.path);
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
