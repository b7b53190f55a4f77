// The station config changed through the REST API (issue 31), on the real
// tiltbenchd over real HTTP: an engineer sets a part's limit and a profile, an
// admin an instrument and the laboratory; each change is checked with the
// whole config, kept beside the database (the config file is never written),
// applied by the service's own reload after the answer, kept across a
// restart, refused while a run is in progress, refused whole when invalid.
#include <gtest/gtest.h>
#include <httplib.h>
#include <sys/wait.h>

#include <cstdlib>
#include <fstream>
#include <thread>

#include "daemon_fixture.hpp"
#include "files.hpp"

using namespace tiltbench::testing_support;

namespace {

class ConfigChanges : public Daemon {
protected:
    void start_with_file(bool virtual_time = true) {
        config_ = (dir_ / "station.json").string();
        if (!fs::exists(config_)) std::ofstream(config_) << fast_config_text();
        std::vector<std::string> args = {"--config", config_};
        if (virtual_time) args.push_back("--virtual-time");
        start(args);
    }
    std::string fast_config_text() {
        const auto path = fast_config();
        return read_file(path);
    }
    httplib::Result put(const std::string& path, const json& body, const std::string& token) {
        return cli_->Put(path.c_str(), {{"Authorization", "Bearer " + token}}, body.dump(), "application/json");
    }
    std::string user_token(const std::string& name, const std::string& role) {
        auto [s1, u] = post("/api/v1/users", json{{"name", name}, {"role", role}, {"password", name + "-password-1"}}.dump());
        EXPECT_EQ(s1, 201) << u.dump();
        auto [s2, t] = post("/api/v1/users/" + name + "/tokens", json{{"label", "test"}}.dump());
        EXPECT_EQ(s2, 201) << t.dump();
        return t.value("token", "");
    }
    // Once the reload is done: the service answers again with `pred` true of its station.
    json wait_station(const std::function<bool(const json&)>& pred) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
        json j;
        while (std::chrono::steady_clock::now() < until) {
            auto r = cli_->Get("/api/v1/station");
            if (r && r->status == 200) {
                j = json::parse(r->body, nullptr, false);
                if (pred(j)) return j;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        }
        ADD_FAILURE() << "the station never showed the change: " << j.dump().substr(0, 600);
        return j;
    }
    static const json* part_of(const json& station, const std::string& part) {
        for (const auto& p : station["parts"])
            if (p.value("part_number", "") == part) return &p;
        return nullptr;
    }
    std::string config_;
};

}  // namespace

