// The real tiltbenchd process over real HTTP on loopback: full sweeps, bad
// requests of every kind, auth, SIGTERM and kill -9 with resume.
#include <gtest/gtest.h>
#include <httplib.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "daemon_fixture.hpp"
#include "daemon_process.hpp"
#include "files.hpp"
#include "prometheus.hpp"
#include "sim_process.hpp"
#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/api.hpp"
#include "tiltbench/drivers/registry.hpp"

using nlohmann::json;
using tiltbench::testing_support::Daemon;
using tiltbench::testing_support::DaemonProcess;
using tiltbench::testing_support::SimProcess;
using tiltbench::testing_support::samples;
namespace fs = std::filesystem;


// A device's history is made once and kept until the next commit: asked
// again, the event loop gives the kept answer itself (counted on="loop" in
// /metrics, no worker made it again); after a commit (the device's next
// sweep) the answer has it.
TEST_F(Daemon, AKeptHistoryIsGivenOnTheLoopUntilTheNextCommit) {
    start();
    const auto hits = [&](const char* on) {
        auto r = cli_->Get("/metrics");
        return r ? samples(r->body)[std::string("tiltbench_answer_cache_hits_total{on=\"") + on + "\"}"] : -1.0;
    };
    const auto made = [&] {
        auto r = cli_->Get("/metrics");
        return r ? samples(r->body)["tiltbench_answer_cache_made_total"] : -1.0;
    };
    auto [status, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202) << body.dump();
    wait_state(body["id"].get<std::int64_t>(), "completed");
    const std::string path = "/api/v1/devices/MA7/history";
    const auto first = get(path);
    ASSERT_EQ(first["sweeps"].size(), 1u);
    const double loop_before = hits("loop"), made_before = made();
    for (int i = 0; i < 5; ++i) EXPECT_EQ(get(path), first);
    EXPECT_EQ(hits("loop") - loop_before, 5) << "the kept answer given on the event loop";
    EXPECT_EQ(made() - made_before, 0) << "and not made again";
    EXPECT_EQ(get(path + "?limit=5")["sweeps"].size(), 1u) << "another page is another answer";
    EXPECT_EQ(get(path + "?limit=0x", 400)["error"], "bad_request") << "a bad page is its handler's 400, not a kept answer";

    auto [status2, body2] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status2, 202) << body2.dump();
    const auto second_id = body2["id"].get<std::int64_t>();
    wait_state(second_id, "completed");
    json now;
    for (int i = 0; i < 500; ++i) {
        now = get(path);
        if (now["sweeps"].size() == 2u && now["sweeps"][0].value("status", "") == "completed") break;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    ASSERT_EQ(now["sweeps"].size(), 2u) << "the commit's sweep is in the next answer: " << now.dump();
    EXPECT_EQ(now["sweeps"][0]["run_id"], second_id);
    EXPECT_EQ(now["sweeps"][0]["status"], "completed");
    EXPECT_EQ(now["sweeps"][1], first["sweeps"][0]);
}

TEST_F(Daemon, FullSweepThroughRestStoresEstimatesHistoryAndLotStatistics) {
    start();
    EXPECT_EQ(get("/api/v1/health")["status"], "ok");
    const auto station = get("/api/v1/station");
    EXPECT_EQ(station["drivers"].size(), 3u);
    EXPECT_TRUE(station["drivers"][0]["connected"].get<bool>());
    auto [status, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202) << body.dump();
    const auto id = body["id"].get<std::int64_t>();
    const auto run = wait_state(id, "completed");
    ASSERT_EQ(run["sweeps"].size(), 3u);
    const double truth[] = {0.42, 0.74, 0.46};
    for (int i = 0; i < 3; ++i) {
        const auto& s = run["sweeps"][i];
        EXPECT_EQ(s["points"], 69);
        EXPECT_TRUE(s["verdict"]["pass"].get<bool>());
        bool seen = false;
        for (const auto& e : s["estimates"])
            if (e["estimator"] == "sine_fit") {
                seen = true;
                EXPECT_NEAR(e["misalignment_deg"].get<double>(), truth[i], 4 * e["uncertainty_deg"].get<double>());
            }
        EXPECT_TRUE(seen);
    }
    const auto h = get("/api/v1/devices/MA7/history");
    ASSERT_EQ(h["sweeps"].size(), 1u);
    EXPECT_EQ(h["sweeps"][0]["lot"], "L2015-06");
    const auto lot = get("/api/v1/lots/L2015-06?estimator=sine_fit");
    EXPECT_EQ(lot["estimators"]["sine_fit"]["devices"], 3);
    EXPECT_EQ(lot["spec"]["yield"], 1.0);
    EXPECT_EQ(lot["spec"]["estimator"], "sine_fit");
    EXPECT_EQ(lot["spec"]["limit_deg"], 1.0);
    EXPECT_EQ(get("/api/v1/lots")["lots"][0]["devices"], 3);
    EXPECT_EQ(get("/api/v1/lots")["lots"][0]["yield"], 1.0);
    auto csv = cli_->Get(("/api/v1/sweeps/" + std::to_string(id) + "/points.csv").c_str());
    ASSERT_TRUE(csv);
    EXPECT_EQ(csv->get_header_value("Content-Type"), "text/csv; charset=utf-8");
    // Columns by serial, the header first; the run's record in `#` lines above it when asked for.
    EXPECT_EQ(csv->body.rfind("seq,time_utc,target_deg,angle_deg,angle_deg_std,temperature_c,humidity_pct,MA6_v,MA6_v_std,MA6_v_n,MA7_v,", 0), 0u)
        << csv->body.substr(0, 800);
    const auto commented = cli_->Get(("/api/v1/sweeps/" + std::to_string(id) + "/points.csv?metadata=comments").c_str());
    ASSERT_TRUE(commented);
    for (const char* meta : {"# lot: L2015-06\n", "# part_number: MA-100\n", "# station: sim-station\n", "# profile: quick\n",
                             "# orientation_deg: 0\n", "# software_version: ", "# git_commit: ", "# config_hash: fnv1a64:",
                             "# started_utc: 20", "# column MA8_v: the output of device MA8, slot C, sweep "})
        EXPECT_NE(commented->body.find(meta), std::string::npos) << meta;
    EXPECT_EQ(commented->body.substr(commented->body.find("\nseq,") + 1), csv->body) << "the same table after the # lines";
    std::size_t rows = 0;
    for (std::size_t at = 0; at < csv->body.size();) {
        const auto nl = csv->body.find('\n', at);
        if (csv->body[at] != '#') ++rows;
        at = nl == std::string::npos ? csv->body.size() : nl + 1;
    }
    EXPECT_EQ(rows, 1u + 69u);  // the header and a row a point
}

