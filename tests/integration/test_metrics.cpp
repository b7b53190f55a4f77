// GET /metrics from the real daemon: the Prometheus text format as promtool
// (Debian prometheus) checks it, and the numbers of what happened: a run's
// points and end, its settle times, the requests by route and status.
#include <gtest/gtest.h>
#include <httplib.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>

#include "daemon_fixture.hpp"
#include "files.hpp"
#include "prometheus.hpp"
#include "sim_process.hpp"
#include "tiltbench/daemon/build_info.hpp"

using namespace tiltbench::testing_support;

TEST_F(Daemon, MetricsArePrometheusTextOfWhatHappened) {
    start();
    auto before = cli_->Get("/metrics");
    ASSERT_TRUE(before);
    ASSERT_EQ(before->status, 200);
    EXPECT_EQ(before->get_header_value("Content-Type"), "text/plain; version=0.0.4; charset=utf-8");
    EXPECT_EQ(promtool_check(before->body, dir_), "");
    auto s0 = samples(before->body);
    EXPECT_EQ(s0["tiltbench_engine_state{state=\"idle\"}"], 1);
    EXPECT_EQ(s0["tiltbench_points_taken_total"], 0);

    auto [status, r] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202);
    const auto run = wait_state(r["id"].get<std::int64_t>(), "completed");
    get("/api/v1/nope", 404);
    post("/api/v1/sweeps", sweep_body(), false);  // 401

    auto after = cli_->Get("/metrics");
    ASSERT_TRUE(after);
    EXPECT_EQ(promtool_check(after->body, dir_), "");
    auto s = samples(after->body);
    const double points = run["sweeps"][0]["points"].get<double>();
    EXPECT_EQ(s["tiltbench_points_taken_total"], points);
    EXPECT_EQ(s["tiltbench_runs_ended_total{state=\"completed\"}"], 1);
    EXPECT_EQ(s["tiltbench_engine_state{state=\"completed\"}"], 1);
    EXPECT_EQ(s["tiltbench_engine_state{state=\"idle\"}"], 0);
    EXPECT_EQ(s["tiltbench_settle_seconds_count"], points);
    EXPECT_EQ(s["tiltbench_settle_seconds_bucket{le=\"+Inf\"}"], points);
    EXPECT_GT(s["tiltbench_settle_seconds_sum"], 0);
    EXPECT_EQ(s["tiltbench_http_requests_total{route=\"POST /api/v1/sweeps\",status=\"202\"}"], 1);
    EXPECT_EQ(s["tiltbench_http_requests_total{route=\"POST /api/v1/sweeps\",status=\"401\"}"], 1);
    EXPECT_EQ(s["tiltbench_http_requests_total{route=\"unmatched\",status=\"404\"}"], 1);
    EXPECT_GE(s["tiltbench_http_requests_total{route=\"GET /api/v1/sweeps/{id}\",status=\"200\"}"], 1);
    EXPECT_EQ(s["tiltbench_http_requests_total{route=\"GET /metrics\",status=\"200\"}"], 1);  // the first, counted once answered
    EXPECT_EQ(s["tiltbench_database_bytes"], static_cast<double>(fs::file_size(dir_ / "t.db") +
                                                                 (fs::exists(dir_ / "t.db-wal") ? fs::file_size(dir_ / "t.db-wal") : 0)));
    EXPECT_EQ(s.count("tiltbench_faults_total{device=\"sim\",kind=\"timeout\"}"), 0u);  // none happened
    EXPECT_EQ(after->body.find("tiltbench_modbus_request_seconds_count"), std::string::npos);  // no Modbus bus here
}

// Over Modbus TCP (config/examples/station-modbus-demo.json against
// tiltbench-sim): every transaction of the bus is in its latency histogram,
// from the checks at start on; the buckets are cumulative and the +Inf one is
// the count.
TEST_F(Daemon, MetricsHaveEachModbusBussRequestLatency) {
    SimProcess sim(TILTBENCH_SIM, {"--tcp-port", "0"});
    auto j = json::parse(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/station-modbus-demo.json"));
    for (const char* role : {"fixture", "inclinometer", "accelerometer", "environment"}) j["drivers"][role]["port"] = sim.tcp_port;
    std::ofstream(dir_ / "demo.json") << j.dump();
    start({"--config", (dir_ / "demo.json").string(), "--presets-dir", std::string(TILTBENCH_SOURCE_DIR) + "/config/devices"});
    get("/api/v1/station");  // reads every device's state: more transactions

    auto r = cli_->Get("/metrics");
    ASSERT_TRUE(r);
    EXPECT_EQ(promtool_check(r->body, dir_), "");
    const auto s = samples(r->body);
    const std::string bus = "bus=\"127.0.0.1:" + std::to_string(sim.tcp_port) + "\"";
    const double n = s.at("tiltbench_modbus_request_seconds_count{" + bus + "}");
    EXPECT_GE(n, 8);  // at least the analog unit's 8 data-type checks
    EXPECT_EQ(s.at("tiltbench_modbus_request_seconds_bucket{" + bus + ",le=\"+Inf\"}"), n);
    double below = 0;
    for (const char* le : {"0.001", "0.0025", "0.005", "0.01", "0.025", "0.05", "0.1", "0.25", "0.5", "1", "2.5"}) {
        const double v = s.at("tiltbench_modbus_request_seconds_bucket{" + bus + ",le=\"" + le + "\"}");
        EXPECT_GE(v, below) << le;
        EXPECT_LE(v, n) << le;
        below = v;
    }
    EXPECT_GT(below, 0);  // on loopback they take well under 2.5 s
    EXPECT_GT(s.at("tiltbench_modbus_request_seconds_sum{" + bus + "}"), 0);
    EXPECT_EQ(s.at("tiltbench_modbus_request_failures_total{" + bus + "}"), 0);
}

// Both commands say their version (CMake's project(VERSION)) and commit, as
// the service's records and /metrics do.
TEST(Version, BothCommandsPrintTheProjectVersionAndCommit) {
    for (const auto& [exe, name] : {std::pair{TILTBENCH_CLI, "tiltbench"}, {TILTBENCHD, "tiltbenchd"}}) {
        std::string out;
        if (FILE* p = popen((std::string(exe) + " --version").c_str(), "r")) {
            char buf[256];
            while (std::fgets(buf, sizeof buf, p)) out += buf;
            EXPECT_EQ(pclose(p), 0) << name;
        }
        EXPECT_EQ(out, std::string(name) + " " + tiltbench::software_version() + " (" + tiltbench::git_commit() + ")\n");
    }
}
