// Test helper: a test fixture around a real tiltbenchd (DaemonProcess) with an
// HTTP client: get/post with the token, wait for a run's state.
#pragma once

#include <gtest/gtest.h>
#include <httplib.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <thread>

#include "daemon_process.hpp"
#include "temp_dir.hpp"
#include "tiltbench/config/config.hpp"

namespace tiltbench::testing_support {

using nlohmann::json;
namespace fs = std::filesystem;

class Daemon : public ::testing::Test {
protected:
    void TearDown() override { d_.reset(); }  // before the folder goes
    void start(std::vector<std::string> extra = {"--virtual-time"}) {
        d_ = std::make_unique<DaemonProcess>(TILTBENCHD, dir_.string(), extra);
        cli_ = std::make_unique<httplib::Client>("127.0.0.1", d_->port);
        cli_->set_read_timeout(10, 0);
    }
    httplib::Headers auth() const { return {{"Authorization", "Bearer " + d_->token}}; }
    json get(const std::string& path, int expect = 200) {
        auto r = cli_->Get(path.c_str());
        EXPECT_TRUE(r) << path;
        if (!r) return {};
        EXPECT_EQ(r->status, expect) << path << ": " << r->body;
        return json::parse(r->body, nullptr, false);
    }
    std::pair<int, json> post(const std::string& path, const std::string& body, bool with_token = true) {
        auto r = with_token ? cli_->Post(path.c_str(), auth(), body, "application/json")
                            : cli_->Post(path.c_str(), body, "application/json");
        if (!r) return {-1, {}};
        return {r->status, json::parse(r->body, nullptr, false)};
    }
    json wait_state(std::int64_t id, const std::string& state, double timeout_s = 60) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        json j;
        while (std::chrono::steady_clock::now() < until) {
            j = get("/api/v1/sweeps/" + std::to_string(id));
            if (j.value("state", "") == state) return j;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        ADD_FAILURE() << "run " << id << " never became " << state << ": " << j.dump();
        return j;
    }
    static std::string sweep_body(const std::string& profile = "quick", const std::string& prefix = "MA") {
        return json{{"devices", {prefix + "6", prefix + "7", prefix + "8"}}, {"lot", "L2015-06"}, {"part_number", "MA-100"},
                    {"profile", profile}, {"operator", "alice"}}
            .dump();
    }
    // The embedded default with its quick profile fast in real time: about 0.1 s a point.
    std::string fast_config() {
        auto j = json::parse(tiltbench::config::default_station_json());
        j["profiles"][1]["settle"] = {{"window_s", 0.05}, {"max_deviation_deg", 0.2}, {"max_drift_deg_per_s", 5}, {"timeout_s", 10}};
        j["profiles"][1]["samples_per_point"] = 2;
        j["drivers"]["fixture"]["slew_deg_per_s"] = 500;
        const auto path = (dir_ / "fast.json").string();
        std::ofstream(path) << j.dump();
        return path;
    }
    TempDir tmp_{"tiltbench-http"};
    fs::path dir_ = tmp_.path();
    std::unique_ptr<DaemonProcess> d_;
    std::unique_ptr<httplib::Client> cli_;
};


}  // namespace tiltbench::testing_support
