// The REST API (/api/v1, JSON) on an event-driven HTTP server (Boost.Beast,
// daemon/api/server.hpp): station, sweeps, points,
// prompts, device history, lots, a server-sent event stream, and the OpenAPI
// document of all of it. Mutating requests need "Authorization: Bearer
// <token>"; reads are open on loopback unless the config says otherwise.
// Errors are {"error": code, "detail": text} with the right 4xx.
#pragma once

#include <cstddef>
#include <functional>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace tiltbench::config {
struct Station;
}

namespace tiltbench::central {
class Replicator;
}

namespace tiltbench::db {
struct AuditEntry;
}

namespace tiltbench::daemon {

class Engine;
struct Bench;
class Publishing;

class Api {
public:
    Api(const config::Station& station, Engine& engine, Bench& bench, std::string database_path, std::string token,
        std::string version);
    ~Api();
    Api(const Api&) = delete;
    Api& operator=(const Api&) = delete;

    // Bind (port 0: any free port); returns the port, or -1 with `error` set.
    int bind(const std::string& address, int port, std::string& error);
    void serve();  // blocks until stop()
    void stop();
    // Steady-clock seconds of the HTTP loop's and worker pool's last sign of
    // life (a tick a second): the service watchdog reads it beside the engine's.
    double heartbeat_s() const;
    // Writes the audit entries the database refused (a full disk), in order;
    // how many are still kept. The service loop calls it on every tick.
    std::size_t write_kept_audit();
    // Records what the service itself did (a config reload) in the audit trail.
    void audit(const db::AuditEntry& entry);
    // Why the station is not idle (a campaign, or the engine's run), or "" (systemctl reload waits for "").
    std::string busy_reason() const;
    // A reload's claim on an idle station (no campaign, no run, no start in
    // flight): "" and starts are refused until reopen(), else why not.
    std::string close_for_reload();
    void reopen();
    // The station's replicator to the lab database (nullptr: none): its lag
    // in /health, /api/v1/station and /metrics. Set before serve().
    void replicating(central::Replicator* replicator);  // told when a run sweeps (in_run), its status read
    // The publishers (config "publish"), if any: told of the engine's state, shown in /health and /metrics.
    void publishing(Publishing* publishing);
    // Where the config's API changes go (config/changes.hpp) and how a set of
    // them is checked: the station's whole config loaded with them. Not set
    // (the embedded default): PUT /api/v1/config/... is refused. Before serve().
    struct ConfigChanges {
        std::string file;
        std::function<std::vector<std::string>(const nlohmann::json& changes)> errors_with;  // none: valid
    };
    void config_changes(ConfigChanges c);
    // Runs `f` on the HTTP loop (tests of the watchdog block it so).
    void post_to_loop(std::function<void()> f);
    // The routes that exist, as "METHOD /path" (checked against openapi.json in tests).
    static std::vector<std::string> routes();

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

// Whether the service may ping the systemd watchdog: the engine loop beat
// within engine_grace_s and the HTTP loop (with its workers) within http_grace_s.
inline bool service_alive(double now_s, double engine_beat_s, double engine_grace_s, double http_beat_s, double http_grace_s) {
    return now_s - engine_beat_s < engine_grace_s && now_s - http_beat_s < http_grace_s;
}

// The API token: read from `path`, or made (32 random bytes, hex) and written
// with mode 0600 when the file does not exist. Throws std::runtime_error
// naming the file on failure.
std::string load_or_create_token(const std::string& path);

}  // namespace tiltbench::daemon