// What a sweep on this station runs against: its profiles, its parts with
// their spec limits and judging estimator, and on a simulated bench the DUTs'
// true parameters that results are checked against.
TEST_F(Daemon, StationShowsProfilesPartsAndASimulatedBenchsTruth) {
    start();
    const auto st = get("/api/v1/station");
    std::vector<std::string> profiles;
    for (const auto& p : st["profiles"]) profiles.push_back(p["name"]);
    const auto embedded = tiltbench::config::load_station(tiltbench::config::default_station_json(), "(embedded)");
    ASSERT_TRUE(embedded.station);
    std::vector<std::string> expected;
    for (const auto& p : embedded.station->profiles) expected.push_back(p.name);
    EXPECT_EQ(profiles, expected);
    EXPECT_EQ(st["profiles"][3]["name"], "quick");
    EXPECT_EQ(st["profiles"][3]["angles_deg"].size(), 69u);
    EXPECT_TRUE(st["profiles"][0].contains("sweep_timeout_s"));
    EXPECT_FALSE(st["default_profile"].get<std::string>().empty());
    ASSERT_FALSE(st["parts"].empty());
    bool ma100 = false;
    for (const auto& p : st["parts"])
        if (p["part_number"] == "MA-100") {
            ma100 = true;
            EXPECT_GT(p["max_abs_misalignment_deg"].get<double>(), 0);
            EXPECT_EQ(p["estimator"], "sine_fit");
        }
    EXPECT_TRUE(ma100) << st["parts"].dump();
    EXPECT_EQ(st["dut_slots"].size(), 3u);
    ASSERT_EQ(st["simulated_duts"].size(), 3u);
    EXPECT_EQ(st["simulated_duts"][1]["name"], "MA7");
    EXPECT_DOUBLE_EQ(st["simulated_duts"][1]["misalignment_deg"].get<double>(), 0.74);
    EXPECT_DOUBLE_EQ(st["simulated_duts"][1]["sensitivity_v_per_g"].get<double>(), 0.1);
}

TEST_F(Daemon, MutatingRequestsNeedTheTokenAndChangeNothingWithout) {
    start();
    EXPECT_EQ(post("/api/v1/sweeps", sweep_body(), false).first, 401);
    auto r = cli_->Post("/api/v1/sweeps", {{"Authorization", "Bearer not-the-token"}}, sweep_body(), "application/json");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 401);
    EXPECT_EQ(json::parse(r->body)["detail"], "the token is wrong, revoked or expired (sign in again, or ask for a new one)");
    EXPECT_TRUE(get("/api/v1/lots")["lots"].empty());
    EXPECT_EQ(post("/api/v1/sweeps/1/abort", "", false).first, 401);
    EXPECT_EQ(post("/api/v1/prompts/1", R"({"action":"done"})", false).first, 401);
    // The token file is the service's alone.
    EXPECT_EQ(fs::status(dir_ / "token").permissions() & fs::perms::all, fs::perms::owner_read | fs::perms::owner_write);
}

