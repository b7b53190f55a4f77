// The lab's read API (central_api.hpp): one route table, the station's read
// routes answered from PostgreSQL through central::Lab, with the station's
// JSON shapes (mappers.hpp). A connection per worker, opened when first
// needed and again after the database went away.
#include "tiltbench/daemon/central_api.hpp"

#include <algorithm>
#include <condition_variable>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>

#include "certificate.hpp"
#include "figures.hpp"
#include "http.hpp"
#include "web_page.hpp"
#include "mappers.hpp"
#include "server.hpp"
#include "tiltbench/central/central.hpp"
#include "tiltbench/central/lab.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/web/assets.hpp"

namespace tiltbench::daemon {

using nlohmann::json;
using http::error;
using http::json_reply;

namespace {

constexpr int kWorkers = 2;  // the server's pool, and as many lab database connections

// The connections, one a worker: a lease is one thread's while it answers.
class Pool {
public:
    Pool(const CentralSettings& s, int n) : s_(s), free_(static_cast<std::size_t>(n)) {}
    class Lease {
    public:
        Lease(Pool& p, std::optional<central::Connection> c) : p_(p), c_(std::move(c)) {}
        ~Lease() { p_.give_back(std::move(c_)); }
        Lease(const Lease&) = delete;
        Lease& operator=(const Lease&) = delete;
        central::Connection& get() {
            if (!c_ || !c_->ok()) {
                c_.reset();
                c_.emplace(central::Connection::open(p_.s_.conninfo, p_.s_.timeout_s));
                // A lab database no station has sent to yet is made, not refused; one newer than this software is.
                if (central::schema_version(*c_) != central::kLatestCentralSchema) central::migrate(*c_);
            }
            return *c_;
        }
        void drop() { c_.reset(); }

    private:
        Pool& p_;
        std::optional<central::Connection> c_;
    };
    Lease lease() {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return !free_.empty(); });
        auto c = std::move(free_.back());
        free_.pop_back();
        return Lease(*this, std::move(c));
    }

private:
    void give_back(std::optional<central::Connection> c) {
        {
            std::lock_guard<std::mutex> lock(mu_);
            free_.push_back(std::move(c));
        }
        cv_.notify_one();
    }
    const CentralSettings& s_;
    std::mutex mu_;
    std::condition_variable cv_;
    std::vector<std::optional<central::Connection>> free_;
};

// The station routes that change something or need the bench: refused here
// with what to do instead (the path as the station's route table has it).
constexpr const char* kStationOnly[] = {
    "/api/v1/sweeps", "/api/v1/sweeps/{id}/pause", "/api/v1/sweeps/{id}/resume", "/api/v1/sweeps/{id}/abort",
    "/api/v1/sweeps/{id}/analyse", "/api/v1/campaigns", "/api/v1/campaigns/{id}", "/api/v1/campaigns/{id}/resume",
    "/api/v1/campaigns/{id}/abort", "/api/v1/prompts/current", "/api/v1/prompts/{id}", "/api/v1/fixture", "/api/v1/events"};

}  // namespace

struct CentralApi::Impl {
    CentralSettings settings;
    Pool pool;

    using Handler = http::Response (Impl::*)(central::Lab&, const http::Request&);
    using Plain = http::Response (Impl::*)(const http::Request&);  // answered without the database, open
    struct Route {
        const char* method;
        const char* path;
        Handler handle;  // nullptr: `plain` answers
        const char* summary;
        Plain plain = nullptr;
    };
    static const Route kRoutes[];

    http::Server server;  // last: stopped and gone before the rest

    explicit Impl(CentralSettings s)
        : settings(std::move(s)), pool(settings, kWorkers), server(limits(), [this](http::Request& rq) { return admit(rq); }) {}

    static http::Limits limits() {
        http::Limits l;
        l.worker_threads = kWorkers;
        return l;
    }

