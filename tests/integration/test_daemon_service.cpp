// tiltbenchd as a service: `--check-config` as ExecStartPre runs it, SIGHUP
// (systemctl reload) reading the config again only when the station is idle,
// and what it tells systemd on NOTIFY_SOCKET meanwhile (a socket played by the test).
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <thread>

#include "daemon_fixture.hpp"
#include "files.hpp"
#include "notify_socket.hpp"

using namespace tiltbench::testing_support;

namespace {

// Runs a command, returns its exit code and its stdout+stderr.
std::pair<int, std::string> run(const std::string& cmd) {
    std::string out;
    FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
    if (!p) return {-1, ""};
    char buf[4096];
    while (const auto n = std::fread(buf, 1, sizeof buf, p)) out.append(buf, n);
    const int st = ::pclose(p);
    return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}

class Service : public Daemon {
protected:
    // The embedded default (fast in real time) under another station name, in a file.
    std::string write_config(const std::string& station, bool broken = false) {
        auto j = json::parse(read_file(fast_config()));
        j["station"] = station;
        if (broken) {
            j["profiles"][0]["samples_per_point"] = -3;
            j["api"]["nonsense"] = 1;
        }
        std::ofstream(config_) << j.dump(2);
        return config_;
    }
    std::string station_name() { return get("/api/v1/station").value("name", ""); }
    std::string log() { return read_file((dir_ / "daemon.err").string()); }
    // Waits until the daemon's log has `text` (true) or the timeout.
    bool log_has(const std::string& text, double timeout_s = 15) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (std::chrono::steady_clock::now() < until) {
            if (log().find(text) != std::string::npos) return true;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        return false;
    }
    std::string config_ = (dir_ / "station.json").string();
};

}  // namespace

TEST_F(Service, CheckConfigValidatesTheConfigTheServiceWouldStartOn) {
    const auto exe = std::string(TILTBENCHD);
    const auto [ok_rc, ok_out] = run(exe + " --check-config " + write_config("bench-1"));
    EXPECT_EQ(ok_rc, 0) << ok_out;
    EXPECT_NE(ok_out.find("station.json: ok (3 DUT slots"), std::string::npos) << ok_out;
    // No file named: --config's, else the embedded default (as the service starts).
    const auto [cfg_rc, cfg_out] = run(exe + " --config " + config_ + " --check-config");
    EXPECT_EQ(cfg_rc, 0) << cfg_out;
    EXPECT_NE(cfg_out.find("station.json: ok"), std::string::npos) << cfg_out;
    // Every error, each with its path, and exit 1.
    write_config("bench-1", true);
    const auto [bad_rc, bad_out] = run(exe + " --check-config " + config_);
    EXPECT_EQ(bad_rc, 1) << bad_out;
    EXPECT_NE(bad_out.find("profiles[0].samples_per_point"), std::string::npos) << bad_out;
    EXPECT_NE(bad_out.find("api.nonsense: unknown key"), std::string::npos) << bad_out;
    const auto [missing_rc, missing_out] = run(exe + " --check-config " + (dir_ / "nope.json").string());
    EXPECT_EQ(missing_rc, 1);
    EXPECT_NE(missing_out.find("nope.json"), std::string::npos) << missing_out;
}

