// Two stations (real tiltbenchd, virtual time) replicate 50 runs each to a
// real PostgreSQL of the test's own while it is killed mid-stream
// (pg_ctl stop -m immediate) and restarted, one station's line is cut by a
// TCP proxy for a while, and the other station is killed with kill -9 in
// the middle of a run and started again. Afterwards every row of both is in
// PostgreSQL exactly once, value for value; runs went on completing while
// PostgreSQL was down (no sweep waits on replication); the lag shows in
// /health, /api/v1/station, `tiltbench station` and /metrics.
#include <gtest/gtest.h>
#include <httplib.h>

#include <atomic>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "daemon_process.hpp"
#include "pg_server.hpp"
#include "prometheus.hpp"
#include "raw_db.hpp"
#include "station_history.hpp"
#include "tcp_proxy.hpp"
#include "temp_dir.hpp"
#include "tiltbench/config/config.hpp"

using namespace tiltbench::testing_support;
using nlohmann::json;

namespace {

// One station: its folder, config and daemon, and the runs it made.
class Station {
public:
    Station(const std::string& name, const std::string& conninfo) : name_(name), dir_("tiltbench-station") {
        auto j = json::parse(tiltbench::config::default_station_json());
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
    json get(const std::string& path) {
        auto r = http_->Get(path.c_str());
        return r && r->status == 200 ? json::parse(r->body, nullptr, false) : json();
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
    json replication() { return get("/api/v1/health")["replication"]; }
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
    std::thread ta([&] {
        for (int k = 0; k < kRuns; ++k) {
            a.run(k);
            if (down) ++completed_while_down;
        }
    });
    std::thread tb([&] {
        for (int k = 0; k < kRuns; ++k) {
            if (k != 25) {
                b.run(k);
                if (down) ++completed_while_down;
                continue;
            }
            // kill -9 in the middle of a run, then the run resumed and completed.
            const auto id = b.post("/api/v1/sweeps", {{"devices", {"K1", "K2"}}, {"lot", "L-LAB"}, {"part_number", "MA-100"},
                                                      {"profile", "quick"}, {"operator", "bob"}});
            wait_until([&] { return b.get("/api/v1/sweeps/" + std::to_string(id))["sweeps"][0].value("points", 0) >= 2; }, 60);
            b.kill9();
            b.start();
            EXPECT_EQ(b.state(id), "interrupted");
            b.post("/api/v1/sweeps/" + std::to_string(id) + "/resume", json::object());
            EXPECT_TRUE(b.wait_for(id, "completed")) << b.state(id);
            ++b.completed;
        }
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
    EXPECT_TRUE(lag["oldest_age_s"].is_number()) << lag.dump();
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