    std::optional<http::Response> refused(const http::Request& rq) const {
        if (settings.token.empty()) return std::nullopt;
        const auto h = rq.header("Authorization").value_or("");
        if (http::bearer_matches(h, settings.token)) return std::nullopt;
        return error(401, "unauthorized",
                     h.empty() ? "this request needs Authorization: Bearer <token> (the central service's token file)"
                               : "the token is wrong");
    }

    http::Admission admit(http::Request& rq);

    http::Response dispatch(const Route& r, const http::Request& rq) {
        if (!r.handle) return (this->*r.plain)(rq);
        auto lease = pool.lease();
        try {
            central::Lab lab(lease.get());
            return (this->*r.handle)(lab, rq);
        } catch (const db::NotFound& e) {
            return error(404, "not_found", e.what());
        } catch (const central::PgError& e) {
            lease.drop();  // a connection in doubt is not used again
            return error(503, "lab_database_unavailable", e.what());
        } catch (const std::exception& e) {
            return error(500, "internal", e.what());
        }
    }

    // ---- the handlers, one a route ----------------------------------------------------

    http::Response health(const http::Request&) {
        return json_reply(200, {{"status", "ok"}, {"version", settings.version}, {"role", "central"}, {"state", "central"}});
    }

    http::Response station_info(central::Lab& lab, const http::Request&) {
        json stations = json::array();
        for (const auto& s : lab.stations())
            stations.push_back({{"station", s.station}, {"first_seen_utc", s.first_seen_utc}, {"runs", s.runs},
                                {"last_run_utc", s.last_run_utc.empty() ? json(nullptr) : json(s.last_run_utc)}});
        return json_reply(200, {{"role", "central"}, {"name", "lab database"}, {"state", "central"}, {"version", settings.version},
                                {"database", lab.server()}, {"schema_version", central::kLatestCentralSchema},
                                {"stations", stations}});
    }

    http::Response runs(central::Lab& lab, const http::Request& rq) {
        const auto f = requests::run_filter(rq.param);
        if (!f.value) return error(400, f.code, f.error);
        const auto rows = lab.runs(*f.value);
        json list = json::array();
        for (const auto& r : rows) list.push_back(mappers::run_summary(r));
        const bool more = static_cast<std::int64_t>(rows.size()) == f.value->limit && !rows.empty();
        return json_reply(200, {{"runs", list}, {"limit", f.value->limit},
                                {"next_before", more ? json(rows.back().id) : json(nullptr)}});
    }

    http::Response run(central::Lab& lab, const http::Request& rq) {
        const auto id = requests::id_of(rq.captures.at(0));
        if (!id) return error(400, "bad_request", "a sweep id is a whole number");
        const auto sweeps = lab.sweeps_of_run(*id);
        const auto record = lab.run(*id);
        json out = mappers::run_record(record);
        out["id"] = *id;
        std::vector<db::SweepRow> rows;
        for (const auto& s : sweeps) rows.push_back(s.sweep);
        out["state"] = db::to_string(db::run_state_of(rows));  // the records' rule, as the list says it
        out["profile"] = rows.front().profile;
        out["operator"] = rows.front().operator_name;
        out["config_hash"] = rows.front().config_hash;
        out["sweeps"] = json::array();
        for (const auto& s : sweeps) out["sweeps"].push_back(mappers::sweep(s.sweep, s.estimates, s.verdict));
        return json_reply(200, out);
    }

    http::Response run_config(central::Lab& lab, const http::Request& rq) {
        const auto id = requests::id_of(rq.captures.at(0));
        if (!id) return error(400, "bad_request", "a sweep id is a whole number");
        const auto record = lab.run(*id);
        http::Response res;
        res.body = record.config_json;
        res.headers.emplace_back("X-Config-Hash", record.config_hash);
        return res;
    }

