// Two stations (real tiltbenchd, virtual time) replicate 50 runs each to a
// real PostgreSQL of the test's own while it is killed mid-stream
// (pg_ctl stop -m immediate) and restarted, one station's line is cut by a
// TCP proxy for a while, and the other station is killed with kill -9 in
// the middle of a run and started again. Afterwards every row of both is in
// PostgreSQL exactly once, value for value; runs went on completing while
// PostgreSQL was down (no sweep waits on replication); the lag shows in
// /health, /api/v1/station, `tiltbench station` and /metrics.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <httplib.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <map>
#include <set>
#include <thread>

#include "daemon_process.hpp"
#include "pg_server.hpp"
#include "prometheus.hpp"
#include "raw_db.hpp"
#include "station_history.hpp"
#include "tcp_proxy.hpp"
#include "temp_dir.hpp"
#include "mappers.hpp"
#include "tiltbench/central/pg.hpp"
#include "tiltbench/daemon/api.hpp"
#include "tiltbench/daemon/central_api.hpp"
#include "tiltbench/config/config.hpp"
#include "tiltbench/db/determination_row.hpp"
#include "tiltbench/db/lot_statistics.hpp"

using namespace tiltbench::testing_support;
using nlohmann::json;

namespace {

// One station: its folder, config and daemon, and the runs it made.
class Station {
public:
    Station(const std::string& name, const std::string& conninfo, const std::function<void(json&)>& edit = {})
        : name_(name), dir_("tiltbench-station") {
        auto j = json::parse(tiltbench::config::default_station_json());
        if (edit) edit(j);
        j["station"] = name;
        j["replication"] = {{"postgresql", conninfo}, {"timeout_s", 2}, {"batch_rows", 400}};
        std::ofstream(config_path()) << j.dump(2);
        start();
    }
    std::string config_path() const { return (dir_ / "station.json").string(); }
    std::string db_path() const { return (dir_ / "t.db").string(); }
    void start() {
        d_ = std::make_unique<DaemonProcess>(TILTBENCHD, dir_.str(), std::vector<std::string>{"--virtual-time", "--config", config_path()});
        http_ = std::make_unique<httplib::Client>("127.0.0.1", d_->port);
        http_->set_read_timeout(10, 0);
    }
    void kill9() { d_->kill9(); }
    int terminate() { return d_->terminate(); }
    // The answer, or {} when there is none (a station restarting, a read
    // timed out under load): never null, whose value() throws, which in
    // the test's own threads would abort the whole test binary.
    json get(const std::string& path) {
        auto r = http_->Get(path.c_str());
        auto j = r && r->status == 200 ? json::parse(r->body, nullptr, false) : json::object();
        return j.is_object() ? j : json::object();
    }
    // The points its first sweep has so far (0: none, or no answer).
    int points(std::int64_t run) {
        const auto j = get("/api/v1/sweeps/" + std::to_string(run));
        return j.contains("sweeps") && j["sweeps"].is_array() && !j["sweeps"].empty() && j["sweeps"][0].is_object()
                   ? j["sweeps"][0].value("points", 0)
                   : 0;
    }
    std::string text(const std::string& path) {
        auto r = http_->Get(path.c_str());
        return r ? r->body : "";
    }
    std::int64_t post(const std::string& path, const json& body) {
        auto r = http_->Post(path.c_str(), {{"Authorization", "Bearer " + d_->token}}, body.dump(), "application/json");
        if (!r || (r->status != 202 && r->status != 200)) {
            ADD_FAILURE() << name_ << ": POST " << path << ": " << (r ? r->body : "no answer");
            return 0;
        }
        return json::parse(r->body).value("id", std::int64_t{0});
    }
    // A POST whose refusal is an answer, not a failure: its status (0: no answer).
    int post_status(const std::string& path) {
        auto r = http_->Post(path.c_str(), {{"Authorization", "Bearer " + d_->token}}, "{}", "application/json");
        return r ? r->status : 0;
    }
    std::string state(std::int64_t run) { return get("/api/v1/sweeps/" + std::to_string(run)).value("state", ""); }
    bool wait_for(std::int64_t run, const std::string& want, double timeout_s = 60) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (std::chrono::steady_clock::now() < until) {
            if (state(run) == want) return true;
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        return false;
    }
    // A run of three devices of this station's lot; the id once completed.
    std::int64_t run(int k) {
        const std::string p = name_ + "-" + std::to_string(k % 7) + "-";
        const auto id = post("/api/v1/sweeps", {{"devices", {p + "1", p + "2", "SHARED-" + std::to_string(k % 3)}},
                                                {"lot", "L-LAB"},
                                                {"part_number", "MA-100"},
                                                {"profile", "quick"},
                                                {"operator", "alice"}});
        EXPECT_TRUE(wait_for(id, "completed")) << name_ << " run " << id << ": " << state(id);
        ++completed;
        return id;
    }
    // Its /health's replication part, {} when there is no answer (never null:
    // value() on null throws, and a throw in the test body while its run
    // threads live ends the binary without a word).
    json replication() {
        const auto r = get("/api/v1/health").value("replication", json::object());
        return r.is_object() ? r : json::object();
    }
    // Until the station's outbox is empty (read in its SQLite: /health's
    // backlog is as of the replicator's last look, up to its idle interval
    // old) and the last batch went without an error (true), or 60 s.
    bool drained() {
        for (int i = 0; i < 3000; ++i) {
            const auto r = replication();
            if (r.is_object() && r.value("last_error", "x").empty() && r.value("sent_rows", 0) > 0 &&
                RawDb(db_path()).value("SELECT COUNT(*) FROM outbox") == "0" && replication().value("backlog_rows", -1) == 0)
                return true;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        return false;
    }
    const std::string& name() const { return name_; }
    int port() const { return d_->port; }
    const TempDir& dir() const { return dir_; }
    std::atomic<int> completed{0};

private:
    std::string name_;
    TempDir dir_;
    std::unique_ptr<DaemonProcess> d_;
    std::unique_ptr<httplib::Client> http_;
};

void wait_until(const std::function<bool()>& f, double timeout_s = 120) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (!f() && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(10));
}

}  // namespace

