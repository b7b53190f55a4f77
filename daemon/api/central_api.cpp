// The lab's read API (central_api.hpp): the one route table (routes.hpp)
// but the station's own routes, its read routes answered by the station's
// handlers (reads.hpp) from PostgreSQL through central::Lab. A connection
// per worker, opened when first needed and again after the database went away.
#include "tiltbench/daemon/central_api.hpp"

#include <nlohmann/json.hpp>
#include <optional>

#include "http.hpp"
#include "mappers.hpp"
#include "pool.hpp"
#include "reads.hpp"
#include "routes.hpp"
#include "web_page.hpp"
#include "server.hpp"
#include "tiltbench/central/central.hpp"
#include "tiltbench/central/lab.hpp"

namespace tiltbench::daemon {

using nlohmann::json;
using http::error;
using http::json_reply;

namespace {

constexpr int kWorkers = 2;  // the server's pool, and as many lab database connections

// The connections, one a worker: a lease is one thread's while it answers.
using Connections = Pool<std::optional<central::Connection>>;

// The leased connection, opened (again, after the database went away) when it is not.
central::Connection& connected(std::optional<central::Connection>& c, const CentralSettings& s) {
    if (!c || !c->ok()) {
        c.reset();
        c.emplace(central::Connection::open(s.conninfo, s.timeout_s));
        // A lab database no station has sent to yet is made, not refused; one newer than this software is.
        if (central::schema_version(*c) != central::kLatestCentralSchema) central::migrate(*c);
    }
    return *c;
}

// What the lab adds to its records: who it is, for its certificates.
class LabService final : public reads::Service {
public:
    LabService(const std::string& version, std::string server) : version_(version), server_(std::move(server)) {}
    const std::string& version() const override { return version_; }
    std::string issued_by() const override { return "the lab's central service (lab database " + server_ + ")"; }

private:
    const std::string& version_;
    std::string server_;
};

}  // namespace

struct CentralApi::Impl {
    CentralSettings settings;
    Connections pool;
    http::Server server;  // last: stopped and gone before the rest

    explicit Impl(CentralSettings s)
        : settings(std::move(s)), pool(std::vector<std::optional<central::Connection>>(kWorkers)), server(limits(), [this](http::Request& rq) { return admit(rq); }) {}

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

    // `f` with a lab database connection of the pool; its failures as the answers they mean.
    template <class F>
    http::Response with_lab(F&& f) {
        auto lease = pool.lease();
        try {
            central::Lab lab(connected(*lease, settings));
            return f(lab);
        } catch (const db::NotFound& e) {
            return error(404, "not_found", e.what());
        } catch (const central::PgError& e) {
            lease->reset();  // a connection in doubt is not used again
            return error(503, "lab_database_unavailable", e.what());
        } catch (const std::exception& e) {
            return error(500, "internal", e.what());
        }
    }

    http::Response dispatch(const routes::Route& r, const http::Request& rq) {
        if (r.serves != routes::Serves::both) return own(r.own, rq);
        return with_lab([&](central::Lab& lab) {
            const LabService service(settings.version, lab.server());
            reads::Reads reads{lab, service, nullptr};
            return r.read(reads, rq);
        });
    }

    // The lab's own answers (routes::Serves::each); the station's routes never come here (admit).
    http::Response own(routes::Own o, const http::Request& rq) {
        switch (o) {
            case routes::Own::health:
                return json_reply(200, {{"status", "ok"}, {"version", settings.version}, {"role", "central"}, {"state", "central"}});
            case routes::Own::station_info: return with_lab([&](central::Lab& lab) { return station_info(lab); });
            case routes::Own::verify_chain:
                return with_lab([&](central::Lab& lab) {
                    json list = json::array();
                    for (const auto& c : lab.verify_chains()) {
                        auto j = mappers::chain_report(c.report);
                        j["station"] = c.station;
                        list.push_back(std::move(j));
                    }
                    return json_reply(200, {{"stations", list}});
                });
            case routes::Own::openapi: return openapi();
            // The station's web page, the same document: its script asks
            // /api/v1/station, sees role "central" and shows the lab's pages.
            case routes::Own::web_page: return pages::document();
            case routes::Own::web_asset: return pages::asset(rq.captures.at(0));
            default: break;
        }
        return error(500, "internal", std::string("no handler for ") + rq.method + " " + rq.path);
    }