    // A run's points and a sweep's figures, made as a station makes them
    // (mappers::points_csv, figures::sweep_svg_or_why) from the lab's copy.
    http::Response points_csv(central::Lab& lab, const http::Request& rq) {
        const auto id = requests::id_of(rq.captures.at(0));
        if (!id) return error(400, "bad_request", "a sweep id is a whole number");
        const auto r = lab.run_points(*id);
        http::Response res;
        res.content_type = "text/csv";
        res.body = mappers::points_csv(*id, r.run, r.sweeps, r.points);
        return res;
    }

    http::Response sweep_plot(central::Lab& lab, const http::Request& rq) {
        const auto id = requests::id_of(rq.captures.at(0));
        if (!id) return error(400, "bad_request", "a sweep id is a whole number");
        const std::string& file = rq.captures.at(1);
        if (auto bad = figures::unknown_sweep_figure(file)) return *bad;
        const auto r = lab.run_points(*id);
        http::Response missing;
        const db::SweepRow* chosen = figures::sweep_of(rq, *id, r.sweeps, missing);
        if (!chosen) return missing;
        const auto& pts = r.points.at(static_cast<std::size_t>(chosen - r.sweeps.data()));
        return figures::sweep_figure_reply(chosen->id, figures::sweep_svg_or_why(file, *chosen, pts, r.run.config_json));
    }

    http::Response certificate(central::Lab& lab, const http::Request& rq) {
        std::int64_t asked = 0;
        if (auto bad = asked_sweep(rq, asked)) return *bad;
        // The device's judgement, as a station's certificate has it: its latest determination (of the sweep asked
        // for, when one is), whose judged sweep it shows.
        std::optional<db::Determination> judged;
        for (auto& x : lab.device_determinations(rq.captures.at(0)))
            if (!asked || std::find(x.sweep_ids.begin(), x.sweep_ids.end(), asked) != x.sweep_ids.end()) {
                judged = std::move(x);
                break;
            }
        auto d = lab.device_sweep(rq.captures.at(0), asked ? asked : judged ? judged->sweep_id : 0);
        CertificateInput in;
        in.determination = std::move(judged);
        in.run = std::move(d.run);
        in.sweep = std::move(d.sweep);
        in.estimates = mappers::in_paper_order(std::move(d.estimates));
        in.verdict = std::move(d.verdict);
        in.partner = std::move(d.partner);
        in.software_version = settings.version;
        in.issued_by = "the lab's central service (lab database " + lab.server() + ")";
        return certificate_reply(std::move(in), d.points);
    }

    http::Response devices(central::Lab& lab, const http::Request& rq) {
        const auto q = requests::device_query(rq.param);
        if (!q.value) return error(400, q.code, q.error);
        const auto rows = lab.devices(q.value->prefix, q.value->after, q.value->limit);
        json list = json::array();
        for (const auto& d : rows) list.push_back(mappers::device_summary(d));
        const bool more = static_cast<std::int64_t>(rows.size()) == q.value->limit && !rows.empty();
        return json_reply(200, {{"devices", list}, {"prefix", q.value->prefix}, {"limit", q.value->limit},
                                {"next_after", more ? json(rows.back().serial) : json(nullptr)}});
    }

    http::Response device_determinations(central::Lab& lab, const http::Request& rq) {
        const auto page = requests::page(rq.param);
        if (!page.value) return error(400, page.code, page.error);
        json list = json::array();
        for (const auto& d : lab.device_determinations(rq.captures.at(0), page.value->limit)) list.push_back(mappers::determination(d));
        return json_reply(200, {{"serial", rq.captures.at(0)}, {"determinations", list}});
    }

    http::Response determination(central::Lab& lab, const http::Request& rq) {
        const auto id = requests::id_of(rq.captures.at(0));
        if (!id) return error(400, "bad_request", "a determination id is a whole number");
        const auto r = lab.determination(*id);
        auto out = mappers::determination(r.determination);
        out["superseded_by"] = r.superseded_by ? json(*r.superseded_by) : json(nullptr);
        return json_reply(200, out);
    }