TEST(StationReplication, TwoStationsFiftyRunsEachThroughACrashACutAndAKillArriveExactlyOnce) {
    PgServer server;
    TcpProxy proxy(server.port());
    Station a("bench-a", "host=127.0.0.1 port=" + std::to_string(proxy.port()) + " dbname=lab user=postgres");
    Station b("bench-b", server.conninfo());
    constexpr int kRuns = 50;
    std::atomic<int> completed_while_down{0};
    std::atomic<bool> down{false};
    // std::jthread: a throw in the body below stops and joins them (a
    // joinable std::thread would end the binary with "terminate called
    // without an active exception", and the throw's text lost).
    std::jthread ta([&](std::stop_token stop) {
        for (int k = 0; k < kRuns && !stop.stop_requested(); ++k) {
            a.run(k);
            if (down) ++completed_while_down;
        }
    });
    std::jthread tb([&](std::stop_token stop) {
        bool killed = false;
        for (int k = 0; k < kRuns && !stop.stop_requested(); ++k) {
            if (k < 25 || killed) {
                b.run(k);
                if (down) ++completed_while_down;
                continue;
            }
            // kill -9 in the middle of a run, then the run resumed and
            // completed. The run is paused first, so the kill cannot come
            // after its end (under load a run's last points were taken
            // between "2 points" being seen and the kill); a run that ended
            // before the pause took is run k, and the next one is tried.
            // The pause waits for the first point: a pause that arrives
            // during the preflight is honoured before any point is taken
            // (under load it did), and the kill is to come mid-run.
            const auto id = b.post("/api/v1/sweeps", {{"devices", {"K1", "K2"}}, {"lot", "L-LAB"}, {"part_number", "MA-100"},
                                                      {"profile", "quick"}, {"operator", "bob"}});
            wait_until([&] { return b.points(id) >= 1 || b.state(id) == "completed"; }, 60);
            const bool pausing = b.post_status("/api/v1/sweeps/" + std::to_string(id) + "/pause") == 200;
            std::string st;
            wait_until([&] { return (st = b.state(id)) == "paused" || st == "completed"; }, 60);
            if (!pausing || st != "paused") {
                EXPECT_TRUE(b.wait_for(id, "completed")) << b.state(id);
                ++b.completed;
                continue;
            }
            EXPECT_GE(b.points(id), 1);
            b.kill9();
            killed = true;
            b.start();
            EXPECT_EQ(b.state(id), "interrupted");
            b.post("/api/v1/sweeps/" + std::to_string(id) + "/resume", json::object());
            EXPECT_TRUE(b.wait_for(id, "completed")) << b.state(id);
            ++b.completed;
        }
        EXPECT_TRUE(killed) << "no run of station b could be paused in its course to be killed";
    });

    // PostgreSQL killed as a crash with both stations sweeping.
    wait_until([&] { return a.completed >= 10 && b.completed >= 10; });
    server.stop("immediate");
    down = true;
    // The stations go on completing runs: nothing waits on the lab database.
    // Runs complete faster than the replicator's next look (idle_s), so the
    // wait is also for station b to have found the server gone, which it must
    // within its deadline.
    wait_until([&] { return completed_while_down >= 4 && !b.replication().value("connected", true); });
    EXPECT_GE(completed_while_down.load(), 4);
    const auto lag = b.replication();
    EXPECT_FALSE(lag.value("connected", true)) << lag.dump();
    EXPECT_GT(lag.value("backlog_rows", 0), 0) << lag.dump();
    EXPECT_TRUE(lag.contains("oldest_age_s") && lag["oldest_age_s"].is_number()) << lag.dump();
    EXPECT_NE(lag.value("last_error", "").find("PostgreSQL at"), std::string::npos) << lag.dump();
    const auto metrics = b.text("/metrics");
    EXPECT_EQ(promtool_check(metrics, b.dir().path()), "");
    const auto m = samples(metrics);
    EXPECT_EQ(m.at("tiltbench_replication_connected"), 0);
    EXPECT_GT(m.at("tiltbench_replication_backlog_rows"), 0);
    EXPECT_GT(m.at("tiltbench_replication_failures_total"), 0);
    down = false;
    server.start();

    // Station a's line cut for a while (nothing answers, nothing closes).
    wait_until([&] { return a.completed >= 35; });
    const auto failures_before = a.replication().value("failures", 0);
    proxy.cut();
    const int at_cut = a.completed;
    // Cut until the replicator has given up on the line at least once (its 2 s deadline) and three more runs are done.
    wait_until([&] { return a.completed >= at_cut + 3 && a.replication().value("failures", 0) > failures_before; }, 60);
    EXPECT_GE(a.completed.load(), at_cut + 3);
    const auto cut = a.replication();
    EXPECT_GT(cut.value("failures", 0), failures_before) << cut.dump();
    EXPECT_FALSE(cut.value("connected", true)) << cut.dump();
    proxy.restore();

    ta.join();
    tb.join();
    ASSERT_TRUE(a.drained()) << a.replication().dump();
    ASSERT_TRUE(b.drained()) << b.replication().dump();
    const auto st = a.get("/api/v1/station")["replication"];
    EXPECT_TRUE(st.value("connected", false)) << st.dump();
    EXPECT_GT(st.value("sent_rows", 0), 0) << st.dump();
    std::string shown;
    if (FILE* p = popen((std::string(TILTBENCH_CLI) + " station --url http://127.0.0.1:" + std::to_string(a.port()) + " 2>&1").c_str(), "r")) {
        char buf[512];
        while (std::fgets(buf, sizeof buf, p)) shown += buf;
        pclose(p);
    }
    EXPECT_NE(shown.find("replication: to 127.0.0.1:" + std::to_string(proxy.port()) + " db lab, connected; 0 row(s) waiting"),
              std::string::npos)
        << shown;
    EXPECT_EQ(a.terminate(), 0);
    EXPECT_EQ(b.terminate(), 0);

    auto pg = tiltbench::central::Connection::open(server.conninfo(), 10);
    expect_replicated(a.db_path(), pg, "bench-a");
    expect_replicated(b.db_path(), pg, "bench-b");
    for (const char* s : {"bench-a", "bench-b"}) {
        const auto runs = pg.query("runs", "SELECT COUNT(*), COUNT(*) FILTER (WHERE NOT EXISTS (SELECT 1 FROM sweeps s WHERE "
                                           "s.station = r.station AND s.run_id = r.id AND s.status <> 'completed')) FROM runs r WHERE station = $1",
                                   {s});
        EXPECT_EQ(runs.rows.at(0).at(0), std::to_string(kRuns)) << s;
        EXPECT_EQ(runs.rows.at(0).at(1), std::to_string(kRuns)) << s << ": every run's sweeps completed in the lab database";
    }
}