TEST_F(Daemon, BadRequestsGetTheirFourHundredsAndTheServiceLives) {
    // Real time: the run paused below must still be running when the pause
    // arrives (in virtual time a paper run can end within the POST's round trip).
    start({});
    auto expect = [&](const std::string& path, const std::string& body, int code, const std::string& error) {
        const auto [st, j] = post(path, body);
        EXPECT_EQ(st, code) << path << " " << body << " -> " << j.dump();
        EXPECT_EQ(j.value("error", ""), error) << j.dump();
        EXPECT_FALSE(j.value("detail", "").empty());
    };
    expect("/api/v1/sweeps", "{not json", 400, "malformed_json");
    expect("/api/v1/sweeps", "[1,2]", 400, "bad_request");
    expect("/api/v1/sweeps", R"({"devices":"MA6","lot":"L","part_number":"P"})", 400, "bad_request");
    expect("/api/v1/sweeps", R"({"devices":["MA6"],"lot":"L","part_number":"P","colour":"red"})", 400, "bad_request");
    expect("/api/v1/sweeps", R"({"devices":["MA6"],"lot":"L","part_number":"P","profile":"sideways"})", 400, "bad_request");
    expect("/api/v1/sweeps", R"({"devices":["MA6"],"lot":"L","part_number":"P","orientation":45})", 400, "bad_request");
    expect("/api/v1/sweeps", R"({"devices":["MA6"],"lot":"L","part_number":"MA-100","partner":77})", 404, "not_found");
    // A part with no spec limit: refused, naming the parts it knows, unless no verdict is asked for.
    const auto [part_status, part] = post("/api/v1/sweeps", R"({"devices":["MA6"],"lot":"L","part_number":"P"})");
    EXPECT_EQ(part_status, 400);
    EXPECT_NE(part.value("detail", "").find("part number 'P' has no spec limit"), std::string::npos) << part.dump();
    EXPECT_NE(part.value("detail", "").find("known parts: MA-100 (|E| <= 1.000 deg by sine_fit)"), std::string::npos);
    EXPECT_NE(part.value("detail", "").find("\"verdict\": false"), std::string::npos);
    expect("/api/v1/sweeps", std::string(70000, ' '), 413, "too_large");
    expect("/api/v1/sweeps/99/pause", "", 409, "conflict");
    expect("/api/v1/sweeps/99/resume", "", 404, "not_found");
    expect("/api/v1/prompts/3", R"({"action":"maybe"})", 400, "bad_request");
    expect("/api/v1/prompts/3", R"({"action":"done"})", 409, "conflict");  // the sim fixture takes no prompts
    EXPECT_EQ(get("/api/v1/sweeps/99", 404)["error"], "not_found");
    EXPECT_EQ(get("/api/v1/sweeps/x1", 400)["error"], "bad_request");
    EXPECT_EQ(get("/api/v1/devices/nobody/history", 404)["error"], "not_found");
    EXPECT_EQ(get("/api/v1/lots/none", 404)["error"], "not_found");
    EXPECT_EQ(get("/api/v1/lots?limit=0", 400)["error"], "bad_request");
    EXPECT_EQ(get("/api/v1/nothing/here", 404)["error"], "not_found");
    EXPECT_EQ(get("/api/v1/prompts/current", 404)["error"], "no_prompt");
    // Busy: a paused run holds the bench.
    auto [st, j] = post("/api/v1/sweeps", sweep_body("paper"));
    ASSERT_EQ(st, 202);
    const auto id = j["id"].get<std::int64_t>();
    post("/api/v1/sweeps/" + std::to_string(id) + "/pause", "");
    wait_state(id, "paused");
    expect("/api/v1/sweeps", sweep_body("quick", "X"), 409, "busy");
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/abort", "").first, 200);
    wait_state(id, "aborted");
    EXPECT_EQ(get("/api/v1/health")["status"], "ok");
}

TEST_F(Daemon, OpenApiDocumentListsExactlyTheRoutesThatExist) {
    start();
    const auto doc = get("/api/v1/openapi.json");
    EXPECT_EQ(doc["openapi"], "3.0.3");
    std::vector<std::string> listed;
    for (auto it = doc["paths"].begin(); it != doc["paths"].end(); ++it)
        for (auto m = it.value().begin(); m != it.value().end(); ++m) {
            std::string method = m.key();
            std::transform(method.begin(), method.end(), method.begin(), ::toupper);
            listed.push_back(method + " " + it.key());
        }
    auto routes = tiltbench::daemon::Api::routes();
    std::sort(listed.begin(), listed.end());
    std::sort(routes.begin(), routes.end());
    EXPECT_EQ(listed, routes);
    // And each documented GET path answers something other than "no such route".
    for (const auto& r : routes) {
        if (r.rfind("GET ", 0) != 0 || r.find("events") != std::string::npos) continue;
        std::string path = r.substr(4);
        for (const char* p : {"{id}", "{serial}", "{lot}"})
            if (auto at = path.find(p); at != std::string::npos) path.replace(at, std::string(p).size(), "1");
        auto res = cli_->Get(path.c_str());
        ASSERT_TRUE(res);
        const auto j = json::parse(res->body, nullptr, false);  // a page or a figure is not JSON, and is not "no such route"
        if (!j.is_discarded()) {
            EXPECT_NE(j.value("detail", ""), "no such route") << path;
        }
    }
}

