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
    EXPECT_EQ(d_->terminate(), 0);
}