namespace {

// GET on a central service, with or without its token.
struct Answer {
    int status = 0;
    std::string body;
    json j() const { return json::parse(body, nullptr, false); }
};
Answer central_get(int port, const std::string& path, const std::string& token, const std::string& method = "GET") {
    httplib::Client c("127.0.0.1", port);
    c.set_read_timeout(20, 0);
    httplib::Headers h;
    if (!token.empty()) h.emplace("Authorization", "Bearer " + token);
    auto r = method == "GET" ? c.Get(path.c_str(), h) : c.Post(path.c_str(), h, "{}", "application/json");
    return r ? Answer{r->status, r->body} : Answer{};
}

// The lot's members as the union of the stations' SQLite files gives them:
// each serial's latest determination in the lot on either station by
// decided_utc (a tie by arrival in the lab database, its lab id); of the
// others, each decided one whose sweep no later one of its station uses
// again is a retest; all named by their lab ids (read from PostgreSQL).
tiltbench::db::LotMembers union_members(const std::vector<std::pair<std::string, std::string>>& stations, const std::string& lot,
                                        tiltbench::central::Connection& pg) {
    namespace db = tiltbench::db;
    using Key = std::pair<std::string, std::int64_t>;
    std::map<Key, std::int64_t> sweep_lab, run_lab, determination_lab;
    for (const auto& r : pg.query("lab ids", "SELECT station, id, lab_id FROM sweeps").rows) sweep_lab[{*r[0], std::stoll(*r[1])}] = std::stoll(*r[2]);
    for (const auto& r : pg.query("lab ids", "SELECT station, id, lab_id FROM runs").rows) run_lab[{*r[0], std::stoll(*r[1])}] = std::stoll(*r[2]);
    for (const auto& r : pg.query("lab ids", "SELECT station, id, lab_id FROM determinations").rows)
        determination_lab[{*r[0], std::stoll(*r[1])}] = std::stoll(*r[2]);
    struct Candidate {
        db::Determination d;  // its ids the lab's
        std::string station;
        std::vector<std::int64_t> station_sweeps;  // its sweeps' ids at the station
        std::int64_t station_sweep = 0;
        db::HistoryEntry judged;  // its judged sweep
    };
    std::map<std::string, std::vector<Candidate>> by_serial;
    db::OpenOptions ro;
    ro.read_only = true;
    for (const auto& [station, path] : stations) {
        auto s = db::Store::open(path, ro);
        for (const auto& dev : s.devices("", "", 1000)) {
            std::map<std::int64_t, db::HistoryEntry> sweeps;
            for (auto& h : s.device_history(dev.serial, {1000, 0})) sweeps[h.sweep.id] = h;
            for (auto d : s.device_determinations(dev.serial, 1000)) {
                if (d.lot != lot) continue;
                Candidate c;
                c.station = station;
                c.station_sweeps = d.sweep_ids;
                c.station_sweep = d.sweep_id;
                c.judged = sweeps.at(d.sweep_id);
                d.id = determination_lab.at({station, d.id});
                d.sweep_id = sweep_lab.at({station, d.sweep_id});
                d.run_id = run_lab.at({station, d.run_id});
                for (auto& id : d.sweep_ids) id = sweep_lab.at({station, id});
                if (d.supersedes) d.supersedes = determination_lab.at({station, *d.supersedes});
                c.d = std::move(d);
                by_serial[dev.serial].push_back(std::move(c));
            }
        }
    }
    db::LotMembers out;
    out.part_number = "MA-100";
    for (auto& [serial, cs] : by_serial) {
        std::sort(cs.begin(), cs.end(), [](const Candidate& x, const Candidate& y) {
            return x.d.decided_utc != y.d.decided_utc ? x.d.decided_utc > y.d.decided_utc : x.d.id > y.d.id;
        });
        const auto& m = cs.front();
        db::LotMember lm;
        lm.serial = serial;
        lm.sweep_id = m.d.sweep_id;
        lm.run_id = m.d.run_id;
        lm.finished_utc = m.judged.sweep.finished_utc;
        lm.operator_name = m.judged.sweep.operator_name;
        lm.station = m.station;
        lm.verdict = db::verdict_of(m.d);
        lm.determination = m.d;
        lm.estimates = m.judged.estimates;
        out.members.push_back(std::move(lm));
        std::set<std::pair<std::string, std::int64_t>> used;
        for (std::size_t i = 0; i < cs.size(); ++i) {
            const auto& c = cs[i];
            if (i > 0 && c.d.state != db::DeterminationState::pending && c.d.state != db::DeterminationState::review &&
                !used.count({c.station, c.station_sweep})) out.earlier[serial].push_back(c.d.sweep_id);
            for (const auto id : c.station_sweeps) used.insert({c.station, id});
        }
    }
    return out;
}

}  // namespace