TEST_F(Daemon, SigtermInterruptsTheRunAndExitsZeroKill9ThenResumeCompletesWithEveryPointOnce) {
    // Real time, a fast profile: about 0.1 s a point.
    const auto fast = fast_config();
    start({"--config", fast});
    auto [st, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202);
    const auto id = body["id"].get<std::int64_t>();
    // Let a few points land, then kill -9 in the middle of the sweep.
    for (int i = 0; i < 200 && get("/api/v1/sweeps/" + std::to_string(id))["sweeps"][0]["points"].get<int>() < 5; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    d_->kill9();
    // Restart: the run is interrupted; resume it.
    start({"--config", fast});
    auto run = get("/api/v1/sweeps/" + std::to_string(id));
    EXPECT_EQ(run["state"], "interrupted");
    const int kept = run["sweeps"][0]["points"];
    EXPECT_GE(kept, 5);
    EXPECT_LT(kept, 69);
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/resume", "").first, 200);
    // SIGTERM mid-run: interrupted again, exit 0.
    for (int i = 0; i < 200 && get("/api/v1/sweeps/" + std::to_string(id))["sweeps"][0]["points"].get<int>() < kept + 3; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    EXPECT_EQ(d_->terminate(), 0);
    start({"--config", fast});
    EXPECT_EQ(get("/api/v1/sweeps/" + std::to_string(id))["state"], "interrupted");
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/resume", "").first, 200);
    run = wait_state(id, "completed", 60);
    for (const auto& s : run["sweeps"]) {
        EXPECT_EQ(s["points"], 69);
        EXPECT_EQ(s["status"], "completed");
    }
    // Every point once: the CSV has 69 rows with seq 0..68.
    auto csv = cli_->Get(("/api/v1/sweeps/" + std::to_string(id) + "/points.csv").c_str());
    ASSERT_TRUE(csv);
    std::istringstream in(csv->body);
    std::string line;
    int expect_seq = 0;
    while (std::getline(in, line)) {
        if (line.empty() || line[0] == '#' || line.rfind("seq", 0) == 0) continue;
        EXPECT_EQ(std::stoi(line.substr(0, line.find(','))), expect_seq++);
    }
    EXPECT_EQ(expect_seq, 69);
}

TEST(DaemonCheckConfig, PrintsEveryErrorAndExitsNonZero) {
    char tmpl[] = "/tmp/tiltbench-check-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    const std::string bad = std::string(tmpl) + "/bad.json", good = std::string(tmpl) + "/good.json";
    auto j = json::parse(tiltbench::config::default_station_json());
    std::ofstream(good) << j.dump();
    j["duts"][0]["channel"] = 9;
    j["api"]["port"] = 0;
    std::ofstream(bad) << j.dump();
    const std::string exe = TILTBENCHD;
    EXPECT_EQ(WEXITSTATUS(std::system((exe + " --check-config " + good + " > /dev/null").c_str())), 0);
    const std::string err = std::string(tmpl) + "/err";
    EXPECT_EQ(WEXITSTATUS(std::system((exe + " --check-config " + bad + " 2> " + err).c_str())), 1);
    std::ifstream in(err);
    std::stringstream ss;
    ss << in.rdbuf();
    EXPECT_NE(ss.str().find(bad + ": duts[0].channel: the accelerometer has 3 channel(s)"), std::string::npos) << ss.str();
    EXPECT_NE(ss.str().find(bad + ": api.port: must be between 1 and 65535, not 0"), std::string::npos) << ss.str();
    fs::remove_all(tmpl);
}

// Under journald (JOURNAL_STREAM names our stderr) the records go to the
// journal itself (sd-journal, with their fields; tools/systemd-check reads
// them there); TILTBENCH_LOG=stderr keeps them on stderr, each line with its
// syslog priority as "<N>". Elsewhere: a time and the level.
TEST(DaemonLogs, JournalPrioritiesOnlyWhenStderrIsTheJournal) {
    char tmpl[] = "/tmp/tiltbench-logs-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    const std::string err = std::string(tmpl) + "/err", exe = TILTBENCHD;
    auto run = [&](const std::string& env) {
        const std::string cmd = ": > " + err + "; " + env + " " + exe + " --config " + tmpl + "/absent.json 2>> " + err;
        EXPECT_EQ(WEXITSTATUS(std::system(cmd.c_str())), 1);
        return tiltbench::testing_support::read_file(err);
    };
    const std::string missing = std::string("cannot read ") + tmpl + "/absent.json: No such file or directory";
    EXPECT_EQ(run("TILTBENCH_LOG=stderr JOURNAL_STREAM=$(stat -c %d:%i " + err + ")"), "<2>" + missing + "\n");
    const auto plain = run("JOURNAL_STREAM=1:2");  // some other stream: not the journal
    EXPECT_EQ(plain.substr(0, 2), "20") << plain;    // the date
    EXPECT_NE(plain.find(" critical: " + missing), std::string::npos) << plain;
    fs::remove_all(tmpl);
}

TEST_F(Daemon, EventStreamCarriesProgressToTheEnd) {
    start();
    std::string stream;
    std::atomic<bool> done{false};
    // From the event id before the start: nothing is missed however late the listener connects.
    const auto after = get("/api/v1/health")["last_event_id"].get<std::int64_t>();
    std::thread listener([&] {
        httplib::Client c("127.0.0.1", d_->port);
        c.set_read_timeout(20, 0);
        c.Get(("/api/v1/events?after=" + std::to_string(after)).c_str(), [&](const char* data, std::size_t n) {
            stream.append(data, n);
            if (stream.find("\"state\":\"completed\"") != std::string::npos) done = true;
            return !done.load();
        });
    });
    auto [st, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202);
    listener.join();
    EXPECT_TRUE(done);
    EXPECT_NE(stream.find("event: progress\ndata: "), std::string::npos);
    EXPECT_NE(stream.find("\"state\":\"sampling\""), std::string::npos);
}

namespace {

// config/examples/station-modbus-demo.json pointed at a tiltbench-sim, with a
// faster stage than the preset's 2000 Hz: 20000 Hz = 200 deg/s (the word
// named "speed", as in the preset, whence the daemon's motion timeout).
json modbus_demo(const SimProcess& sim) {
    std::ifstream in(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/station-modbus-demo.json");
    std::stringstream ss;
    ss << in.rdbuf();
    auto j = json::parse(ss.str());
    for (const char* role : {"fixture", "inclinometer", "accelerometer", "environment"}) {
        j["drivers"][role]["port"] = sim.tcp_port;
        j["drivers"][role]["response_timeout_s"] = 0.3;
    }
    json words = json::array();
    for (double v : {0.0, 1.0}) words.push_back({{"type", "i32"}, {"value", v}});
    words.push_back({{"type", "i32"}, {"target", true}});
    words.push_back({{"name", "speed"}, {"type", "i32"}, {"value", 20000.0}});
    for (double v : {1500.0, 1500.0, 1000.0, 1.0}) words.push_back({{"type", "i32"}, {"value", v}});
    j["drivers"]["fixture"]["move"] = {{"address", 88}, {"words", words}};
    return j;
}

}  // namespace

TEST_F(Daemon, OverModbusTcpAFaultPausesTheRunAndResumeAfterClearingCompletesIt) {
    SimProcess sim(TILTBENCH_SIM, {"--tcp-port", "0"});
    const auto j = modbus_demo(sim);
    std::ofstream(dir_ / "modbus.json") << j.dump();
    start({"--config", (dir_ / "modbus.json").string(), "--presets-dir", std::string(TILTBENCH_SOURCE_DIR) + "/config/devices"});
    const auto station = get("/api/v1/station");
    EXPECT_EQ(station["drivers"][1]["type"], "modbus_tcp");
    EXPECT_TRUE(station["drivers"][1]["connected"].get<bool>());
    auto [st, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202) << body.dump();
    const auto id = body["id"].get<std::int64_t>();
    for (int i = 0; i < 400 && get("/api/v1/sweeps/" + std::to_string(id))["sweeps"][0]["points"].get<int>() < 5; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    sim.send("fault 80:no_reply");  // the inclinometer stops answering
    auto run = wait_state(id, "paused", 60);
    const std::string reason = run["progress"]["reason"];
    EXPECT_NE(reason.find("failed 4 times"), std::string::npos) << reason;
    EXPECT_NE(reason.find("inclinometer (modbus_tcp 127.0.0.1:" + std::to_string(sim.tcp_port) + " unit 80)"), std::string::npos) << reason;
    EXPECT_NE(reason.find("Connection timed out"), std::string::npos) << reason;
    const int kept = run["sweeps"][0]["points"];
    sim.send("clear");
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/resume", "").first, 200);
    run = wait_state(id, "completed", 120);
    const double truth[] = {0.42, 0.74, 0.46};
    for (int i = 0; i < 3; ++i) {
        const auto& s = run["sweeps"][i];
        EXPECT_EQ(s["points"], 73);  // the Modbus demo config's own quick profile
        EXPECT_GE(s["points"].get<int>(), kept);
        for (const auto& e : s["estimates"]) {
            if (e["estimator"] == "sine_fit") {
                // 1 mV steps of the analog module add to the noise: within 4σ and its quantization.
                EXPECT_NEAR(e["misalignment_deg"].get<double>(), truth[i], 4 * e["uncertainty_deg"].get<double>() + 0.1);
            }
        }
    }
    // The XY-MD02 at unit 4 read the room at every point: the certificate states it (the sim's 22.4 degC, 41.5 %RH).
    EXPECT_EQ(station["drivers"][3]["role"], "environment");
    EXPECT_EQ(station["drivers"][3]["model"], "XY-MD02");
    auto c = cli_->Get("/api/v1/devices/MA7/certificate");
    ASSERT_TRUE(c);
    const auto at = c->body.find("<th scope=\"row\">temperature</th><td>");
    ASSERT_NE(at, std::string::npos) << c->body.substr(c->body.find("Environmental"), 400);
    const double t_mean = std::stod(c->body.substr(at + 36, 8));
    EXPECT_NEAR(t_mean, 22.4, 0.05);
    EXPECT_NE(c->body.find("recorded</th><td>at 73 of the sweep's 73 points, by XY XY-MD02"), std::string::npos);
    EXPECT_NE(c->body.find("relative humidity</th><td>41."), std::string::npos);
}

// Issue 29: the drive stops moving (tiltbench-sim's "stuck": busy forever,
// never in position). The move's own motion timeout, from the drive's speed
// word (200 deg/s) and the distance, ends each try after about 5 s, not
// point_timeout_s (60 s): the run pauses after two tries, well within a
// minute, naming the drive's status; cleared, resume completes it.
TEST_F(Daemon, OverModbusTcpAStuckStagePausesTheRunWithinAMinuteByItsMotionTimeout) {
    SimProcess sim(TILTBENCH_SIM, {"--tcp-port", "0"});
    auto j = modbus_demo(sim);
    auto coarse = j["profiles"][0];  // 21 points, 10 deg apart
    coarse["name"] = "coarse";
    coarse["ranges"][0]["step_deg"] = 10;
    j["profiles"].push_back(coarse);
    std::ofstream(dir_ / "modbus.json") << j.dump();
    start({"--config", (dir_ / "modbus.json").string(), "--presets-dir", std::string(TILTBENCH_SOURCE_DIR) + "/config/devices"});
    auto [st, body] = post("/api/v1/sweeps", sweep_body("coarse"));
    ASSERT_EQ(st, 202) << body.dump();
    const auto id = body["id"].get<std::int64_t>();
    for (int i = 0; i < 400 && get("/api/v1/sweeps/" + std::to_string(id))["sweeps"][0]["points"].get<int>() < 5; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    sim.send("fault 2:stuck");
    const auto stuck_at = std::chrono::steady_clock::now();
    auto run = wait_state(id, "paused", 60);
    const double took_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - stuck_at).count();
    std::printf("paused %.1f s after the stage stuck: %s\n", took_s, run["progress"]["reason"].get<std::string>().c_str());
    EXPECT_LT(took_s, 30.0);  // two motion timeouts of 5 s and a little, a backoff, under load
    const std::string reason = run["progress"]["reason"];
    EXPECT_NE(reason.find("failed 2 times: fixture (modbus_tcp 127.0.0.1:" + std::to_string(sim.tcp_port) + " unit 2): stalled"),
              std::string::npos)
        << reason;
    EXPECT_NE(reason.find("deg/s, the fixture's speed"), std::string::npos) << reason;
    EXPECT_NE(reason.find("200.0 deg/s"), std::string::npos) << reason;
    EXPECT_NE(reason.find("SYS-BSY MOVE"), std::string::npos) << reason;  // what the drive said
    sim.send("clear");
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/resume", "").first, 200);
    run = wait_state(id, "completed", 120);
    for (const auto& s : run["sweeps"]) EXPECT_EQ(s["points"], 21);
}

// A glitch on the real bench over Modbus (issue 28): tiltbench-sim's first DUT reads +20 mV for the 8 reads of its
// first point at -90 deg (about 40 of that point's sigma). The daemon finds it an outlier after the last point, takes
// -90 again once for every device over Modbus, stores both readings and analyses with the second; the run's estimate
// says so, and /metrics counts it.
TEST_F(Daemon, OverModbusTcpAGlitchedPointIsTakenAgainOnceAndCounted) {
    const auto sim_cfg = dir_ / "sim.json";
    std::ofstream(sim_cfg) << json{{"duts",
                                    {{{"offset_v", 2.09}, {"sensitivity_v_per_g", 0.1}, {"misalignment_deg", 0.42}, {"noise_v", 0.002},
                                      {"glitch", {{"at_deg", -90}, {"v", 0.02}, {"samples", 8}}}},
                                     {{"offset_v", 2.15}, {"sensitivity_v_per_g", 0.1}, {"misalignment_deg", 0.74}, {"noise_v", 0.002}},
                                     {{"offset_v", 2.25}, {"sensitivity_v_per_g", 0.1}, {"misalignment_deg", 0.46}, {"noise_v", 0.002}}}}}
                                  .dump();
    SimProcess sim(TILTBENCH_SIM, {"--tcp-port", "0", "--config", sim_cfg.string()});
    std::ofstream(dir_ / "modbus.json") << modbus_demo(sim).dump();
    start({"--config", (dir_ / "modbus.json").string(), "--presets-dir", std::string(TILTBENCH_SOURCE_DIR) + "/config/devices"});
    auto [st, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202) << body.dump();
    const auto id = body["id"].get<std::int64_t>();
    const auto run = wait_state(id, "completed", 180);
    for (int i = 0; i < 3; ++i) EXPECT_EQ(run["sweeps"][i]["points"], 74) << "73 planned and -90 again, for every device";
    const auto text = run.dump();
    EXPECT_NE(text.find("\"retaken\""), std::string::npos) << text.substr(0, 2000);
    EXPECT_NE(text.find("was taken again (an outlier"), std::string::npos);
    httplib::Client c("127.0.0.1", d_->port);
    const auto m = c.Get("/metrics");
    ASSERT_TRUE(m);
    EXPECT_NE(m->body.find("tiltbench_points_retaken_total{reason=\"outlier\"} 1\n"), std::string::npos) << m->body;
    EXPECT_NE(m->body.find("tiltbench_points_retaken_total{reason=\"vibration\"} 0\n"), std::string::npos);
}

// The Waveshare unit as shipped (data type 2, 0-20 mA) and a station that
// does not opt in to "configure": the run stops in its preflight, before the
// stage moves, with every failed check in the reason; GET /station shows
// each. Once the data types are set (here by a driver with "configure", as a
// lab's tool would), resume completes the run with the right volts.
TEST_F(Daemon, OverModbusAUnitAsShippedStopsTheRunBeforeAnyMoveWithEveryCheckThenResumeCompletesIt) {
    SimProcess sim(TILTBENCH_SIM, {"--tcp-port", "0"});
    auto j = modbus_demo(sim);
    j["drivers"]["accelerometer"].erase("configure");
    auto coarse = j["profiles"][0];  // 21 points: enough for A and B
    coarse["name"] = "coarse";
    coarse["ranges"][0]["step_deg"] = 10;
    j["profiles"].push_back(coarse);
    std::ofstream(dir_ / "modbus.json") << j.dump();
    start({"--config", (dir_ / "modbus.json").string(), "--presets-dir", std::string(TILTBENCH_SOURCE_DIR) + "/config/devices"});
    auto station = get("/api/v1/station");
    const auto& accel = station["drivers"][2];
    EXPECT_EQ(accel["role"], "accelerometer");
    EXPECT_FALSE(accel["connected"].get<bool>());
    ASSERT_EQ(accel["checks"].size(), 8u) << station.dump();
    EXPECT_EQ(accel["checks"][2]["name"], "ain3 data type");
    EXPECT_FALSE(accel["checks"][2]["ok"].get<bool>());
    EXPECT_TRUE(station["drivers"][0]["checks"].empty());  // the drive's preset has none
    auto [st, body] = post("/api/v1/sweeps", sweep_body("coarse"));
    ASSERT_EQ(st, 202) << body.dump();
    const auto id = body["id"].get<std::int64_t>();
    auto run = wait_state(id, "paused", 30);
    const std::string reason = run["progress"]["reason"];
    EXPECT_EQ(reason.rfind("preflight: accelerometer (modbus_tcp 127.0.0.1:" + std::to_string(sim.tcp_port) +
                               " unit 1): 8 of 8 checks failed: ain1 data type: 2 (0-20 mA",
                           0),
              0u)
        << reason;
    EXPECT_NE(reason.find("ain8 data type: 2 (0-20 mA"), std::string::npos) << reason;
    for (const auto& s : run["sweeps"]) EXPECT_EQ(s["points"], 0);
    {  // the lab sets the data types
        using namespace tiltbench::drv;
        SteadyClock clock;
        BuildContext ctx{clock, std::string(TILTBENCH_SOURCE_DIR) + "/config/devices", {}, {}, {}};
        std::vector<std::string> errors;
        auto block = j["drivers"]["accelerometer"];
        block["configure"] = true;
        auto tool = build<Accelerometer>(Role::accelerometer, block, "tool", ctx, errors);
        ASSERT_TRUE(tool) << errors.front();
        tool->open(Io::within(clock, 5.0));
    }
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/resume", "").first, 200);
    run = wait_state(id, "completed", 120);
    const double offsets_v[] = {2.09, 2.15, 2.25};
    for (int i = 0; i < 3; ++i)
        for (const auto& e : run["sweeps"][i]["estimates"])
            if (e["estimator"] == "sine_fit") {
                EXPECT_NEAR(e["offset_v"].get<double>(), offsets_v[i], 0.01);  // not 4x (8.39 V)
                EXPECT_NEAR(e["sensitivity_v_per_g"].get<double>(), 0.1, 0.005);
            }
    station = get("/api/v1/station");
    for (const auto& c : station["drivers"][2]["checks"]) EXPECT_TRUE(c["ok"].get<bool>()) << c.dump();
}

// config/examples/station-rs485.json as a lab wires it: the WitMotion and the
// Waveshare unit on one RS-485 bus (9600 8N1), the AZ on its own (115200
// 8E1), over Modbus RTU against tiltbench-sim --rtu (its pseudo-terminals in
// place of the USB adapters; the sim's units as shipped, configured by the
// example's "configure": true). A sweep aborted mid-way leaves the drive
// ready, and the next one completes with the DUTs' truths.
TEST_F(Daemon, TheRs485ExampleSweepsOverRtuWithTheSensorsOnOneBusAndTheDriveOnItsOwn) {
    SimProcess sim(TILTBENCH_SIM, {"--tcp-port", "-1", "--rtu"});
    ASSERT_EQ(sim.rtu.at("inclinometer"), sim.rtu.at("analog"));  // one bus
    std::ifstream in(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/station-rs485.json");
    std::stringstream ss;
    ss << in.rdbuf();
    auto j = json::parse(ss.str());
    const std::string bus = j["drivers"]["inclinometer"]["device"];
    EXPECT_EQ(j["drivers"]["accelerometer"]["device"], bus);
    EXPECT_EQ(j["drivers"]["environment"]["device"], bus);  // the room sensor too, at its own address
    ASSERT_EQ(sim.rtu.at("room"), sim.rtu.at("inclinometer"));
    j["drivers"]["environment"]["device"] = sim.rtu.at("room");
    j["drivers"]["inclinometer"]["device"] = sim.rtu.at("inclinometer");
    j["drivers"]["accelerometer"]["device"] = sim.rtu.at("analog");
    j["drivers"]["fixture"]["device"] = sim.rtu.at("stage");
    j["drivers"]["fixture"]["move"] = modbus_demo(sim)["drivers"]["fixture"]["move"];  // the faster stage
    auto coarse = j["profiles"][1];
    coarse["name"] = "coarse";
    coarse["ranges"][0]["step_deg"] = 10;
    coarse.erase("dense");
    j["profiles"].push_back(coarse);
    std::ofstream(dir_ / "rs485.json") << j.dump();
    start({"--config", (dir_ / "rs485.json").string(), "--presets-dir", std::string(TILTBENCH_SOURCE_DIR) + "/config/devices"});
    const auto station = get("/api/v1/station");
    EXPECT_EQ(station["drivers"][1]["address"], sim.rtu.at("inclinometer") + " 9600 8N1 unit 80") << station.dump();
    EXPECT_EQ(station["drivers"][2]["address"], sim.rtu.at("analog") + " 9600 8N1 unit 1");
    EXPECT_EQ(station["drivers"][0]["address"], sim.rtu.at("stage") + " 115200 8E1 unit 2");
    EXPECT_EQ(station["drivers"][3]["address"], sim.rtu.at("room") + " 9600 8N1 unit 4");
    for (const auto& c : station["drivers"][2]["checks"]) {
        EXPECT_TRUE(c["ok"].get<bool>()) << c.dump();
        EXPECT_TRUE(c["configured"].get<bool>()) << c.dump();
    }
    // An abort mid-move stops the drive (STOP on, then off); the next sweep's moves start.
    auto [st0, first] = post("/api/v1/sweeps", sweep_body("coarse"));
    ASSERT_EQ(st0, 202) << first.dump();
    const auto first_id = first["id"].get<std::int64_t>();
    for (int i = 0; i < 400 && get("/api/v1/sweeps/" + std::to_string(first_id))["sweeps"][0]["points"].get<int>() < 3; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(first_id) + "/abort", "").first, 200);
    wait_state(first_id, "aborted", 30);
    auto [st, body] = post("/api/v1/sweeps", sweep_body("coarse"));
    ASSERT_EQ(st, 202) << body.dump();
    const auto run = wait_state(body["id"].get<std::int64_t>(), "completed", 120);
    const double truth[] = {0.42, 0.74, 0.46}, offsets_v[] = {2.09, 2.15, 2.25};
    for (int i = 0; i < 3; ++i)
        for (const auto& e : run["sweeps"][i]["estimates"])
            if (e["estimator"] == "sine_fit") {
                EXPECT_NEAR(e["misalignment_deg"].get<double>(), truth[i], 4 * e["uncertainty_deg"].get<double>() + 0.1);
                EXPECT_NEAR(e["offset_v"].get<double>(), offsets_v[i], 0.01);
            }
    // The XY-MD02 on the sensors' bus read the room at every point of the run.
    auto c = cli_->Get("/api/v1/devices/MA6/certificate");
    ASSERT_TRUE(c);
    const int points = run["sweeps"][0]["points"];
    EXPECT_NE(c->body.find("recorded</th><td>at " + std::to_string(points) + " of the sweep's " + std::to_string(points) +
                           " points, by XY XY-MD02"),
              std::string::npos)
        << c->body.substr(c->body.find("Environmental"), 500);
}

// A run's figures over HTTP: SVG with one mark per stored point, drawn from
// the same analysis the engine stored (its sine_fit E in the subtitle); a
// device or a plot that does not exist is a 404 that names what does.
// A sweep's figures are drawn with the config its run was made with (stored
// with the run), not today's: a slot's nominal phase changed after the run
// leaves the run's figure as it was, its E the stored one.
TEST_F(Daemon, ASweepsFigureIsDrawnWithItsRunsConfigNotTodays) {
    auto j = json::parse(tiltbench::config::default_station_json());
    const auto config = (dir_ / "station.json").string();
    j["duts"][1]["nominal_phase_deg"] = 0;
    std::ofstream(config) << j.dump();
    start({"--virtual-time", "--config", config});
    auto [status, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202) << body.dump();
    const auto id = body["id"].get<std::int64_t>();
    const auto run = wait_state(id, "completed");
    double stored_e = NAN;
    for (const auto& e : run["sweeps"][1]["estimates"])
        if (e["estimator"] == "sine_fit") stored_e = e["misalignment_deg"].get<double>();
    const std::string path = "/api/v1/sweeps/" + std::to_string(id) + "/plots/fit.svg?device=MA7";
    const auto before = cli_->Get(path.c_str());
    ASSERT_TRUE(before && before->status == 200);
    d_.reset();
    j["duts"][1]["nominal_phase_deg"] = 40;  // slot B (MA7) re-mounted 40 deg round, after the run
    std::ofstream(config) << j.dump();
    start({"--virtual-time", "--config", config});
    const auto after = cli_->Get(path.c_str());
    ASSERT_TRUE(after && after->status == 200);
    EXPECT_TRUE(after->body == before->body);
    char e[32];
    std::snprintf(e, sizeof e, "E = %+.4f deg", stored_e);
    EXPECT_NE(after->body.find(e), std::string::npos) << e;
}

TEST_F(Daemon, ARunsPlotsAreSvgOfItsStoredPoints) {
    start();
    auto [status, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202) << body.dump();
    const auto id = body["id"].get<std::int64_t>();
    const auto run = wait_state(id, "completed");
    const auto& ma7 = run["sweeps"][1];
    ASSERT_EQ(ma7["device"], "MA7");
    double stored_e = NAN;
    for (const auto& e : ma7["estimates"])
        if (e["estimator"] == "sine_fit") stored_e = e["misalignment_deg"].get<double>();
    const std::string base = "/api/v1/sweeps/" + std::to_string(id) + "/plots/";
    for (const char* kind : {"fit", "residuals", "derivative", "reciprocal"}) {
        auto r = cli_->Get((base + kind + ".svg?device=MA7").c_str());
        ASSERT_TRUE(r);
        ASSERT_EQ(r->status, 200) << kind << ": " << r->body;
        EXPECT_EQ(r->get_header_value("Content-Type"), "image/svg+xml") << kind;
        EXPECT_EQ(r->body.rfind("<svg", 0), 0u) << kind;
        EXPECT_NE(r->body.find("MA7, run " + std::to_string(id) + " at 0 deg"), std::string::npos) << kind;
        if (std::string(kind) == "fit") {
            std::size_t circles = 0;
            for (auto p = r->body.find("<circle"); p != std::string::npos; p = r->body.find("<circle", p + 1)) ++circles;
            EXPECT_EQ(circles, ma7["points"].get<std::size_t>() + 1);
            char e[32];
            std::snprintf(e, sizeof e, "E = %+.4f deg", stored_e);
            EXPECT_NE(r->body.find(e), std::string::npos) << e;
        }
    }
    EXPECT_EQ(get(base + "fit.svg?device=ZZ9", 404)["detail"], "run " + std::to_string(id) + " has no device 'ZZ9'; it has MA6, MA7, MA8");
    EXPECT_EQ(get(base + "pie.svg", 404)["detail"], "no plot 'pie.svg': fit.svg, residuals.svg, derivative.svg or reciprocal.svg");
    EXPECT_EQ(get("/api/v1/sweeps/999/plots/fit.svg", 404)["error"], "not_found");
}
