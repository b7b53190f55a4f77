// tiltbenchd: the station service. Config, store, drivers, engine, REST API,
// sd_notify (READY, STATUS, WATCHDOG, STOPPING); SIGTERM interrupts the run in
// progress (resumable) and exits 0.
#include <signal.h>
#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <unistd.h>
#include <systemd/sd-daemon.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string_view>
#include <thread>

#include "tiltbench/central/replicator.hpp"
#include "tiltbench/daemon/publishing.hpp"
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/config/changes.hpp"
#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/api.hpp"
#include "tiltbench/daemon/build_info.hpp"
#include "tiltbench/daemon/central_api.hpp"
#include "tiltbench/core/file_text.hpp"
#include "tiltbench/daemon/db_commands.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/daemon/log.hpp"
#include "tiltbench/core/json_reader.hpp"

using namespace tiltbench;

namespace {

const char* const kVersion = tiltbench::software_version();  // project(VERSION)
constexpr const char* kDefaultConfig = "/etc/tiltbench/tiltbench.json";
constexpr double kStartupAnalysisTimeoutS = 600.0;

// `%*` in a log pattern: the syslog priority of the level, for the "<N>"
// prefix journald reads off each stderr line (sd-daemon(3)).
class SyslogPriority final : public spdlog::custom_flag_formatter {
public:
    void format(const spdlog::details::log_msg& m, const std::tm&, spdlog::memory_buf_t& dest) override {
        dest.push_back(static_cast<char>('0' + daemon::log::syslog_priority(static_cast<int>(m.level))));
    }
    std::unique_ptr<custom_flag_formatter> clone() const override { return std::make_unique<SyslogPriority>(); }
};

// stderr goes to the journal when systemd says so: JOURNAL_STREAM is the
// "device:inode" of that stream, and it must still be our stderr.
bool stderr_is_journal() {
    const char* js = std::getenv("JOURNAL_STREAM");
    unsigned long long dev = 0, ino = 0;
    struct stat st {};
    return js && std::sscanf(js, "%llu:%llu", &dev, &ino) == 2 && fstat(2, &st) == 0 &&
           static_cast<unsigned long long>(st.st_dev) == dev && static_cast<unsigned long long>(st.st_ino) == ino;
}

// Under journald: straight to the journal, each record with its priority
// and the structured fields of daemon/log.hpp (RUN_ID, DEVICE, STATE);
// TILTBENCH_LOG=stderr keeps the "<6>message" lines on stderr instead.
// On a terminal or in a file: "2026-12-15 02:41:07.123 info: message".
void setup_logging() {
    const char* mode = std::getenv("TILTBENCH_LOG");
    const bool journal = stderr_is_journal();
    if (journal && !(mode && std::string_view(mode) == "stderr")) {
        daemon::log::to_journal("tiltbenchd");
        return;
    }
    spdlog::set_default_logger(spdlog::stderr_color_mt("tiltbenchd"));  // colours only on a terminal
    auto f = std::make_unique<spdlog::pattern_formatter>();
    f->add_flag<SyslogPriority>('*').set_pattern(journal ? "<%*>%v" : "%Y-%m-%d %H:%M:%S.%e %l: %v");
    spdlog::set_formatter(std::move(f));
}

// `--check-db`: the full integrity check, opened read-only (nothing written); as `tiltbench db check`.
int check_database(const std::string& path) {
    daemon::DbArgs a;
    a.database = path;
    return daemon::cmd_db_check(a, std::cout, std::cerr);
}

// Start-up: the analyses a stop cut off are finished (their points are all
// in), then every run still interrupted is named with what continues it.
void finish_cut_off_analyses(daemon::Engine& engine, db::Store& store) {
    for (const auto run : engine.runs_awaiting_analysis()) {
        spdlog::info("run {}: every point is in but its analysis was cut off by the last stop: analysing it now", run);
        try {
            engine.analyse_run(run);
            engine.wait_idle(kStartupAnalysisTimeoutS);
            const auto p = engine.progress();
            spdlog::info("run {}: {}{}", run, daemon::to_string(p.state), p.reason.empty() ? "" : " (" + p.reason + ")");
        } catch (const daemon::EngineError& e) {
            spdlog::error("run {}: cannot analyse it again: {}", run, e.what());
        }
    }
    std::vector<std::int64_t> runs;
    std::map<std::int64_t, std::pair<int, int>> points;  // run: fewest points, planned
    for (const auto& s : store.sweeps_with_status(db::SweepStatus::interrupted)) {
        if (!points.count(s.run_id)) runs.push_back(s.run_id);
        auto& [have, planned] = points.try_emplace(s.run_id, s.points, s.points_planned.value_or(0)).first->second;
        have = std::min(have, s.points);
    }
    for (const auto run : runs)
        spdlog::warn("run {} was interrupted by the last stop at point {} of {}: `tiltbench sweep resume {}` (POST "
                     "/api/v1/sweeps/{}/resume) continues it",
                     run, points[run].first, points[run].second, run, run);
}

// The command line.
struct Options {
    std::string config_path, database, listen, token_file, presets;
    int port = -1;
    bool virtual_time = false;
    bool central = false;
    std::string postgresql;  // --central's lab database
    double timeout_s = 10;
    std::optional<std::uint64_t> seed;  // --seed: the simulated instruments' noise (else the clock's)
};

// The simulated instruments' noise seeds: --seed, else drawn from the clock
// at each start (so a repeatability study on the simulator sees new noise,
// not run 1 again), put into each "sim" driver block that names none; the
// run's stored config then says the seed that made its noise. The roles get
// seed+1, +2, +3, below 2^53 (a JSON number).
bool seed_simulators(nlohmann::json& j, const Options& o, std::uint64_t& seed) {
    const auto drivers = j.find("drivers");
    if (drivers == j.end() || !drivers->is_object()) return false;
    seed = o.seed ? *o.seed
                  : static_cast<std::uint64_t>(std::chrono::system_clock::now().time_since_epoch().count()) ^
                        (static_cast<std::uint64_t>(getpid()) << 40);
    bool changed = false;
    std::uint64_t k = 0;
    for (const char* role : {"inclinometer", "accelerometer", "environment"}) {
        ++k;
        const auto d = drivers->find(role);
        if (d == drivers->end() || !d->is_object() || d->contains("seed")) continue;
        const auto type = d->find("type");
        if (type == d->end() || !type->is_string() || type->get<std::string>() != "sim") continue;
        (*d)["seed"] = (seed + k) & ((std::uint64_t{1} << 53) - 1);
        changed = true;
    }
    return changed;
}

// The station config tiltbenchd runs on: the file (--config, else
// /etc/tiltbench/tiltbench.json when it exists, else the embedded simulated
// bench) with the command line's overrides, validated with the rest.
// `source` names where it came from; a file that cannot be read is an error.
// The config text with the API's changes (config/changes.hpp) merged in:
// `changes` when given (a change being checked), else the changes file
// beside the database when there is one.
std::string with_api_changes(std::string text, std::string& source, const nlohmann::json* changes, std::vector<std::string>& errors) {
    auto j = nlohmann::json::parse(text, nullptr, false);
    if (!j.is_object()) return text;  // load_station says what is wrong with it
    const auto db = j.find("database");
    const std::string file = config::changes_path(db != j.end() && db->is_string() ? db->get<std::string>() : config::Station{}.database_path);
    nlohmann::json read;
    if (!changes) {
        if (!std::filesystem::exists(file)) return text;
        const auto f = core::read_text_file(file);
        read = f.ok ? nlohmann::json::parse(f.text, nullptr, false) : nlohmann::json();
        if (!f.ok || read.is_discarded()) {
            errors.push_back(f.ok ? file + ": not valid JSON" : f.error);
            return text;
        }
        changes = &read;
    }
    if (const auto twice = tiltbench::json::duplicate_keys(text); !twice.empty()) {  // before writing it again hides them
        for (const auto& d : twice) errors.push_back(source + ": " + d);
        return text;
    }
    j = config::merged_with_changes(std::move(j), *changes, file, errors);
    source += " with the API's changes in " + file;
    return daemon::json_text(j);
}

config::Loaded load_config(const Options& o, std::string& source, const nlohmann::json* changes = nullptr) {
    std::string text = config::default_station_json();
    source = "(embedded default)";
    const std::string path = !o.config_path.empty() ? o.config_path : std::filesystem::exists(kDefaultConfig) ? kDefaultConfig : "";
    if (!path.empty()) {
        const auto file = core::read_text_file(path);
        if (!file.ok) {
            config::Loaded l;
            l.errors.push_back(file.error);
            return l;
        }
        text = file.text;
        source = path;
    }
    // Command-line overrides and the simulators' seeds, validated with the
    // rest. Only then is the text written again: that would hide a key given twice.
    auto j = nlohmann::json::parse(text, nullptr, false);
    std::uint64_t seed = 0;
    const bool seeded = j.is_object() && seed_simulators(j, o, seed);
    const bool overrides =
        seeded || !o.database.empty() || !o.presets.empty() || !o.listen.empty() || o.port >= 0 || !o.token_file.empty();
    if (overrides)
        if (const auto twice = tiltbench::json::duplicate_keys(text); !twice.empty()) {
            config::Loaded l;
            for (const auto& d : twice) l.errors.push_back(source + ": " + d);
            return l;
        }
    if (overrides && j.is_object()) {
        if (!o.database.empty()) j["database"] = o.database;
        if (!o.presets.empty()) j["presets_dir"] = o.presets;
        if (!o.listen.empty()) j["api"]["listen"] = o.listen;
        if (o.port >= 0) j["api"]["port"] = o.port == 0 ? 1 : o.port;  // 0 is bound in serve()
        if (!o.token_file.empty()) j["api"]["token_file"] = o.token_file;
        text = daemon::json_text(j);
    }
    if (!path.empty()) {  // the embedded default takes no changes
        std::vector<std::string> errors;
        text = with_api_changes(std::move(text), source, changes, errors);
        if (!errors.empty()) {
            config::Loaded l;
            l.errors = std::move(errors);
            return l;
        }
    }
    return config::load_station(text, source);
}

// `--check-config [FILE]`: FILE, or the config the service would start on
// (ExecStartPre). Every error on stderr; exit 1 if there is any.
int check_config(const Options& o) {
    std::string source;
    const auto loaded = load_config(o, source);
    for (const auto& e : loaded.errors) std::fprintf(stderr, "%s\n", e.c_str());
    for (const auto& w : loaded.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
    if (!loaded.station) return 1;
    std::printf("%s: ok (%zu DUT slots, %zu profiles)\n", source.c_str(), loaded.station->duts.size(),
                loaded.station->profiles.size());
    return 0;
}

enum class Outcome { stopped, reload, failed };

// Replication to the lab database as the config has it: the outbox turned
// on for it (the history queued the first time) or off, and the replicator
// started when there is one. It sends on its own thread; nothing here
// waits on the lab database.
std::unique_ptr<central::Replicator> start_replication(const config::Station& station, db::Store& store) {
    const auto& rep = station.replication;
    const std::string was = store.replication_target();
    const auto queued = store.set_replication(rep.postgresql);
    if (rep.postgresql.empty()) {
        if (!was.empty()) spdlog::warn("replication is off: the config names no lab database (it was {}); the outbox is emptied", was);
        return nullptr;
    }
    if (was != rep.postgresql)
        spdlog::info("replication on to {}: {} row(s) committed before queued for it", rep.postgresql, queued);
    central::ReplicatorSettings s;
    s.conninfo = rep.postgresql;
    s.station = station.name;
    s.database_path = station.database_path;
    s.timeout_s = rep.timeout_s;
    s.batch_entries = rep.batch_rows;
    s.log = [](int level, const std::string& m) {
        if (level <= 3) spdlog::error("{}", m);
        else if (level == 4) spdlog::warn("{}", m);
        else spdlog::info("{}", m);
    };
    auto r = std::make_unique<central::Replicator>(std::move(s));
    r->start();
    return r;
}

// The config's publishers (webhooks, MQTT) started, told the engine's state; none when it has none.
std::unique_ptr<daemon::Publishing> start_publishing(const config::Station& station, int api_port, daemon::Engine& engine) {
    auto publishing = daemon::Publishing::start(station, api_port, [](int level, const std::string& m) {
        if (level <= 3) spdlog::error("{}", m);
        else if (level == 4) spdlog::warn("{}", m);
        else spdlog::info("{}", m);
    });
    if (publishing) {
        for (const auto& p : publishing->statuses()) spdlog::info("publishing events to {} ({}, {})", p.name, p.kind, p.target);
        publishing->progress(engine.progress());
    }
    return publishing;
}

// SIGHUP (systemctl reload): the config read again and checked. Only when no
// run or campaign is in progress, and only a valid one: "" with the new
// config in `next`; otherwise why not (logged; the service goes on with the
// config it has, and its status line says so until a reload succeeds).
// Every reload is audited, refused or done: the config's hash before and after
// (a run's config_hash), where it was read from, and its errors.
std::string try_reload(daemon::Api& api, const config::Station& now, const Options& o, std::optional<config::Loaded>& next,
                       std::string& next_source) {
    db::AuditEntry a;
    a.client = "SIGHUP";
    a.user = "service";
    a.action = "reload config";
    a.status = 200;
    nlohmann::json detail = {{"config_hash_before", db::text_hash(daemon::json_text(now.effective))}};
    const auto refuse = [&](const std::string& why) {
        a.outcome = "refused";
        a.status = 409;
        a.reason = why;
        a.detail_json = detail.dump();
        api.audit(a);
        return "reload refused: " + why;
    };
    // Claimed while idle: no run starts between this check and the restart (it would be interrupted).
    if (const std::string busy = api.close_for_reload(); !busy.empty()) {
        spdlog::warn("reload: not now, {}: the config is read again by a reload once it has ended", busy);
        return refuse(busy);
    }
    std::string source;
    auto loaded = load_config(o, source);
    detail["source"] = source;
    if (!loaded.station) {
        api.reopen();
        for (const auto& e : loaded.errors) spdlog::error("reload: {}", e);
        spdlog::warn("reload refused: {} has {} error(s); still running on the config it started with", source,
                     loaded.errors.size());
        detail["errors"] = loaded.errors;
        return refuse(std::to_string(loaded.errors.size()) + " config error(s), see the journal");
    }
    detail["config_hash_after"] = db::text_hash(daemon::json_text(loaded.station->effective));
    a.detail_json = detail.dump();
    api.audit(a);
    next = std::move(loaded);
    next_source = source;
    return {};
}

// One life of the service on one config: store, drivers, engine, REST; the
// signal loop with the watchdog. Returns when a signal stops it, or when a
// reload has a valid config for the next life (in `next`, from `next_source`). `port` is the
// port bound by the first life, kept by the next.
Outcome serve(const config::Station& station, const Options& o, const sigset_t& signals, int& port,
              std::optional<config::Loaded>& next, std::string& next_source) {
    std::filesystem::path db_dir = std::filesystem::path(station.database_path).parent_path();
    if (!db_dir.empty()) std::filesystem::create_directories(db_dir);
    auto store = db::Store::open(station.database_path);
    auto replicator = start_replication(station, store);
    const std::string token = daemon::load_or_create_token(station.api.token_file);

    drv::SteadyClock steady;
    drv::VirtualClock virt;
    drv::Clock& clock = o.virtual_time ? static_cast<drv::Clock&>(virt) : steady;
    std::vector<std::string> errors;
    auto bench = daemon::Bench::build(station, clock, errors);
    for (const auto& e : errors) spdlog::critical("{}", e);
    if (!errors.empty()) return Outcome::failed;
    for (const auto* block : {&station.inclinometer, &station.accelerometer, &station.environment})
        if (block->is_object() && block->value("type", "") == "sim" && block->contains("seed"))
            spdlog::info("simulated {} seeded {} (as the runs' config records it)", block == &station.inclinometer ? "inclinometer"
                         : block == &station.accelerometer ? "accelerometer" : "environment sensor", (*block)["seed"].dump());
    daemon::Engine engine(station, bench, store, clock, kVersion);
    const auto problems = engine.preflight();
    for (const auto& p : problems) spdlog::error("preflight: {}", p);
    finish_cut_off_analyses(engine, store);

    daemon::Api api(station, engine, bench, station.database_path, token, kVersion);
    std::string err;
    const int bound = api.bind(station.api.listen_address, port >= 0 ? port : station.api.port, err);
    if (bound < 0) {
        spdlog::critical("{}", err);
        return Outcome::failed;
    }
    if (port < 0 || port != bound) {
        std::printf("tiltbenchd: listening on %s:%d\n", station.api.listen_address.c_str(), bound);
        std::fflush(stdout);
    }
    port = o.port == 0 ? bound : -1;  // a free port once found is kept across reloads
    api.replicating(replicator.get());
    auto publishing = start_publishing(station, bound, engine);
    api.publishing(publishing.get());
    if (!o.config_path.empty() || std::filesystem::exists(kDefaultConfig))
        api.config_changes({config::changes_path(station.database_path), [&o](const nlohmann::json& changes) {
                                std::string source;
                                return load_config(o, source, &changes).errors;
                            }});
    std::thread server([&] { api.serve(); });

    sd_notifyf(0, "READY=1\nSTATUS=idle, %zu preflight problem(s)", problems.size());
    std::uint64_t watchdog_usec = 0;
    const bool watchdog = sd_watchdog_enabled(0, &watchdog_usec) > 0;
    const timespec tick{0, 500'000'000};
    // A driver call blocks the engine loop at most a point's timeout (every call has a deadline).
    double longest_block_s = 0;
    for (const auto& p : station.profiles) longest_block_s = std::max(longest_block_s, p.point_timeout_s + 10.0);
    constexpr double kHttpGraceS = 15;
    bool http_stuck_logged = false;
    Outcome outcome = Outcome::stopped;
    std::string reload_refused;  // the last reload's refusal, shown in the status line
    for (;;) {
        const int sig = sigtimedwait(&signals, nullptr, &tick);
        if (sig == SIGTERM || sig == SIGINT) {
            spdlog::info("signal {}: stopping", sig);
            break;
        }
        if (sig == SIGHUP) {
            reload_refused = try_reload(api, station, o, next, next_source);
            if (reload_refused.empty()) {
                spdlog::info("reload: the config is valid; restarting the engine and the API on it");
                sd_notify(0, "RELOADING=1\nSTATUS=reloading the config");
                outcome = Outcome::reload;
                break;
            }
        }
        api.write_kept_audit();  // what a full disk refused, once it takes it
        if (publishing) publishing->write_kept();  // and the fault events
        const auto p = engine.progress();
        sd_notifyf(0, "STATUS=%s, run %lld, point %d of %d%s%s", daemon::to_string(p.state), static_cast<long long>(p.run_id),
                   p.point, p.points_total, reload_refused.empty() ? "" : "; ", reload_refused.c_str());
        // Only while the engine loop shows signs of life: a hung engine lets systemd restart us.
        const double now = std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
        // And the HTTP loop and its workers (a tick a second; a handler waits on the database 5 s at most).
        const double half_interval_s = watchdog_usec / 2e6;
        if (watchdog && daemon::service_alive(now, engine.heartbeat_s(), std::max(half_interval_s, longest_block_s),
                                              api.heartbeat_s(), std::max(half_interval_s, kHttpGraceS)))
            sd_notify(0, "WATCHDOG=1");
        else if (watchdog && !http_stuck_logged && now - api.heartbeat_s() > kHttpGraceS) {
            spdlog::critical("the HTTP loop has not ticked for {:.0f} s: no watchdog ping, systemd restarts the service",
                             now - api.heartbeat_s());
            http_stuck_logged = true;
        }
    }
    if (outcome == Outcome::stopped) sd_notify(0, "STOPPING=1");
    engine.shutdown();  // the run in progress becomes interrupted (a reload waits for none)
    api.stop();
    server.join();
    api.publishing(nullptr);  // the publishers go before the API (its engine listener is told of none)
    if (const auto kept = api.write_kept_audit())
        spdlog::error("the database never took {} audit entr{} (see above): they are lost with this stop", kept,
                      kept == 1 ? "y" : "ies");
    return outcome;
}


// `--central`: the lab's read API over the lab database, no station. Stops
// on SIGTERM or SIGINT; READY=1 once it listens (the database may still be
// away: it answers 503 until it is there).
int serve_central(const Options& o, const sigset_t& signals) {
    if (o.postgresql.empty()) {
        spdlog::critical("--central needs --postgresql \"<libpq connection string>\" (the lab database; its password "
                         "from ~/.pgpass or PGPASSFILE)");
        return 2;
    }
    if (const auto why = config::password_in(o.postgresql); !why.empty()) {
        spdlog::critical("--postgresql: {}", why);
        return 2;
    }
    daemon::CentralSettings s;
    s.conninfo = o.postgresql;
    s.timeout_s = o.timeout_s;
    s.version = kVersion;
    if (!o.token_file.empty()) s.token = daemon::load_or_create_token(o.token_file);
    if (!o.database.empty() || !o.config_path.empty())
        spdlog::warn("--central serves the lab database: --database and --config are not used");
    daemon::CentralApi api(s);
    if (const auto why = api.check_database(); !why.empty())
        spdlog::error("the lab database is not there yet ({}); answering 503 until it is", why);
    else
        spdlog::info("central: serving the lab database");
    const std::string address = o.listen.empty() ? "127.0.0.1" : o.listen;
    std::string err;
    const int bound = api.bind(address, o.port >= 0 ? o.port : 8090, err);
    if (bound < 0) {
        spdlog::critical("{}", err);
        return 1;
    }
    spdlog::info("central: the lab's read API on {}:{}", address, bound);
    std::printf("tiltbenchd: listening on %s:%d\n", address.c_str(), bound);
    std::fflush(stdout);
    std::thread server([&] { api.serve(); });
    sd_notify(0, "READY=1\nSTATUS=central: serving the lab database");
    std::uint64_t watchdog_usec = 0;
    const bool watchdog = sd_watchdog_enabled(0, &watchdog_usec) > 0;
    const timespec tick{0, 500'000'000};
    for (;;) {
        const int sig = sigtimedwait(&signals, nullptr, &tick);
        if (sig == SIGTERM || sig == SIGINT) break;
        const double now = std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
        if (watchdog && now - api.heartbeat_s() < std::max(watchdog_usec / 2e6, 15.0)) sd_notify(0, "WATCHDOG=1");
    }
    sd_notify(0, "STOPPING=1");
    api.stop();
    server.join();
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"tiltbenchd: the tiltbench test-station service"};
    app.set_version_flag("--version", std::string("tiltbenchd ") + software_version() + " (" + git_commit() + ")");
    Options o;
    std::string check, database_for_check;
    bool check_db = false;
    app.add_option("--config", o.config_path, "Station config (default /etc/tiltbench/tiltbench.json, else the embedded sim bench)");
    app.add_option("--check-config", check,
                   "Validate a config file (default: the one the service would start on), print every error, exit 1 if any")
        ->expected(0, 1);
    app.add_option("--database", o.database, "Override the config's database path");
    app.add_option("--listen", o.listen, "Override the REST listen address");
    app.add_option("--port", o.port, "Override the REST port (0: any free port, printed)");
    app.add_option("--token-file", o.token_file, "Override the API token file");
    app.add_option("--presets-dir", o.presets, "Override the device presets folder");
    app.add_flag("--virtual-time", o.virtual_time, "Run the simulated bench in virtual time (tests, demos)");
    app.add_option("--seed", o.seed, "The simulated instruments' noise seed, for \"sim\" drivers that name none (default: from "
                                     "the clock at each start; the runs' stored config says it)");
    app.add_flag("--central", o.central,
                 "Serve the lab's read API (runs, device history, lots, statistics, exports) from the lab database "
                 "across every station, instead of a station; no bench, writes refused (default port 8090)");
    app.add_option("--postgresql", o.postgresql, "With --central: the lab database, as a libpq connection string (no password)");
    app.add_option("--timeout", o.timeout_s, "With --central: seconds to connect and for each statement (default 10)")
        ->check(CLI::Range(1.0, 300.0));
    app.add_flag("--check-db", check_db,
                 "Run SQLite's full integrity check on the database (--database, or the config's), read-only; "
                 "print what it finds, exit 1 if it is damaged");
    app.footer(
        "Signals: SIGTERM stops it (a run in progress becomes interrupted: `tiltbench sweep resume` continues it); "
        "SIGHUP (systemctl reload) reads the config again when no run is in progress.\n"
        "Under systemd: Type=notify (READY, STATUS, WATCHDOG); log records in the journal carry RUN_ID, DEVICE, STATE.");
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e) == 0 ? 0 : 2;
    }
    if (app.count("--check-config")) {
        if (!check.empty()) o.config_path = check;
        return check_config(o);
    }

    setup_logging();
    if (o.central) {
        sigset_t signals;
        sigemptyset(&signals);
        sigaddset(&signals, SIGTERM);
        sigaddset(&signals, SIGINT);
        pthread_sigmask(SIG_BLOCK, &signals, nullptr);
        try {
            return serve_central(o, signals);
        } catch (const std::exception& e) {
            spdlog::critical("{}", e.what());
            return 1;
        }
    }
    std::string source;
    std::optional<config::Loaded> current = load_config(o, source);
    if (!current->station) {
        for (const auto& e : current->errors) spdlog::critical("{}", e);
        return 1;
    }
    if (check_db) return check_database(current->station->database_path);

    // Signals are taken by this thread alone (sigtimedwait in serve()).
    sigset_t signals;
    sigemptyset(&signals);
    sigaddset(&signals, SIGTERM);
    sigaddset(&signals, SIGINT);
    sigaddset(&signals, SIGHUP);
    pthread_sigmask(SIG_BLOCK, &signals, nullptr);

    int port = o.port == 0 ? 0 : -1;
    try {
        for (;;) {
            const config::Station& station = *current->station;
            spdlog::info("config {}: station {}, {} DUT slots", source, station.name, station.duts.size());
            for (const auto& w : current->warnings) spdlog::warn("{}", w);
            std::optional<config::Loaded> next;
            const Outcome outcome = serve(station, o, signals, port, next, source);
            if (outcome != Outcome::reload) return outcome == Outcome::stopped ? 0 : 1;
            current = std::move(next);
        }
    } catch (const std::exception& e) {
        spdlog::critical("{}", e.what());
        return 1;
    }
}