    http::Response station_info(central::Lab& lab) {
        json stations = json::array();
        for (const auto& s : lab.stations())
            stations.push_back({{"station", s.station}, {"first_seen_utc", s.first_seen_utc}, {"runs", s.runs},
                                {"last_run_utc", s.last_run_utc.empty() ? json(nullptr) : json(s.last_run_utc)}});
        return json_reply(200, {{"role", "central"}, {"name", "lab database"}, {"state", "central"}, {"version", settings.version},
                                {"database", lab.server()}, {"schema_version", central::kLatestCentralSchema},
                                {"stations", stations}});
    }

    http::Response openapi();
};

// The lab's routes are the table's but the station's own (Serves::station):
// those are refused as a station's, a write as read-only here.
http::Admission CentralApi::Impl::admit(http::Request& rq) {
    std::vector<std::string> caps;
    bool read_route = false, station_route = false;
    for (const auto& r : routes::all()) {
        if (r.serves == routes::Serves::station) {
            station_route = station_route || http::path_matches(r.path, rq.path, caps);
            continue;
        }
        if (!http::path_matches(r.path, rq.path, rq.captures)) continue;
        read_route = true;
        if (rq.method != r.method) continue;
        if (r.privilege != http::Privilege::open)
            if (auto no = refused(rq)) return {std::move(*no), {}, false};
        return {std::nullopt, [this, &r](const http::Request& q) { return dispatch(r, q); }, r.run == routes::Run::pool};
    }
    if (rq.method != "GET" && (read_route || station_route || rq.path.rfind("/api/", 0) == 0))
        return {error(405, "method_not_allowed",
                      rq.method + " " + rq.path +
                          ": this is the lab's central service, read-only across the stations (GET of runs, devices, "
                          "lots, parts); start, answer and change runs on the station that ran them"),
                {}, false};
    if (station_route)
        return {error(404, "not_found",
                      rq.path + " is a station's (its fixture, prompts, live events, metrics): the lab's "
                                "central service has no bench; ask the station"),
                {}, false};
    return {error(404, "not_found", "no such route: " + rq.path), {}, false};
}

// Runs, sweeps and determinations are named by their lab ids here.
http::Response CentralApi::Impl::openapi() {
    json paths = json::object();
    for (const auto& r : routes::all())
        if (r.serves != routes::Serves::station)
            paths[r.path]["get"] = {{"summary", r.summary},
                                    {"responses", {{"200", {{"description", "OK"}}},
                                                   {"4XX", {{"description", "{\"error\", \"detail\"}"}}},
                                                   {"503", {{"description", "the lab database is unavailable"}}}}}};
    return json_reply(200, {{"openapi", "3.0.3"},
                            {"info", {{"title", "tiltbench lab database"}, {"version", "1"},
                                      {"description", "Read-only across the stations; runs, sweeps and determinations by their lab ids"}}},
                            {"paths", paths}});
}

CentralApi::CentralApi(CentralSettings settings) : impl_(std::make_unique<Impl>(std::move(settings))) {}
CentralApi::~CentralApi() { stop(); }

std::string CentralApi::check_database() {
    try {
        auto l = impl_->pool.lease();
        connected(*l, impl_->settings);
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
    for (const auto& r : routes::all())
        if (r.serves != routes::Serves::station) out.push_back(std::string(r.method) + " " + r.path);
    return out;
}

}  // namespace tiltbench::daemon