// An engineer sets a part's limit: checked, kept beside the database, applied
// by the reload that follows the answer; the next run is judged by it; the
// config file is as it was; a restart keeps it; the audit log names who.
TEST_F(ConfigChanges, AnEngineersPartLimitIsCheckedKeptAppliedAndKeptAcrossARestart) {
    start_with_file();
    const auto before = read_file(config_);
    const auto emil = user_token("emil", "engineer");
    const auto olga = user_token("olga", "operator");
    const json limit = {{"max_abs_misalignment_deg", 0.5}, {"estimator", "sine_fit"}, {"verdict_rule", "guard_band"}};
    auto r = put("/api/v1/config/parts/MA-200", limit, olga);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 403) << r->body;
    EXPECT_NE(r->body.find("\"missing_privilege\":\"engineer\""), std::string::npos) << r->body;
    r = put("/api/v1/config/parts/MA-200", limit, emil);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const auto answer = json::parse(r->body);
    EXPECT_EQ(answer["changes"]["parts"]["MA-200"]["max_abs_misalignment_deg"], 0.5);
    const std::string changes_file = answer["changes_file"];
    EXPECT_EQ(changes_file, (dir_ / "config-changes.json").string());
    const auto station = wait_station([](const json& s) { return part_of(s, "MA-200") != nullptr; });
    ASSERT_NE(part_of(station, "MA-200"), nullptr);
    EXPECT_EQ((*part_of(station, "MA-200"))["verdict_rule"], "guard_band");
    EXPECT_EQ(read_file(config_), before) << "the config file was written";
    EXPECT_EQ(json::parse(read_file(changes_file))["parts"]["MA-200"]["max_abs_misalignment_deg"], 0.5);
    // The next run of the part is judged by it.
    auto [st, run] = post("/api/v1/sweeps", json{{"devices", {"P-1"}}, {"lot", "L-NEW"}, {"part_number", "MA-200"}, {"profile", "quick"}}.dump());
    ASSERT_EQ(st, 202) << run.dump();
    wait_state(run["id"].get<std::int64_t>(), "completed");
    const auto det = get("/api/v1/devices/P-1/determinations")["determinations"][0];
    EXPECT_EQ(det["limit_deg"], 0.5);
    EXPECT_EQ(det["rule"], "guard_band");
    // GET /config shows the running config and the change; an operator may not read it.
    const auto shown = cli_->Get("/api/v1/config", {{"Authorization", "Bearer " + emil}});
    ASSERT_TRUE(shown);
    ASSERT_EQ(shown->status, 200) << shown->body;
    EXPECT_EQ(json::parse(shown->body)["changes"]["parts"]["MA-200"]["verdict_rule"], "guard_band");
    EXPECT_EQ(cli_->Get("/api/v1/config", {{"Authorization", "Bearer " + olga}})->status, 403);
    // Audited with the user.
    const auto audit = get("/api/v1/audit?limit=500");
    bool found = false;
    for (const auto& a : audit["entries"])
        found = found || (a.value("action", "") == "PUT /api/v1/config/parts/MA-200" && a.value("user", "") == "emil" && a["status"] == 200);
    EXPECT_TRUE(found) << audit.dump().substr(0, 1500);
    // Kept across a restart.
    d_.reset();
    start_with_file();
    ASSERT_NE(part_of(get("/api/v1/station"), "MA-200"), nullptr);
}

// A change the whole config refuses is refused whole, naming the problem:
// nothing written, no reload. A bad instrument role, a body that is no
// object: 400. An engineer may not change an instrument; an admin may, and
// the next certificate carries its calibration certificate.
TEST_F(ConfigChanges, AnInvalidChangeIsRefusedWholeAndInstrumentsAreTheAdmins) {
    start_with_file();
    const auto emil = user_token("emil", "engineer");
    auto r = put("/api/v1/config/profiles/bad", {{"ranges", json::array()}}, emil);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400) << r->body;
    EXPECT_NE(r->body.find("config_invalid"), std::string::npos) << r->body;
    EXPECT_NE(r->body.find("profiles"), std::string::npos) << r->body;
    EXPECT_FALSE(fs::exists(dir_ / "config-changes.json"));
    r = put("/api/v1/config/parts/MA-300", json::array({1, 2}), emil);
    EXPECT_EQ(r->status, 400) << r->body;
    EXPECT_NE(r->body.find("the change must be a JSON object, not array"), std::string::npos) << r->body;
    r = put("/api/v1/config/instruments/inclinometer", {{"model", "X"}}, emil);
    EXPECT_EQ(r->status, 403) << r->body;
    r = put("/api/v1/config/instruments/thermometer", {{"model", "X"}}, d_->token);
    EXPECT_EQ(r->status, 400) << r->body;
    EXPECT_NE(r->body.find("instrument 'thermometer' is not one of inclinometer, fixture"), std::string::npos) << r->body;
    r = put("/api/v1/config/instruments/inclinometer", {{"model", "INC-9"}, {"calibration_due", "2099-02-30"}}, d_->token);
    EXPECT_EQ(r->status, 400) << r->body;
    EXPECT_NE(r->body.find("'2099-02-30' is not a date YYYY-MM-DD"), std::string::npos) << r->body;
    EXPECT_FALSE(fs::exists(dir_ / "config-changes.json"));
    r = put("/api/v1/config/instruments/inclinometer",
            {{"model", "INC-9"}, {"serial", "S-77"}, {"calibration_due", "2099-02-28"}, {"certificate", "PTB-77"}}, d_->token);
    ASSERT_EQ(r->status, 200) << r->body;
    r = put("/api/v1/config/laboratory", {{"name", "Example Sensor Lab"}, {"procedure", {{"id", "TB-1"}, {"version", "2"}}}}, d_->token);
    // The second PUT may meet the reload of the first (no connection while it restarts): sent again.
    for (int i = 0; i < 100 && (!r || r->status != 200); ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        r = put("/api/v1/config/laboratory", {{"name", "Example Sensor Lab"}, {"procedure", {{"id", "TB-1"}, {"version", "2"}}}}, d_->token);
    }
    ASSERT_TRUE(r) << read_file((dir_ / "daemon.err").string());
    ASSERT_EQ(r->status, 200) << r->body;
    wait_station([](const json&) { return true; });
    auto [st, run] = post("/api/v1/sweeps", sweep_body());
    for (int i = 0; i < 100 && st != 202; ++i) {  // the laboratory's reload may still be under way
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        std::tie(st, run) = post("/api/v1/sweeps", sweep_body());
    }
    ASSERT_EQ(st, 202) << run.dump();
    wait_state(run["id"].get<std::int64_t>(), "completed");
    const auto html = cli_->Get("/api/v1/devices/MA7/certificate")->body;
    EXPECT_NE(html.find("<td>inclinometer (angle)</td><td>INC-9, serial S-77</td><td>PTB-77</td>"), std::string::npos)
        << html.substr(html.find("Metrological"), 600);
    EXPECT_NE(html.find("<strong>Example Sensor Lab</strong>"), std::string::npos);
    EXPECT_NE(html.find("procedure</th><td>TB-1, version 2"), std::string::npos);
}