    http::Response device_vector(central::Lab& lab, const http::Request& rq) {
        const std::string& serial = rq.captures.at(0);
        return json_reply(200, mappers::device_vector(serial, lab.device_reversals(serial)));
    }

    http::Response device_history(central::Lab& lab, const http::Request& rq) {
        const auto page = requests::page(rq.param);
        if (!page.value) return error(400, page.code, page.error);
        const std::string& serial = rq.captures.at(0);
        http::Response res;
        res.body = mappers::device_history(serial, *page.value, lab.device_history(serial, *page.value));
        return res;
    }

    http::Response device_history_csv(central::Lab& lab, const http::Request& rq) {
        const std::string& serial = rq.captures.at(0);
        http::Response res;
        res.content_type = "text/csv";
        res.body = mappers::device_history_csv(serial, lab.device_history(serial, {requests::kMaxPageOffset, 0}));
        return res;
    }

    http::Response lots(central::Lab& lab, const http::Request& rq) {
        const auto f = requests::lot_filter(rq.param);
        if (!f.value) return error(400, f.code, f.error);
        json list = json::array();
        for (const auto& l : lab.lots(*f.value)) list.push_back(mappers::lot_summary(l));
        return json_reply(200, {{"lots", list}, {"limit", f.value->page.limit}, {"offset", f.value->page.offset}});
    }

    http::Response lot(central::Lab& lab, const http::Request& rq) {
        const auto q = requests::lot_query(rq.param);
        if (!q.value) return error(400, q.code, q.error);
        auto out = mappers::lot_statistics(lab.lot_statistics(rq.captures.at(0), q.value->estimators, q.value->range, q.value->outlier_z));
        out["since_utc"] = q.value->range.from_utc;
        out["until_utc"] = q.value->range.to_utc;
        return json_reply(200, out);
    }