// The lab's read API (tiltbenchd --central) over what two stations sent:
// the lot statistics are those of the union of the stations' SQLite files
// (each device's latest determination on either station), a device's
// history has its sweeps from both, the runs list has every run once under
// its lab id, and `tiltbench --url` reads it as it reads a station. Writes
// are refused, reads need the token, and the lab database stopped is a 503
// until it is back.
TEST(CentralService, ServesTheUnionOfTheStationsAndRefusesWrites) {
    PgServer server;
    Station a("bench-a", server.conninfo());
    Station b("bench-b", server.conninfo());
    constexpr int kRuns = 6;
    for (int k = 0; k < kRuns; ++k) {  // in turn: the SHARED devices are retested on one station, then the other
        a.run(k);
        b.run(k);
    }
    ASSERT_TRUE(a.drained()) << a.replication().dump();
    ASSERT_TRUE(b.drained()) << b.replication().dump();
    const auto station_a_lot = a.get("/api/v1/lots/L-LAB");
    EXPECT_EQ(a.terminate(), 0);
    EXPECT_EQ(b.terminate(), 0);

    TempDir dir("tiltbench-central");
    DaemonProcess c(TILTBENCHD, dir.str(), {"--central", "--postgresql", server.conninfo()});
    const auto health = central_get(c.port, "/api/v1/health", "");
    EXPECT_EQ(health.status, 200) << health.body;  // liveness needs no token
    EXPECT_EQ(health.j().value("role", ""), "central");
    EXPECT_EQ(central_get(c.port, "/api/v1/lots", "").status, 401);

    // Lot statistics: the union's.
    auto pg = tiltbench::central::Connection::open(server.conninfo(), 10);
    const auto members = union_members({{"bench-a", a.db_path()}, {"bench-b", b.db_path()}}, "L-LAB", pg);
    const auto lot = central_get(c.port, "/api/v1/lots/L-LAB", c.token);
    ASSERT_EQ(lot.status, 200) << lot.body;
    auto got = lot.j();
    std::vector<std::string> estimators;
    for (const auto& [name, e] : got["estimators"].items()) estimators.push_back(name);
    ASSERT_FALSE(estimators.empty());
    auto want = tiltbench::daemon::mappers::lot_statistics(tiltbench::db::lot_statistics_of("L-LAB", members, estimators));
    got.erase("since_utc");
    got.erase("until_utc");
    EXPECT_EQ(got["release"]["signatures"], json::array());  // the route's own: the lot's release (none signed here)
    got.erase("release");
    EXPECT_EQ(got.dump(1), want.dump(1));
    // The same, by hand where it is simple: 6 run prefixes x 2 devices on each station and 3 shared ones, each once.
    EXPECT_EQ(got.value("devices", 0), 27);
    EXPECT_EQ(members.members.size(), 27u);
    EXPECT_EQ(station_a_lot.value("devices", 0), 15);  // one station alone sees its own 12 and the 3 shared
    double sum = 0;
    int n = 0;
    for (const auto& m : members.members)
        if (const auto* e = m.estimate("sine_fit"); e && e->ok && e->misalignment_deg) {
            sum += *e->misalignment_deg;
            ++n;
        }
    ASSERT_GT(n, 0);
    bool found = false;
    for (const auto& [name, e] : got["estimators"].items()) {
        if (name != "sine_fit") continue;
        found = true;
        EXPECT_NEAR(e["mean_deg"].get<double>(), sum / n, 1e-12);
    }
    EXPECT_TRUE(found) << got.dump();
    ASSERT_EQ(members.earlier.count("SHARED-0"), 1u);
    EXPECT_EQ(members.earlier.at("SHARED-0").size(), 3u);  // swept 4 times across the two: the latest and 3 retests

    // The lots list and the part's trend count the same members (lab_lot_determination, kept by a trigger).
    const auto lots = central_get(c.port, "/api/v1/lots", c.token).j();
    ASSERT_EQ(lots["lots"].size(), 1u) << lots.dump();
    EXPECT_EQ(lots["lots"][0].value("devices", 0), 27);
    EXPECT_EQ(lots["lots"][0].value("sweeps", 0), 2 * kRuns * 3);
    EXPECT_EQ(lots["lots"][0].value("judged", -1), got["spec"].value("judged", -2));
    EXPECT_EQ(lots["lots"][0].value("passed", -1), got["spec"].value("passed", -2));
    const auto trend = central_get(c.port, "/api/v1/parts/MA-100/lots", c.token).j();
    ASSERT_EQ(trend["lots"].size(), 1u) << trend.dump();
    EXPECT_EQ(trend["lots"][0].value("devices", 0), 27);
    EXPECT_NEAR(trend["lots"][0]["cpk"].get<double>(), got["spec"]["cpk"].get<double>(), 1e-12);  // the same sums in another order

    // The figures, drawn from the lab's rows as a station draws its own.
    for (const auto& [path, name] : std::vector<std::pair<std::string, std::string>>{
             {"/api/v1/lots/L-LAB/plots/histogram.svg", "lot"},
             {"/api/v1/devices/SHARED-0/plots/history.svg", "device"},
             {"/api/v1/parts/MA-100/plots/trend.svg", "part"}}) {
        const auto svg = central_get(c.port, path, c.token);
        EXPECT_EQ(svg.status, 200) << path << ": " << svg.body;
        EXPECT_EQ(svg.body.rfind("<svg", 0), 0u) << path << ": " << svg.body.substr(0, 200);
        std::ofstream("screenshots/central-" + name + ".svg") << svg.body;
    }
    // The histogram draws every member of the union: its subtitle counts them.
    const auto histogram = central_get(c.port, "/api/v1/lots/L-LAB/plots/histogram.svg", c.token).body;
    EXPECT_NE(histogram.find(">27 devices (latest determination each)"), std::string::npos) << histogram.substr(0, 600);

    // A shared device's determinations from both stations, newest first, and one by its lab id.
    const auto dets = central_get(c.port, "/api/v1/devices/SHARED-0/determinations", c.token).j();
    ASSERT_EQ(dets["determinations"].size(), 4u) << dets.dump();
    const auto newest = dets["determinations"][0];
    const auto one = central_get(c.port, "/api/v1/determinations/" + std::to_string(newest["id"].get<long long>()), c.token);
    ASSERT_EQ(one.status, 200) << one.body;
    EXPECT_EQ(one.j()["serial"], "SHARED-0");
    EXPECT_EQ(one.j()["sweeps"], newest["sweeps"]);
    EXPECT_TRUE(one.j()["superseded_by"].is_null());
    // The engineer's queue on the lab: a determination is in it exactly when nothing supersedes it (each station's own).
    const auto queue = central_get(c.port, "/api/v1/determinations?state=pass,fail,no_verdict,pending,review&limit=1000", c.token).j();
    std::set<long long> open;
    for (const auto& q : queue["determinations"]) open.insert(q["id"].get<long long>());
    EXPECT_FALSE(open.empty());
    for (const auto& x : dets["determinations"]) {
        const auto rec = central_get(c.port, "/api/v1/determinations/" + std::to_string(x["id"].get<long long>()), c.token).j();
        EXPECT_EQ(open.count(x["id"].get<long long>()) == 1, rec["superseded_by"].is_null()) << rec.dump();
    }
    EXPECT_EQ(central_get(c.port, "/api/v1/determinations/99999999", c.token).status, 404);
    EXPECT_EQ(central_get(c.port, "/api/v1/determinations/x", c.token).status, 400);

    // A shared device's history: its sweeps from both stations, newest first.
    const auto hist = central_get(c.port, "/api/v1/devices/SHARED-0/history", c.token).j();
    ASSERT_TRUE(hist.contains("sweeps")) << hist.dump();
    std::set<std::string> seen_on;
    std::string last = "~";
    for (const auto& s : hist["sweeps"]) {
        seen_on.insert(s.value("station", ""));
        EXPECT_LE(s.value("started_utc", ""), last);
        last = s.value("started_utc", "");
    }
    EXPECT_EQ(hist["sweeps"].size(), 4u);
    EXPECT_EQ(seen_on, (std::set<std::string>{"bench-a", "bench-b"}));

    // Every run once, under its lab id; a run's record by it.
    const auto runs = central_get(c.port, "/api/v1/sweeps?limit=100", c.token).j();
    ASSERT_EQ(runs["runs"].size(), 2u * kRuns) << runs.dump();
    std::set<std::int64_t> ids;
    for (const auto& r : runs["runs"]) ids.insert(r.value("id", std::int64_t{0}));
    EXPECT_EQ(ids.size(), 2u * kRuns);
    const auto first = runs["runs"].back();
    const auto rec = central_get(c.port, "/api/v1/sweeps/" + std::to_string(first.value("id", 0)), c.token).j();
    EXPECT_EQ(rec.value("station", ""), first.value("station", "")) << rec.dump();
    EXPECT_EQ(rec.value("state", ""), "completed");
    EXPECT_EQ(rec["sweeps"].size(), 3u);

    // The CLI against it, unchanged.
    std::string shown;
    const std::string cli = std::string(TILTBENCH_CLI) + " lot show L-LAB --url http://127.0.0.1:" + std::to_string(c.port) +
                            " --token-file " + dir.str() + "/token 2>&1; echo exit=$?";
    if (FILE* p = popen(cli.c_str(), "r")) {
        char buf[512];
        while (std::fgets(buf, sizeof buf, p)) shown += buf;
        pclose(p);
    }
    EXPECT_NE(shown.find("L-LAB"), std::string::npos) << shown;
    EXPECT_NE(shown.find("exit=0"), std::string::npos) << shown;
    std::filesystem::create_directories("screenshots");  // in the build folder: what a person reads, looked at
    std::ofstream("screenshots/central-lot-show.txt") << "$ tiltbench lot show L-LAB --url <central>\n" << shown;

    // The web page: the station's document and script, open (the script asks for the token);
    // /api/v1/station tells it this is the lab's, with the stations that sent.
    const auto page = central_get(c.port, "/lots/L-LAB", "");
    EXPECT_EQ(page.status, 200);
    EXPECT_NE(page.body.find("/assets/app.js"), std::string::npos) << page.body.substr(0, 400);
    EXPECT_EQ(central_get(c.port, "/assets/app.js", "").status, 200);
    const auto info = central_get(c.port, "/api/v1/station", c.token).j();
    EXPECT_EQ(info.value("role", ""), "central") << info.dump();
    ASSERT_EQ(info["stations"].size(), 2u) << info.dump();
    EXPECT_EQ(info["stations"][0].value("station", ""), "bench-a");
    EXPECT_EQ(info["stations"][0].value("runs", 0), kRuns);

    // Writes refused, station-only routes named as such, unknown ones 404.
    const auto start = central_get(c.port, "/api/v1/sweeps", c.token, "POST");
    EXPECT_EQ(start.status, 405) << start.body;
    EXPECT_NE(start.body.find("read-only"), std::string::npos) << start.body;
    EXPECT_EQ(central_get(c.port, "/api/v1/sweeps/1/abort", c.token, "POST").status, 405);
    const auto prompt = central_get(c.port, "/api/v1/prompts/current", c.token);
    EXPECT_EQ(prompt.status, 404);
    EXPECT_NE(prompt.body.find("station"), std::string::npos) << prompt.body;
    EXPECT_EQ(central_get(c.port, "/api/v1/nothing", c.token).status, 404);
    EXPECT_EQ(central_get(c.port, "/api/v1/lots/NO-SUCH-LOT", c.token).status, 404);

    // One route table for both services: the lab's OpenAPI lists exactly the routes it serves, all of them
    // the station's too; every station route it does not serve is refused as the station's (404) or as a
    // write (405), never answered and never "no such route".
    const auto lab_doc = central_get(c.port, "/api/v1/openapi.json", c.token).j();
    std::set<std::string> lab_listed;
    for (auto it = lab_doc["paths"].begin(); it != lab_doc["paths"].end(); ++it)
        for (auto m = it.value().begin(); m != it.value().end(); ++m) lab_listed.insert((m.key() == "get" ? "GET " : m.key() + " ") + it.key());
    const auto lab_routes = tiltbench::daemon::CentralApi::routes(), station_routes = tiltbench::daemon::Api::routes();
    EXPECT_EQ(lab_listed, std::set<std::string>(lab_routes.begin(), lab_routes.end()));
    const std::set<std::string> station_set(station_routes.begin(), station_routes.end());
    for (const auto& r : lab_routes) EXPECT_TRUE(station_set.count(r)) << r << " is the lab's but not the station's";
    std::size_t refused = 0;
    for (const auto& r : station_routes) {
        if (lab_listed.count(r)) continue;
        const auto space = r.find(' ');
        std::string path = r.substr(space + 1);
        for (const char* p : {"{id}", "{serial}", "{lot}"})
            if (auto at = path.find(p); at != std::string::npos) path.replace(at, std::string(p).size(), "1");
        const auto res = central_get(c.port, path, c.token, r.substr(0, space));
        EXPECT_TRUE(res.status == 404 || res.status == 405) << r << ": " << res.status << " " << res.body;
        EXPECT_EQ(res.body.find("no such route"), std::string::npos) << r << ": " << res.body;
        ++refused;
    }
    EXPECT_GE(refused, 16u);  // the bench's: sweeps started and controlled, campaigns, prompts, fixture, events, metrics

    // The audit log lab-wide: every station's starts, newest first by lab id, each naming its station and its
    // run by the run's lab id (whose record is that station's); the cursor pages it, ?run= filters by lab id.
    const auto audit = central_get(c.port, "/api/v1/audit?limit=100", c.token).j();
    ASSERT_TRUE(audit["entries"].is_array()) << audit.dump();
    std::map<std::string, int> starts;
    std::set<long long> started_runs;
    long long previous = std::numeric_limits<long long>::max();
    for (const auto& e : audit["entries"]) {
        EXPECT_LT(e["id"].get<long long>(), previous) << audit.dump();
        previous = e["id"].get<long long>();
        if (e.value("action", "") != "POST /api/v1/sweeps") continue;
        ++starts[e.value("station", "")];
        ASSERT_TRUE(e["run_id"].is_number()) << e.dump();
        started_runs.insert(e["run_id"].get<long long>());
        const auto run = central_get(c.port, "/api/v1/sweeps/" + std::to_string(e["run_id"].get<long long>()), c.token).j();
        EXPECT_EQ(run.value("station", "?"), e.value("station", "")) << e.dump();
    }
    EXPECT_EQ(starts["bench-a"], kRuns) << audit.dump();
    EXPECT_EQ(starts["bench-b"], kRuns) << audit.dump();
    EXPECT_EQ(started_runs.size(), 2u * kRuns);
    const auto audit_page = central_get(c.port, "/api/v1/audit?limit=5", c.token).j();
    ASSERT_EQ(audit_page["entries"].size(), 5u) << audit_page.dump();
    const auto next = central_get(c.port, "/api/v1/audit?limit=5&before=" + std::to_string(audit_page["next_before"].get<long long>()),
                                  c.token).j();
    ASSERT_FALSE(next["entries"].empty()) << next.dump();
    EXPECT_EQ(next["entries"][0], audit["entries"][5]);
    const long long one_run = *started_runs.begin();
    const auto of_run = central_get(c.port, "/api/v1/audit?run=" + std::to_string(one_run), c.token).j();
    ASSERT_FALSE(of_run["entries"].empty()) << of_run.dump();
    for (const auto& e : of_run["entries"]) EXPECT_EQ(e["run_id"].get<long long>(), one_run) << e.dump();
    // tiltbench audit --url <lab>: each line names its station.
    const std::string audit_file = dir.str() + "/audit.txt";
    const std::string audit_cli = std::string(TILTBENCH_CLI) + " audit --limit 100 --url http://127.0.0.1:" +
                                  std::to_string(c.port) + " --token-file " + dir.str() + "/token > " + audit_file + " 2>&1";
    EXPECT_EQ(std::system(audit_cli.c_str()), 0) << audit_cli;
    std::ifstream audit_in(audit_file);
    const std::string audit_text((std::istreambuf_iterator<char>(audit_in)), std::istreambuf_iterator<char>());
    EXPECT_NE(audit_text.find("  bench-a  "), std::string::npos) << audit_text;
    EXPECT_NE(audit_text.find("  bench-b  "), std::string::npos) << audit_text;
    EXPECT_NE(audit_text.find("POST /api/v1/sweeps  ok 202  run "), std::string::npos) << audit_text;

    // Each station's hash chain came with its rows: intact in the lab's copy; a
    // point's reading changed there by one ulp is found and named (its station,
    // table and row), by the route and by tiltbench db verify --url.
    auto verified = central_get(c.port, "/api/v1/verify", c.token);
    ASSERT_EQ(verified.status, 200) << verified.body;
    ASSERT_EQ(verified.j()["stations"].size(), 2u) << verified.body;
    const auto first_walk = verified.j();  // kept: a loop over a part of a temporary would read freed memory
    for (const auto& st : first_walk["stations"]) {
        EXPECT_EQ(st["intact"], true) << st.dump();
        EXPECT_GT(st["rows"].get<long long>(), 100) << st.dump();
    }
    const auto tampered_sweep = pg.query("a sweep of bench-b", "SELECT MIN(sweep_id) FROM points WHERE station = 'bench-b'").rows.at(0).at(0).value_or("0");
    pg.exec("change a point in the lab's copy", "UPDATE points SET output_v = output_v * (1 + 2.3e-16) WHERE station = 'bench-b' AND sweep_id = " +
                                                    tampered_sweep + " AND seq = 3");
    verified = central_get(c.port, "/api/v1/verify", c.token);
    ASSERT_EQ(verified.status, 200) << verified.body;
    const auto second_walk = verified.j();
    for (const auto& st : second_walk["stations"]) {
        if (st["station"] == "bench-a") {
            EXPECT_EQ(st["intact"], true) << st.dump();
            continue;
        }
        EXPECT_EQ(st["intact"], false) << st.dump();
        EXPECT_EQ(st["break"]["table"], "points") << st.dump();
        EXPECT_EQ(st["break"]["row"], "(" + tampered_sweep + ", 3)") << st.dump();
    }
    const std::string verify_file = dir.str() + "/verify.txt";
    const std::string verify_cli = std::string(TILTBENCH_CLI) + " db verify --url http://127.0.0.1:" + std::to_string(c.port) +
                                   " --token-file " + dir.str() + "/token > " + verify_file + " 2>&1";
    const int verify_status = std::system(verify_cli.c_str());
    EXPECT_TRUE(WIFEXITED(verify_status) && WEXITSTATUS(verify_status) == 1) << verify_cli;
    std::ifstream verify_in(verify_file);
    const std::string verify_text((std::istreambuf_iterator<char>(verify_in)), std::istreambuf_iterator<char>());
    EXPECT_NE(verify_text.find("station bench-a: intact, "), std::string::npos) << verify_text;
    EXPECT_NE(verify_text.find("station bench-b: the chain is broken at table points, row (" + tampered_sweep + ", 3): its bytes no longer hash"),
              std::string::npos)
        << verify_text;

    // The lab database away: 503 naming it; back: answers again.
    server.stop("fast");
    const auto away = central_get(c.port, "/api/v1/lots", c.token);
    EXPECT_EQ(away.status, 503) << away.body;
    EXPECT_NE(away.body.find("lab_database_unavailable"), std::string::npos) << away.body;
    server.start();
    Answer back;
    for (int i = 0; i < 100 && back.status != 200; ++i) {
        back = central_get(c.port, "/api/v1/lots", c.token);
        if (back.status != 200) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    EXPECT_EQ(back.status, 200) << back.body;
    EXPECT_EQ(c.terminate(), 0);
}

namespace {

// `text` with each of `ids` (from -> to) put for its word: "run 3" -> "run 12".
std::string with_ids(std::string text, const std::vector<std::pair<std::string, std::string>>& ids) {
    for (const auto& [from, to] : ids)
        for (std::size_t at = text.find(from); at != std::string::npos; at = text.find(from, at + to.size()))
            text.replace(at, from.size(), to);
    return text;
}

// Where two texts part: the line of each (for a failure message that is not two whole documents).
std::string first_difference(const std::string& got, const std::string& want) {
    std::size_t at = 0;
    while (at < got.size() && at < want.size() && got[at] == want[at]) ++at;
    const auto line = [&](const std::string& t) {
        const auto b = t.rfind('\n', at == 0 ? 0 : at - 1);
        const auto from = b == std::string::npos ? 0 : b + 1;
        return t.substr(from, t.find('\n', at) - from);
    };
    return "at byte " + std::to_string(at) + ":\n got: " + line(got) + "\nwant: " + line(want);
}

std::string lab_id_of(tiltbench::central::Connection& pg, const char* table, const std::string& station, std::int64_t id) {
    const auto r = pg.query("lab id", std::string("SELECT lab_id FROM ") + table + " WHERE station = $1 AND id = $2::bigint",
                            {station, std::to_string(id)});
    return r.rows.empty() ? "?" : r.rows.at(0).at(0).value_or("?");
}

}  // namespace

// A sweep's record as the lab serves it is the station's own, under lab ids:
// the points CSV, the paper's four figures and the certificate of a
// reversal pair's second sweep are the station's answers, byte for byte,
// once its run and sweep ids are put as the lab numbers them; the device's
// misalignment vector and its entry in the devices list are the station's.
// Station b runs first, so that no lab id is station a's own number.
TEST(CentralService, ASweepsPointsFiguresCertificateAndVectorAreTheStationsOwn) {
    PgServer server;
    Station a("bench-a", server.conninfo());
    Station b("bench-b", server.conninfo());
    b.run(0);
    ASSERT_TRUE(b.drained()) << b.replication().dump();
    const json body = {{"devices", {"RV-1", "RV-2", "RV-3"}}, {"lot", "L-REV"}, {"part_number", "MA-100"},
                       {"profile", "quick"}, {"operator", "alice"}};
    const auto r0 = a.post("/api/v1/sweeps", body);
    ASSERT_TRUE(a.wait_for(r0, "completed")) << a.state(r0);
    auto second = body;
    second["orientation"] = 180;
    second["partner"] = r0;
    const auto r1 = a.post("/api/v1/sweeps", second);
    ASSERT_TRUE(a.wait_for(r1, "completed")) << a.state(r1);
    const auto run = a.get("/api/v1/sweeps/" + std::to_string(r1));
    ASSERT_EQ(run["sweeps"].size(), 3u) << run.dump();
    const auto sweep = run["sweeps"][1];  // RV-2's at 180 deg, its partner the one at 0
    ASSERT_EQ(sweep.value("device", ""), "RV-2");
    const auto sid = sweep.value("id", std::int64_t{0});
    const auto partner = sweep.value("partner_sweep_id", std::int64_t{0});
    ASSERT_GT(partner, 0) << sweep.dump();

    const std::string run_path = "/api/v1/sweeps/" + std::to_string(r1);
    const std::string csv_a = a.text(run_path + "/points.csv");
    std::map<std::string, std::string> figures_a;
    for (const char* k : {"fit", "residuals", "derivative", "reciprocal"})
        figures_a[k] = a.text(run_path + "/plots/" + k + ".svg?device=RV-2");
    const std::string cert_a = a.text("/api/v1/devices/RV-2/certificate");
    const auto vector_a = a.get("/api/v1/devices/RV-2/vector");
    const auto devices_a = a.get("/api/v1/devices?prefix=RV-");
    const auto det_a = a.get("/api/v1/devices/RV-2/determinations")["determinations"][0];  // the pair's: what the certificate shows
    ASSERT_EQ(figures_a["fit"].rfind("<svg", 0), 0u) << figures_a["fit"].substr(0, 200);
    ASSERT_NE(cert_a.find("reversal partner"), std::string::npos) << cert_a.substr(0, 400);
    ASSERT_TRUE(vector_a["x"].is_object()) << vector_a.dump();
    ASSERT_TRUE(a.drained()) << a.replication().dump();
    EXPECT_EQ(a.terminate(), 0);
    EXPECT_EQ(b.terminate(), 0);

    auto pg = tiltbench::central::Connection::open(server.conninfo(), 10);
    const std::string lab_r0 = lab_id_of(pg, "runs", "bench-a", r0), lab_r1 = lab_id_of(pg, "runs", "bench-a", r1);
    const std::string lab_sid = lab_id_of(pg, "sweeps", "bench-a", sid), lab_partner = lab_id_of(pg, "sweeps", "bench-a", partner);
    ASSERT_NE(lab_r1, std::to_string(r1)) << "station b ran first: the lab numbers station a's runs after its own";
    std::vector<std::pair<std::string, std::string>> csv_ids = {
        {"# tiltbench points of run " + std::to_string(r1) + "\n", "# tiltbench points of run " + lab_r1 + "\n"}};
    for (const auto& s : run["sweeps"])
        csv_ids.push_back({", sweep " + std::to_string(s.value("id", 0)) + ",",
                           ", sweep " + lab_id_of(pg, "sweeps", "bench-a", s.value("id", 0)) + ","});

    TempDir dir("tiltbench-central");
    DaemonProcess c(TILTBENCHD, dir.str(), {"--central", "--postgresql", server.conninfo()});
    const std::string lab_run = "/api/v1/sweeps/" + lab_r1;

    // The points: the station's CSV under the lab's ids.
    const auto csv = central_get(c.port, lab_run + "/points.csv", c.token);
    ASSERT_EQ(csv.status, 200) << csv.body;
    EXPECT_TRUE(csv.body == with_ids(csv_a, csv_ids)) << first_difference(csv.body, with_ids(csv_a, csv_ids));
    const auto meta = central_get(c.port, lab_run + "/points.csv-metadata.json", c.token);
    ASSERT_EQ(meta.status, 200) << meta.body;
    EXPECT_EQ(json::parse(meta.body)["tiltbench:about"]["station"], "bench-a") << meta.body.substr(0, 400);
    EXPECT_EQ(json::parse(meta.body)["url"], lab_run + "/points.csv");

    // The four figures: the station's, the run named by its lab id in the title.
    for (const auto& [kind, svg_a] : figures_a) {
        const auto svg = central_get(c.port, lab_run + "/plots/" + kind + ".svg?device=RV-2", c.token);
        ASSERT_EQ(svg.status, 200) << kind << ": " << svg.body;
        const auto want = with_ids(svg_a, {{"RV-2, run " + std::to_string(r1) + " at", "RV-2, run " + lab_r1 + " at"}});
        EXPECT_TRUE(svg.body == want) << kind << " " << first_difference(svg.body, want);
        std::ofstream("screenshots/central-sweep-" + kind + ".svg") << svg.body;
    }

    // The certificate: the station's, but for when it was issued, and the lab's numbers.
    const auto cert = central_get(c.port, "/api/v1/devices/RV-2/certificate", c.token);
    ASSERT_EQ(cert.status, 200) << cert.body;
    // Its footer says which service made it, and where "there" is.
    const std::string central_issuer = "the lab's central service (lab database " +
                                       central_get(c.port, "/api/v1/station", c.token).j().value("database", "?") + ")";
    EXPECT_NE(cert_a.find("), station bench-a. The run"), std::string::npos) << cert_a.substr(cert_a.find("<footer>"));
    EXPECT_NE(cert.body.find("), " + central_issuer + ". The run"), std::string::npos);
    // Issued once at the station: its number and date of issue are the same in the lab's copy.
    EXPECT_NE(cert_a.find("<meta name=\"certificate-number\" content=\"bench-a-C"), std::string::npos) << cert_a.substr(0, 300);
    const auto want_cert = with_ids(cert_a, {{"sweep " + std::to_string(sid) + " of run " + std::to_string(r1),
                                                       "sweep " + lab_sid + " of run " + lab_r1},
                                                      {": RV-2, sweep " + std::to_string(sid) + "<",
                                                       ": RV-2, sweep " + lab_sid + "<"},
                                                      {"sweep " + std::to_string(partner) + " (run " + std::to_string(r0) + ")",
                                                       "sweep " + lab_partner + " (run " + lab_r0 + ")"},
                                                      {"RV-2, run " + std::to_string(r1) + " at", "RV-2, run " + lab_r1 + " at"},
                                                      {"/api/v1/sweeps/" + std::to_string(r1) + "/points.csv",
                                                       "/api/v1/sweeps/" + lab_r1 + "/points.csv"},
                                                      {"), station bench-a. The run", "), " + central_issuer + ". The run"},
                                                      {"<td>" + std::to_string(det_a["id"].get<long long>()) + ": reversal plan",
                                                       "<td>" + lab_id_of(pg, "determinations", "bench-a", det_a["id"]) + ": reversal plan"},
                                                      {"sweeps used</th><td>" + std::to_string(partner) + ", " + std::to_string(sid),
                                                       "sweeps used</th><td>" + lab_partner + ", " + lab_sid}});
    // The device's determinations under lab ids: the station's, with its sweeps and run renumbered.
    const auto det_lab = central_get(c.port, "/api/v1/devices/RV-2/determinations", c.token).j()["determinations"];
    ASSERT_FALSE(det_lab.empty());
    EXPECT_EQ(std::to_string(det_lab[0]["id"].get<long long>()), lab_id_of(pg, "determinations", "bench-a", det_a["id"]));
    EXPECT_EQ(det_lab[0]["sweeps"], (json{std::stoll(lab_partner), std::stoll(lab_sid)}));
    EXPECT_EQ(std::to_string(det_lab[0]["run_id"].get<long long>()), lab_r1);
    for (const char* k : {"state", "kind", "quantity", "value_deg", "u_deg", "U_deg", "k", "rule", "reason", "false_accept_probability"})
        EXPECT_EQ(det_lab[0][k], det_a[k]) << k;
    EXPECT_TRUE(cert.body == want_cert) << first_difference(cert.body, want_cert);
    std::ofstream("screenshots/central-certificate.html") << cert.body;
    // tiltbench certificate --url <lab>: the same document, to a file.
    const std::string cert_file = dir.str() + "/RV-2.html";
    const std::string cli = std::string(TILTBENCH_CLI) + " certificate RV-2 -o " + cert_file + " --url http://127.0.0.1:" +
                            std::to_string(c.port) + " --token-file " + dir.str() + "/token > /dev/null 2>&1";
    EXPECT_EQ(std::system(cli.c_str()), 0) << cli;
    std::ifstream written(cert_file);
    const std::string from_cli((std::istreambuf_iterator<char>(written)), std::istreambuf_iterator<char>());
    EXPECT_TRUE(from_cli == want_cert) << first_difference(from_cli, want_cert);
    const auto by_id = central_get(c.port, "/api/v1/devices/RV-2/certificate?sweep=" + lab_partner, c.token);
    EXPECT_EQ(by_id.status, 200);
    EXPECT_NE(by_id.body.find("sweep " + lab_partner + " of run " + lab_r0), std::string::npos);

    // The vector: the station's reversal, under lab ids.
    const auto vec = central_get(c.port, "/api/v1/devices/RV-2/vector", c.token).j();
    ASSERT_TRUE(vec["x"].is_object()) << vec.dump();
    EXPECT_EQ(vec["x"]["misalignment_deg"], vector_a["x"]["misalignment_deg"]);
    EXPECT_EQ(vec["x"]["uncertainty_deg"], vector_a["x"]["uncertainty_deg"]);
    EXPECT_EQ(std::to_string(vec["x"].value("sweep_id", 0)), lab_sid);
    EXPECT_EQ(std::to_string(vec["x"].value("run_id", 0)), lab_r1);
    EXPECT_EQ(vec["reason"], vector_a["reason"]) << vec.dump();  // no pair at 90/270 on either

    // The devices list: the station's entries; station b's devices beside them; the cursor.
    const auto devs = central_get(c.port, "/api/v1/devices?prefix=RV-", c.token).j();
    EXPECT_EQ(devs["devices"], devices_a["devices"]) << devs.dump();
    const auto all = central_get(c.port, "/api/v1/devices?limit=100", c.token).j();
    EXPECT_EQ(all["devices"].size(), 6u) << all.dump();  // RV-1..3 of a, bench-b-0-1, -2 and SHARED-0 of b
    const auto page1 = central_get(c.port, "/api/v1/devices?prefix=RV-&limit=2", c.token).j();
    ASSERT_EQ(page1["devices"].size(), 2u);
    EXPECT_EQ(page1.value("next_after", ""), "RV-2");
    const auto page2 = central_get(c.port, "/api/v1/devices?prefix=RV-&limit=2&after=RV-2", c.token).j();
    ASSERT_EQ(page2["devices"].size(), 1u) << page2.dump();
    EXPECT_EQ(page2["devices"][0].value("serial", ""), "RV-3");

    // What is not there is said.
    const auto no_device = central_get(c.port, lab_run + "/plots/fit.svg?device=NOPE", c.token);
    EXPECT_EQ(no_device.status, 404);
    EXPECT_NE(no_device.body.find("RV-1, RV-2, RV-3"), std::string::npos) << no_device.body;
    EXPECT_EQ(central_get(c.port, lab_run + "/plots/nope.svg", c.token).status, 404);
    EXPECT_EQ(central_get(c.port, "/api/v1/sweeps/9999/points.csv", c.token).status, 404);
    EXPECT_EQ(central_get(c.port, "/api/v1/devices/NOPE/certificate", c.token).status, 404);
    EXPECT_EQ(central_get(c.port, "/api/v1/devices/RV-2/certificate?sweep=x", c.token).status, 400);
    EXPECT_EQ(central_get(c.port, "/api/v1/devices/NOPE/vector", c.token).status, 404);
    EXPECT_EQ(central_get(c.port, lab_run + "/points.csv", "").status, 401);
    EXPECT_EQ(c.terminate(), 0);

    // A role that may only read serves it all, once the stations have made the schema.
    pg.exec("a reading role", "CREATE ROLE lab_reader LOGIN");
    pg.exec("a reading role", "GRANT SELECT ON ALL TABLES IN SCHEMA public TO lab_reader");
    TempDir reader_dir("tiltbench-central-reader");
    DaemonProcess reader(TILTBENCHD, reader_dir.str(),
                         {"--central", "--postgresql", "host=127.0.0.1 port=" + std::to_string(server.port()) + " dbname=lab user=lab_reader"});
    for (const std::string& path : {lab_run + "/points.csv", std::string("/api/v1/devices/RV-2/certificate"), std::string("/api/v1/lots/L-REV"),
                                   std::string("/api/v1/sweeps"), std::string("/api/v1/station")})
        EXPECT_EQ(central_get(reader.port, path, reader.token).status, 200) << path;
    // ... and cannot write, whatever is asked of the service.
    auto as_reader = tiltbench::central::Connection::open(
        "host=127.0.0.1 port=" + std::to_string(server.port()) + " dbname=lab user=lab_reader", 10);
    EXPECT_THROW(as_reader.exec("try a write", "DELETE FROM points"), tiltbench::central::PgError);
    EXPECT_EQ(reader.terminate(), 0);
}

// Issue 30: the run state was derived in three places that disagreed: the
// lab service showed a live run as "running" in /sweeps and "interrupted" in
// /sweeps/{id}. One rule now (db/run_state.hpp): a run waiting at the
// station (paused: nobody tilts its manual fixture) reads the same in the
// list and in its record on the station (the engine's word) and on the lab
// service (the record's, "running"), and so does its end once aborted.
TEST(CentralService, ALiveRunReadsTheSameInTheListAndItsRecordOnBothServices) {
    PgServer server;
    Station a("bench-a", server.conninfo(), [](json& j) { j["drivers"]["fixture"] = {{"type", "prompt"}}; });
    const auto id = a.post("/api/v1/sweeps", {{"devices", {"LIVE-1"}}, {"lot", "L-LIVE"}, {"part_number", "MA-100"}, {"profile", "quick"}});
    ASSERT_TRUE(a.wait_for(id, "paused")) << a.state(id);  // no operator: the prompt's point times out, four times
    auto listed = [](const json& list, std::int64_t run) {
        for (const auto& r : list["runs"])
            if (r.value("id", std::int64_t{0}) == run) return r.value("state", "");
        return std::string("(not listed)");
    };
    EXPECT_EQ(listed(a.get("/api/v1/sweeps"), id), "paused");
    EXPECT_EQ(a.state(id), "paused");
    ASSERT_TRUE(a.drained()) << a.replication().dump();

    TempDir dir("tiltbench-central");
    DaemonProcess c(TILTBENCHD, dir.str(), {"--central", "--postgresql", server.conninfo()});
    const auto list = central_get(c.port, "/api/v1/sweeps", c.token);
    ASSERT_EQ(list.status, 200) << list.body;
    ASSERT_EQ(list.j()["runs"].size(), 1u) << list.body;
    const auto lab_id = list.j()["runs"][0].value("id", std::int64_t{0});
    EXPECT_EQ(list.j()["runs"][0].value("state", ""), "running");
    EXPECT_EQ(central_get(c.port, "/api/v1/sweeps/" + std::to_string(lab_id), c.token).j().value("state", ""), "running");
    EXPECT_EQ(central_get(c.port, "/api/v1/sweeps?state=running", c.token).j()["runs"].size(), 1u);

    EXPECT_EQ(a.post_status("/api/v1/sweeps/" + std::to_string(id) + "/abort"), 200);
    ASSERT_TRUE(a.wait_for(id, "aborted"));
    EXPECT_EQ(listed(a.get("/api/v1/sweeps"), id), "aborted");
    ASSERT_TRUE(a.drained()) << a.replication().dump();
    EXPECT_EQ(central_get(c.port, "/api/v1/sweeps", c.token).j()["runs"][0].value("state", ""), "aborted");
    EXPECT_EQ(central_get(c.port, "/api/v1/sweeps/" + std::to_string(lab_id), c.token).j().value("state", ""), "aborted");
}