// A run started the moment a change is answered runs on the change: the
// engine stays closed from the change until its reload, so no run can start
// between them on the old config (the reload would then find the station
// busy and leave the change kept but not applied). Eight rounds, each
// starting a run as fast as the client can after the answer.
TEST_F(ConfigChanges, ARunStartedRightAfterAChangeRunsOnIt) {
    start_with_file();
    for (int round = 0; round < 8; ++round) {
        const std::string lab = "Lab round " + std::to_string(round);
        auto r = put("/api/v1/config/laboratory", {{"name", lab}}, d_->token);
        for (int i = 0; i < 100 && (!r || r->status != 200); ++i) {  // the previous round's reload may be under way
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
            r = put("/api/v1/config/laboratory", {{"name", lab}}, d_->token);
        }
        ASSERT_TRUE(r && r->status == 200) << (r ? r->body : read_file((dir_ / "daemon.err").string()));
        auto [st, run] = post("/api/v1/sweeps", sweep_body());
        for (int i = 0; i < 400 && st != 202; ++i) {  // refused while the reload is under way, then started
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
            std::tie(st, run) = post("/api/v1/sweeps", sweep_body());
        }
        ASSERT_EQ(st, 202) << run.dump();
        const auto id = run["id"].get<std::int64_t>();
        const auto config = get("/api/v1/sweeps/" + std::to_string(id) + "/config");
        EXPECT_EQ(config["laboratory"].value("name", ""), lab) << "round " << round << ": run " << id;
        wait_state(id, "completed");
    }
}

// The config changes between runs: a change while one runs is refused (409,
// naming it), and nothing is written.
TEST_F(ConfigChanges, AChangeWhileARunIsInProgressIsRefused) {
    start_with_file(false);  // real time: the run lasts
    auto [st, run] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202) << run.dump();
    const auto id = run["id"].get<std::int64_t>();
    auto r = put("/api/v1/config/parts/MA-200", {{"max_abs_misalignment_deg", 0.5}}, d_->token);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 409) << r->body;
    EXPECT_NE(r->body.find("the config changes between runs: run " + std::to_string(id)), std::string::npos) << r->body;
    EXPECT_FALSE(fs::exists(dir_ / "config-changes.json"));
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/abort", "").first, 200);
    wait_state(id, "aborted");
}