TEST_F(Service, ReloadReadsTheConfigAgainOnlyWhenIdleAndOnlyAValidOne) {
    NotifySocket notify((dir_ / "notify").string());
    ::setenv("NOTIFY_SOCKET", (dir_ / "notify").c_str(), 1);
    start({"--config", write_config("bench-1")});
    ::unsetenv("NOTIFY_SOCKET");
    ASSERT_TRUE(notify.wait_for("READY=1", 10)) << notify.seen;
    EXPECT_EQ(station_name(), "bench-1");
    const int port = d_->port;

    // Idle: the new config is in force, on the same port, and systemd is told RELOADING then READY.
    write_config("bench-2");
    ASSERT_EQ(::kill(d_->pid(), SIGHUP), 0);
    ASSERT_TRUE(notify.wait_for("RELOADING=1", 10)) << notify.seen;
    ASSERT_TRUE(notify.wait_for("READY=1", 10)) << notify.seen;
    EXPECT_EQ(station_name(), "bench-2");
    EXPECT_EQ(d_->port, port);
    EXPECT_TRUE(log_has("config " + config_ + ": station bench-2"));

    // A broken config: every error in the log, the old config kept, the status says so.
    write_config("bench-3", true);
    ASSERT_EQ(::kill(d_->pid(), SIGHUP), 0);
    ASSERT_TRUE(notify.wait_for("; reload refused: 2 config error(s)", 10)) << notify.seen;  // in the status line
    EXPECT_TRUE(log_has("api.nonsense: unknown key")) << log();
    EXPECT_TRUE(log_has("profiles[0].samples_per_point")) << log();
    EXPECT_EQ(station_name(), "bench-2");

    // A run in progress (paused counts): not now, and why; the run is untouched.
    write_config("bench-4");
    auto [st, j] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202) << j.dump();
    const auto id = j["id"].get<std::int64_t>();
    ASSERT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/pause", "{}").first, 200);
    wait_state(id, "paused");
    ASSERT_EQ(::kill(d_->pid(), SIGHUP), 0);
    const std::string why = "run " + std::to_string(id) + " is paused";
    ASSERT_TRUE(notify.wait_for("STATUS=paused, run " + std::to_string(id) + ", point", 10)) << notify.seen;
    ASSERT_TRUE(notify.wait_for("; reload refused: " + why, 10)) << notify.seen;
    EXPECT_TRUE(log_has("reload: not now, " + why)) << log();
    EXPECT_EQ(station_name(), "bench-2");
    ASSERT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/abort", "{}").first, 200);
    wait_state(id, "aborted");

    // Once it has ended, the same reload goes through.
    ASSERT_EQ(::kill(d_->pid(), SIGHUP), 0);
    ASSERT_TRUE(notify.wait_for("RELOADING=1", 10)) << notify.seen;
    ASSERT_TRUE(notify.wait_for("READY=1", 10)) << notify.seen;
    EXPECT_EQ(station_name(), "bench-4");
    EXPECT_EQ(get("/api/v1/sweeps/" + std::to_string(id))["state"], "aborted");  // the store is the same file

    // Every reload is in the audit trail, oldest first here: done, refused for errors, refused while paused,
    // done; each done one with the config's hash before and after (the runs' config_hash).
    std::vector<json> reloads;
    const json audit = get("/api/v1/audit?limit=1000");  // kept: a range-for over part of a temporary reads freed memory
    for (const auto& e : audit["entries"])
        if (e["action"] == "reload config") reloads.insert(reloads.begin(), e);
    ASSERT_EQ(reloads.size(), 4u) << json(reloads).dump(1);
    const auto detail = [&](std::size_t k) { return json::parse(reloads[k]["detail"].is_string() ? reloads[k]["detail"].get<std::string>() : reloads[k]["detail"].dump()); };
    EXPECT_EQ(reloads[0]["outcome"], "ok");
    EXPECT_EQ(reloads[0]["user"], "service");
    EXPECT_EQ(reloads[1]["outcome"], "refused");
    EXPECT_EQ(reloads[1]["reason"], "2 config error(s), see the journal");
    EXPECT_EQ(detail(1)["errors"].size(), 2u) << detail(1).dump();
    EXPECT_EQ(reloads[2]["outcome"], "refused");
    EXPECT_EQ(reloads[2]["reason"], why);
    EXPECT_EQ(reloads[3]["outcome"], "ok");
    EXPECT_NE(detail(0)["config_hash_before"], detail(0)["config_hash_after"]);  // bench-1 to bench-2
    EXPECT_NE(detail(3)["config_hash_after"], get("/api/v1/sweeps/" + std::to_string(id))["config_hash"]);  // bench-4 is not bench-2's
    EXPECT_EQ(detail(3)["config_hash_before"], get("/api/v1/sweeps/" + std::to_string(id))["config_hash"]);  // the run was on bench-2's
    EXPECT_EQ(d_->terminate(), 0);
}

// The simulated instruments' noise: seeded from the clock at each start (a
// restart does not repeat run 1), --seed N repeats it; the run's stored config says the seed.
TEST_F(Service, TheSimulatorIsSeededFromTheClockUnlessASeedIsGiven) {
    const auto seeds_of_run = [&](std::int64_t id) {
        const auto config = get("/api/v1/sweeps/" + std::to_string(id) + "/config");
        return std::pair{config["drivers"]["inclinometer"].value("seed", -1LL), config["drivers"]["accelerometer"].value("seed", -1LL)};
    };
    const auto first_point = [&](std::int64_t id) {  // every device's E by sine_fit: the noise it saw
        std::string e;
        const json run = get("/api/v1/sweeps/" + std::to_string(id));
        for (const auto& sw : run["sweeps"])
            e += sw["estimates"][0].value("estimator", "") + " " + sw["estimates"][0]["misalignment_deg"].dump() + "; ";
        return e;
    };
    std::vector<std::pair<long long, long long>> seeds;
    std::vector<std::string> points;
    for (const auto& extra : {std::vector<std::string>{"--seed-from-clock"}, std::vector<std::string>{"--seed-from-clock"},
                              std::vector<std::string>{"--seed", "41"},
                              std::vector<std::string>{"--seed", "41"}}) {
        std::vector<std::string> args = {"--virtual-time"};
        args.insert(args.end(), extra.begin(), extra.end());
        for (const char* f : {"t.db", "t.db-wal", "t.db-shm"}) std::filesystem::remove(dir_ / f);
        start(args);
        auto [st, j] = post("/api/v1/sweeps", sweep_body());
        ASSERT_EQ(st, 202) << j.dump();
        wait_state(1, "completed");
        seeds.push_back(seeds_of_run(1));
        points.push_back(first_point(1));
        EXPECT_EQ(d_->terminate(), 0);
    }
    EXPECT_GT(seeds[0].first, 0);
    EXPECT_EQ(seeds[0].second, seeds[0].first + 1);
    EXPECT_NE(seeds[0], seeds[1]) << "two starts drew the same seed";
    EXPECT_NE(points[0], points[1]) << "a restart repeated run 1's noise";
    EXPECT_EQ(seeds[2], std::pair(42LL, 43LL));
    EXPECT_EQ(seeds[3], seeds[2]);
    EXPECT_EQ(points[2], points[3]) << "--seed 41 twice: the same noise";
}