    http::Response lot_export(central::Lab& lab, const http::Request& rq, bool csv) {
        const std::string& name = rq.captures.at(0);
        std::string estimator;
        if (const auto e = rq.param("estimator")) {
            const auto q = requests::lot_query(rq.param);
            if (!q.value) return error(400, q.code, q.error);
            estimator = *e;
        }
        const auto rows = lab.lot_devices(name, estimator);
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
    http::Response lot_devices_csv(central::Lab& lab, const http::Request& rq) { return lot_export(lab, rq, true); }
    http::Response lot_devices_json(central::Lab& lab, const http::Request& rq) { return lot_export(lab, rq, false); }

    http::Response part_lots(central::Lab& lab, const http::Request& rq) {
        const auto f = requests::lot_filter(rq.param);
        if (!f.value) return error(400, f.code, f.error);
        const std::string& part = rq.captures.at(0);
        json list = json::array();
        std::optional<double> limit;
        for (const auto& t : lab.part_trend(part, f.value->range)) {
            list.push_back(mappers::lot_trend(t));
            if (t.limit_deg) limit = t.limit_deg;  // the stations' configs are theirs: the limit their verdicts used
        }
        return json_reply(200, {{"part_number", part}, {"limit_deg", limit ? json(*limit) : json(nullptr)}, {"lots", list}});
    }

    // The records' figures, drawn as a station draws them (figures.hpp).
    http::Response lot_histogram(central::Lab& lab, const http::Request& rq) {
        const std::string& name = rq.captures.at(0);
        std::string estimator;
        if (auto bad = figures::estimator_of(rq, estimator, "")) return *bad;
        const auto stats = lab.lot_statistics(name, {std::begin(est::kResultNames), std::end(est::kResultNames)});
        if (estimator.empty()) estimator = stats.judging_estimator.empty() ? est::kSineFit : stats.judging_estimator;
        return figures::lot_histogram(name, estimator, stats, lab.lot_devices(name, estimator));
    }
    http::Response device_history_plot(central::Lab& lab, const http::Request& rq) {
        const std::string& serial = rq.captures.at(0);
        return figures::device_history(rq, serial, lab.device_history(serial, {requests::kMaxPageOffset, 0}));
    }
    http::Response part_trend_plot(central::Lab& lab, const http::Request& rq) {
        const auto f = requests::lot_filter(rq.param);
        if (!f.value) return error(400, f.code, f.error);
        const std::string& part = rq.captures.at(0);
        const auto trend = lab.part_trend(part, f.value->range);
        std::optional<double> limit;
        for (const auto& t : trend)
            if (t.limit_deg) limit = t.limit_deg;
        return figures::part_trend(part, trend, limit);
    }

    http::Response openapi(const http::Request&);

    // The station's web page, the same document: its script asks
    // /api/v1/station, sees role "central" and shows the lab's pages.
    http::Response web_page(const http::Request&) { return pages::document(); }
    http::Response web_asset(const http::Request& rq) { return pages::asset(rq.captures.at(0)); }
};

// The lab's API: every route, once. Dispatch and /openapi.json both read this list.
const CentralApi::Impl::Route CentralApi::Impl::kRoutes[] = {
    {"GET", "/api/v1/health", nullptr, "Liveness and version (role: central)", &Impl::health},
    {"GET", "/api/v1/station", &Impl::station_info, "The lab database and the stations that send to it"},
    {"GET", "/api/v1/sweeps", &Impl::runs, "Runs across the stations, newest first (lab ids); filters as a station's"},
    {"GET", "/api/v1/sweeps/{id}", &Impl::run, "A run by its lab id: its record, sweeps, estimates and verdicts"},
    {"GET", "/api/v1/sweeps/{id}/config", &Impl::run_config, "The run's effective config as stored"},
    {"GET", "/api/v1/sweeps/{id}/points.csv", &Impl::points_csv, "The run's points as CSV, one column triple per device"},
    {"GET", "/api/v1/sweeps/{id}/plots/{plot}", &Impl::sweep_plot,
     "One of the paper's figures of a run's sweep (fit.svg, residuals.svg, derivative.svg, reciprocal.svg; ?device=SERIAL)"},
    {"GET", "/api/v1/devices", &Impl::devices, "Devices by serial across the stations: ?prefix, after=SERIAL (next_after), limit"},
    {"GET", "/api/v1/devices/{serial}/vector", &Impl::device_vector,
     "The misalignment vector from the device's latest consistent reversal pairs at 0/180 and 90/270 deg on any station"},
    {"GET", "/api/v1/devices/{serial}/history", &Impl::device_history, "A device's sweeps on every station, newest first"},
    {"GET", "/api/v1/devices/{serial}/determinations", &Impl::device_determinations,
     "A device's determinations on every station, newest first, under lab ids"},
    {"GET", "/api/v1/determinations/{id}", &Impl::determination, "One determination by its lab id, with superseded_by"},
    {"GET", "/api/v1/devices/{serial}/history.csv", &Impl::device_history_csv, "The same as CSV"},
    {"GET", "/api/v1/lots", &Impl::lots, "Lots by name across the stations"},
    {"GET", "/api/v1/lots/{lot}", &Impl::lot, "Lot statistics over each device's latest determination on any station"},
    {"GET", "/api/v1/lots/{lot}/devices.csv", &Impl::lot_devices_csv, "The lot's export, one row per device"},
    {"GET", "/api/v1/lots/{lot}/devices.json", &Impl::lot_devices_json, "The same as JSON"},
    {"GET", "/api/v1/parts/{part}/lots", &Impl::part_lots, "A part's trend: each lot's mean, sd, yield and Cpk in time order"},
    {"GET", "/api/v1/devices/{serial}/certificate", &Impl::certificate,
     "A device's certificate (HTML, A4) of its latest completed sweep lab-wide, or ?sweep=LAB_ID"},
    {"GET", "/api/v1/devices/{serial}/plots/history.svg", &Impl::device_history_plot, "The device's E with u(E) over time (SVG)"},
    {"GET", "/api/v1/lots/{lot}/plots/histogram.svg", &Impl::lot_histogram, "The lot's E histogram, outliers and failures marked (SVG)"},
    {"GET", "/api/v1/parts/{part}/plots/trend.svg", &Impl::part_trend_plot, "The part's control chart (SVG)"},
    {"GET", "/api/v1/openapi.json", nullptr, "This document", &Impl::openapi},
    {"GET", "/", nullptr, "The lab's web page: recent runs and lots across the stations", &Impl::web_page},
    {"GET", "/runs/{id}", nullptr, "The web page of a run (by lab id)", &Impl::web_page},
    {"GET", "/devices/{serial}", nullptr, "The web page of a device", &Impl::web_page},
    {"GET", "/lots/{lot}", nullptr, "The web page of a lot", &Impl::web_page},
    {"GET", "/parts/{part}", nullptr, "The web page of a part", &Impl::web_page},
    {"GET", "/assets/{name}", nullptr, "The web page's script and style", &Impl::web_asset},
};

http::Admission CentralApi::Impl::admit(http::Request& rq) {
    std::vector<std::string> caps;
    for (const auto& r : kRoutes) {
        if (!http::path_matches(r.path, rq.path, rq.captures) || rq.method != r.method) continue;
        if (r.handle) {
            if (auto no = refused(rq)) return {std::move(*no), {}, false};
        }
        return {std::nullopt, [this, &r](const http::Request& q) { return dispatch(r, q); }, r.handle != nullptr};
    }
    bool read_route = false, station_route = false;
    for (const auto& r : kRoutes) read_route = read_route || http::path_matches(r.path, rq.path, caps);
    for (const char* p : kStationOnly) station_route = station_route || http::path_matches(p, rq.path, caps);
    if (rq.method != "GET" && (read_route || station_route || rq.path.rfind("/api/", 0) == 0))
        return {error(405, "method_not_allowed",
                      rq.method + " " + rq.path +
                          ": this is the lab's central service, read-only across the stations (GET of runs, devices, "
                          "lots, parts); start, answer and change runs on the station that ran them"),
                {}, false};
    if (station_route)
        return {error(404, "not_found",
                      rq.path + " is a station's (its fixture, prompts, live events): the lab's central service has no "
                                "bench; ask the station"),
                {}, false};
    return {error(404, "not_found", "no such route: " + rq.path), {}, false};
}

http::Response CentralApi::Impl::openapi(const http::Request&) {
    json paths = json::object();
    for (const auto& r : kRoutes) paths[r.path]["get"] = {{"summary", r.summary},
                                                          {"responses", {{"200", {{"description", "OK"}}},
                                                                         {"4XX", {{"description", "{\"error\", \"detail\"}"}}},
                                                                         {"503", {{"description", "the lab database is unavailable"}}}}}};
    return json_reply(200, {{"openapi", "3.0.3"}, {"info", {{"title", "tiltbench lab database"}, {"version", "1"}}}, {"paths", paths}});
}

CentralApi::CentralApi(CentralSettings settings) : impl_(std::make_unique<Impl>(std::move(settings))) {}
CentralApi::~CentralApi() { stop(); }

std::string CentralApi::check_database() {
    try {
        auto l = impl_->pool.lease();
        l.get();
        return "";
    } catch (const std::exception& e) {
        return e.what();
    }
}
int CentralApi::bind(const std::string& address, int port, std::string& err) { return impl_->server.bind(address, port, err); }
void CentralApi::serve() { impl_->server.serve(); }
void CentralApi::stop() { impl_->server.stop(); }
double CentralApi::heartbeat_s() const { return impl_->server.heartbeat_s(); }

std::vector<std::string> CentralApi::routes() {
    std::vector<std::string> out;
    for (const auto& r : Impl::kRoutes) out.push_back(std::string(r.method) + " " + r.path);
    return out;
}

}  // namespace tiltbench::daemon