// On the embedded default there is no config file to change over: refused, saying so.
TEST_F(ConfigChanges, TheEmbeddedDefaultTakesNoChanges) {
    start();
    auto r = put("/api/v1/config/parts/MA-200", {{"max_abs_misalignment_deg", 0.5}}, d_->token);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 409) << r->body;
    EXPECT_NE(r->body.find("runs on the embedded default config"), std::string::npos) << r->body;
}

// tiltbench config set|show: the block from a file, the change named; a
// missing key is a usage error (2) that sends nothing.
TEST_F(ConfigChanges, TheCliSetsAPartAndShowsTheChanges) {
    start_with_file();
    const auto block = dir_ / "part.json";
    std::ofstream(block) << R"({"max_abs_misalignment_deg": 0.8, "estimator": "sine_fit"})";
    const auto cli = [&](const std::string& args) {
        const std::string cmd = std::string(TILTBENCH_CLI) + " config " + args + " --url http://127.0.0.1:" + std::to_string(d_->port) +
                                " --token-file " + (dir_ / "token").string() + " >" + (dir_ / "o").string() + " 2>" + (dir_ / "e").string();
        const int st = std::system(cmd.c_str());
        return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    };
    EXPECT_EQ(cli("set part --file " + block.string()), 2);
    EXPECT_NE(read_file((dir_ / "e").string()).find("name the part number"), std::string::npos) << read_file((dir_ / "e").string());
    EXPECT_FALSE(fs::exists(dir_ / "config-changes.json"));
    ASSERT_EQ(cli("set part MA-250 --file " + block.string()), 0) << read_file((dir_ / "e").string());
    EXPECT_EQ(read_file((dir_ / "o").string()).rfind("changed part MA-250 in " + (dir_ / "config-changes.json").string() + "; ", 0), 0u)
        << read_file((dir_ / "o").string());
    wait_station([](const json& s) { return part_of(s, "MA-250") != nullptr; });
    ASSERT_EQ(cli("show"), 0) << read_file((dir_ / "e").string());
    EXPECT_NE(read_file((dir_ / "o").string()).find("\"max_abs_misalignment_deg\": 0.8"), std::string::npos) << read_file((dir_ / "o").string());
}

// An admin's top-level settings: the default profile changes; what names the
// station, its records or its API stays the file's (400), a part or profile
// goes by its own route (400), and an engineer may not (403).
TEST_F(ConfigChanges, AnAdminsStationSettingsChangeButNotTheStationsIdentityOrItsApi) {
    start_with_file();
    const auto emil = user_token("emil", "engineer");
    auto r = put("/api/v1/config/station", {{"default_profile", "quick"}}, emil);
    EXPECT_EQ(r->status, 403) << r->body;
    r = put("/api/v1/config/station", {{"api", {{"port", 1}}}}, d_->token);
    EXPECT_EQ(r->status, 400) << r->body;
    EXPECT_NE(r->body.find("\\\"api\\\" is the config file's to say"), std::string::npos) << r->body;
    r = put("/api/v1/config/station", {{"limits", json::array()}}, d_->token);
    EXPECT_EQ(r->status, 400) << r->body;
    EXPECT_NE(r->body.find("changes by its own route (PUT /api/v1/config/parts/{part})"), std::string::npos) << r->body;
    r = put("/api/v1/config/station", {{"default_profile", "no-such-profile"}}, d_->token);
    EXPECT_EQ(r->status, 400) << r->body;
    EXPECT_NE(r->body.find("no-such-profile"), std::string::npos) << r->body;
    EXPECT_FALSE(fs::exists(dir_ / "config-changes.json"));
    r = put("/api/v1/config/station", {{"default_profile", "quick"}}, d_->token);
    ASSERT_EQ(r->status, 200) << r->body;
    wait_station([](const json& s) { return s.value("default_profile", "") == "quick"; });
}
