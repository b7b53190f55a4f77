// REST routes. (httplib.h pulls in <resolv.h>: no Eigen in this file.)
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/api.hpp"

#include <httplib.h>
#include <sys/stat.h>

#include <condition_variable>
#include <deque>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/drivers/json_reader.hpp"
#include "tiltbench/drivers/prompt.hpp"

namespace tiltbench::daemon {

using nlohmann::json;

namespace {

constexpr int kDefaultPageLimit = 50, kMaxPageLimit = 1000;
constexpr std::size_t kEventBacklog = 256;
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
    {"GET", "/api/v1/prompts/current", "The operator prompt waiting, if any"},
    {"POST", "/api/v1/prompts/{id}", "Answer a prompt: {\"action\": \"done\" (take the point) | \"abort\" (stop the run)}"},
    {"GET", "/api/v1/devices/{serial}/history", "Every sweep of a device, newest first"},
    {"GET", "/api/v1/lots", "Lots with counts and last activity"},
    {"GET", "/api/v1/lots/{lot}", "Lot statistics per estimator"},
    {"GET", "/api/v1/events", "Server-sent events: state, progress, prompts"},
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
            events.emplace_back(next_event++, "event: " + type + "\ndata: " + json_text(data) + "\n\n");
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

    // Parse a JSON object body; false (with the 400 sent) when it is not one.
    bool body(const httplib::Request& req, httplib::Response& res, json& out) {
        out = json::parse(req.body, nullptr, false);
        if (out.is_discarded()) {
            error(res, 400, "malformed_json", "the request body is not valid JSON");
            return false;
        }
        if (!out.is_object()) {
            error(res, 400, "bad_request", "the request body must be a JSON object");
            return false;
        }
        return true;
    }

    static bool id_of(const std::string& s, std::int64_t& id) {
        if (s.empty() || s.size() > 18 || s.find_first_not_of("0123456789") != std::string::npos) return false;
        id = std::stoll(s);
        return true;
    }

    static bool page_of(const httplib::Request& req, httplib::Response& res, db::Page& page) {
        for (const char* key : {"limit", "offset"}) {
            if (!req.has_param(key)) continue;
            const auto v = req.get_param_value(key);
            std::int64_t n = 0;
            if (!id_of(v, n) || (std::string(key) == "limit" && (n < 1 || n > kMaxPageLimit))) {
                error(res, 400, "bad_request", std::string(key) + " must be a whole number" +
                                                   (std::string(key) == "limit" ? " from 1 to 1000" : " >= 0"));
                return false;
            }
            (std::string(key) == "limit" ? page.limit : page.offset) = static_cast<int>(n);
        }
        return true;
    }

    void engine_error(httplib::Response& res, const EngineError& e) {
        switch (e.code()) {
            case EngineError::Code::busy: return error(res, 409, "busy", e.what());
            case EngineError::Code::not_found: return error(res, 404, "not_found", e.what());
            case EngineError::Code::not_paused: return error(res, 409, "conflict", e.what());
            case EngineError::Code::bad_request: return error(res, 400, "bad_request", e.what());
        }
    }

    json run_json(std::int64_t run_id) {
        std::lock_guard<std::mutex> lock(store_mu);
        const auto sweeps = store->sweeps_of_run(run_id);
        json out = {{"id", run_id}, {"sweeps", json::array()}};
        const auto p = engine.progress();
        std::string state = sweeps.front().status;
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
                                     {"points", store->last_point_seq(s.id) + 1},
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
            } catch (const std::exception& e) {
                what = e.what();
            } catch (...) {
            }
            error(res, 500, "internal", what);
        });

        svr.Get("/api/v1/health", [this](const httplib::Request&, httplib::Response& res) {
            reply(res, 200, {{"status", "ok"}, {"version", version}, {"state", to_string(engine.progress().state)}});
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
            json j;
            if (!body(req, res, j)) return;
            std::vector<std::string> errors;
            tiltbench::json::ObjectReader r(j, "", errors);
            SweepRequest rq;
            if (const auto* devices = r.array("devices", true))
                for (std::size_t i = 0; i < devices->size(); ++i) {
                    if (!(*devices)[i].is_string()) errors.push_back("devices[" + std::to_string(i) + "]: must be a string");
                    else rq.devices.push_back((*devices)[i].get<std::string>());
                }
            rq.lot = r.string("lot", true);
            rq.part_number = r.string("part_number", true);
            rq.profile = r.string("profile", false);
            rq.operator_name = r.string("operator", false);
            rq.orientation_deg = static_cast<int>(r.integer_in("orientation", false, 0, 0, 270));
            if (j.contains("partner")) rq.partner_run = r.integer_in("partner", false, 0, 1, 1LL << 53);
            r.reject_unknown();
            if (!errors.empty()) {
                std::string all;
                for (const auto& e : errors) all += (all.empty() ? "" : "; ") + e;
                return error(res, 400, "bad_request", all);
            }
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

        svr.Post(R"(/api/v1/sweeps/([^/]+)/(pause|resume|abort))", [this](const httplib::Request& req, httplib::Response& res) {
            if (!authorised(req, res, true)) return;
            std::int64_t id = 0;
            if (!id_of(req.matches[1], id)) return error(res, 400, "bad_request", "a sweep id is a whole number");
            const std::string action = req.matches[2];
            try {
                const auto p = engine.progress();
                if (p.run_id != id) {
                    if (action != "resume") return error(res, 409, "conflict", "run " + std::to_string(id) + " is not in progress");
                    std::lock_guard<std::mutex> lock(store_mu);
                    engine.resume_interrupted(id);
                } else if (action == "pause") {
                    engine.pause();
                } else if (action == "resume") {
                    engine.resume();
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
            json j;
            if (!body(req, res, j)) return;
            std::vector<std::string> errors;
            tiltbench::json::ObjectReader r(j, "", errors);
            const auto action = r.choice("action", true, "", {"done", "abort"});
            r.reject_unknown();
            if (!errors.empty()) return error(res, 400, "bad_request", errors.front());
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
            const std::vector<std::string> all = {"sine_fit", "harmonic_fit", "analytical_fit", "differential", "reciprocal_differential"};
            std::vector<std::string> names = all;
            if (req.has_param("estimator")) {
                const auto e = req.get_param_value("estimator");
                if (std::find(all.begin(), all.end(), e) == all.end())
                    return error(res, 400, "bad_request", "unknown estimator '" + e + "'");
                names = {e};
            }
            double k = 3.0;
            if (req.has_param("k")) {
                try {
                    k = std::stod(req.get_param_value("k"));
                } catch (...) {
                    k = -1;
                }
                if (!(k > 0 && k < 100)) return error(res, 400, "bad_request", "k must be a number in (0, 100)");
            }
            db::DateRange range{req.get_param_value("from"), req.get_param_value("to")};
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
            std::uint64_t from;
            {
                std::lock_guard<std::mutex> lock(ev_mu);
                from = next_event;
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
    std::ifstream in(path);
    if (in) {
        std::string t;
        std::getline(in, t);
        while (!t.empty() && (t.back() == '\r' || t.back() == ' ')) t.pop_back();
        if (t.size() < 16) throw std::runtime_error("token file " + path + " holds fewer than 16 characters");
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
