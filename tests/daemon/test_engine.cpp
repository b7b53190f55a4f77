// The sweep engine on the simulated bench in virtual time, with a real
// SQLite file: full sweeps, pause/resume, abort, restart and resume, driver
// faults that pause the run, and bad requests.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>

#include "engine_fixture.hpp"
#include "files.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/drivers/error.hpp"

using namespace tiltbench;
using namespace tiltbench::daemon;
using tiltbench::testing_support::read_file;
using namespace tiltbench::testing_support;
namespace fs = std::filesystem;


TEST_F(EngineTest, FullSweepOfThreeDutsStoresEstimatesAndVerdicts) {
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    const auto p = engine_->progress();
    ASSERT_EQ(p.state, State::completed) << p.reason;
    const std::size_t n = station_.profile("quick")->angles_deg.size();
    EXPECT_EQ(p.point, static_cast<int>(n));
    expect_points_once(run, n);
    const auto sweeps = store_->sweeps_of_run(run);
    ASSERT_EQ(sweeps.size(), 3u);
    for (std::size_t i = 0; i < 3; ++i) {
        EXPECT_EQ(sweeps[i].status, tiltbench::db::SweepStatus::completed);
        const auto est = store_->estimates(sweeps[i].id);
        EXPECT_EQ(est.size(), 5u);
        for (const auto& e : est)
            if (e.estimator == "sine_fit") {
                ASSERT_TRUE(e.ok);
                EXPECT_NEAR(*e.misalignment_deg, kTruth[i], 4 * *e.uncertainty_deg) << sweeps[i].serial;
                EXPECT_NE(e.result_json.find("\"crb_deg\""), std::string::npos);
            }
        const auto h = store_->device_history(sweeps[i].serial);
        ASSERT_TRUE(h[0].verdict);
        EXPECT_TRUE(h[0].verdict->pass);
        EXPECT_EQ(h[0].verdict->limit_deg, 1.0);
    }
    // The effective config is stored with the run.
    EXPECT_EQ(sweeps[0].config_hash, db::text_hash(station_.effective.dump()));
}

TEST_F(EngineTest, PauseCompletesThePointAndResumeContinuesWithEveryPointOnce) {
    std::atomic<bool> paused{false};
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 10 && !paused.exchange(true)) engine_->pause();
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    auto p = engine_->progress();
    ASSERT_EQ(p.state, State::paused);
    EXPECT_EQ(p.point, 10);
    EXPECT_EQ(store_->points(p.sweep_ids[0]).size(), 10u);
    EXPECT_THROW(engine_->start(request()), EngineError);  // busy while paused
    engine_->resume();
    ASSERT_TRUE(engine_->wait_idle(60.0));
    EXPECT_EQ(engine_->progress().state, State::completed);
    expect_points_once(run, station_.profile("quick")->angles_deg.size());
}

TEST_F(EngineTest, AbortStopsTheFixtureAndKeepsEveryPoint) {
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 5 && p.state == State::sampling) engine_->abort("operator pressed a");
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    const auto p = engine_->progress();
    EXPECT_EQ(p.state, State::aborted);
    EXPECT_EQ(p.reason, "operator pressed a");
    EXPECT_GE(flaky_->stops.load(), 1);
    for (const auto& s : store_->sweeps_of_run(run)) {
        EXPECT_EQ(s.status, tiltbench::db::SweepStatus::aborted);
        EXPECT_EQ(s.reason, "operator pressed a");
        EXPECT_EQ(store_->points(s.id).size(), 5u);
    }
}

// An abort of a paused run ends it as it stands: nothing is opened first.
// (It ran the resume's preflight before: with the fixture gone the abort
// paused the run again instead, "connection refused", and it could never be
// aborted while the fixture was away.)
TEST_F(EngineTest, AbortOfAPausedRunEndsItWithoutOpeningAnything) {
    std::atomic<bool> paused{false};
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 6 && !paused.exchange(true)) engine_->pause();
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::paused);
    flaky_->unreachable = true;  // the fixture unplugged while paused
    engine_->abort("aborted while paused");
    const auto end = engine_->wait_run_end(run, 60.0);
    ASSERT_TRUE(end);
    EXPECT_EQ(*end, State::aborted) << engine_->progress().reason;
    EXPECT_EQ(engine_->progress().reason, "aborted while paused");
    for (const auto& s : store_->sweeps_of_run(run)) {
        EXPECT_EQ(s.status, tiltbench::db::SweepStatus::aborted);
        EXPECT_EQ(store_->points(s.id).size(), 6u);
    }
}

// A config reload claims the engine while it is idle: no run starts between its check and the restart (the
// run would be interrupted at once); a run in progress refuses the claim; reopen() takes starts again.
TEST_F(EngineTest, AReloadsClaimRefusesStartsUntilReopenedAndARunRefusesTheClaim) {
    EXPECT_EQ(engine_->close_for_reload(), "");
    try {
        engine_->start(request());
        FAIL() << "a start while the reload holds the engine";
    } catch (const EngineError& e) {
        EXPECT_EQ(e.code(), EngineError::Code::busy);
        EXPECT_STREQ(e.what(), "the station is reloading its config: start again in a moment");
    }
    EXPECT_TRUE(store_->runs().empty()) << "nothing stored";
    engine_->reopen();
    std::atomic<bool> paused{false};
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 3 && !paused.exchange(true)) engine_->pause();
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    EXPECT_EQ(engine_->close_for_reload(), "run " + std::to_string(run) + " is paused");
    engine_->abort("done");
    ASSERT_TRUE(engine_->wait_run_end(run, 60.0));
    EXPECT_EQ(engine_->close_for_reload(), "");
}

TEST_F(EngineTest, ShutdownInterruptsAndAResumedRunMatchesAnUninterruptedOne) {
    // Reference run.
    const auto ref = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::completed);
    // A second run stopped at point 20 as if the service was stopped: the
    // engine thread holds at point 20 until shutdown() is under way.
    std::atomic<bool> reached{false}, release{false};
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 20 && !reached.exchange(true))
            while (!release) std::this_thread::yield();
    });
    auto rq = request();
    rq.devices = {"MA6-002", "MA7-002", "MA8-002"};
    const auto run = engine_->start(rq);
    while (!reached) std::this_thread::yield();
    std::thread stopper([&] { engine_->shutdown(); });
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    release = true;
    stopper.join();
    const auto committed = store_->points(store_->sweeps_of_run(run)[0].id).size();
    EXPECT_GE(committed, 20u);
    EXPECT_EQ(store_->sweeps_of_run(run)[0].status, tiltbench::db::SweepStatus::interrupted);
    // "Restart": a new store connection, bench and engine on the same file.
    make();
    engine_->resume_interrupted(run);
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::completed) << engine_->progress().reason;
    expect_points_once(run, station_.profile("quick")->angles_deg.size());
    const auto a = store_->sweeps_of_run(ref), b = store_->sweeps_of_run(run);
    for (std::size_t i = 0; i < 3; ++i) {
        double ua = 0, ub = 0;
        for (const auto& e : store_->estimates(a[i].id))
            if (e.estimator == "sine_fit") ua = *e.uncertainty_deg;
        for (const auto& e : store_->estimates(b[i].id))
            if (e.estimator == "sine_fit") ub = *e.uncertainty_deg;
        EXPECT_NEAR(sine_e(a[i].id), sine_e(b[i].id), 4 * std::hypot(ua, ub)) << "DUT " << i;
    }
    EXPECT_THROW(engine_->resume_interrupted(run), EngineError);  // not interrupted any more
}

TEST_F(EngineTest, PersistentDriverFaultPausesWithTheReasonAndResumeCompletes) {
    std::atomic<bool> armed{false};
    engine_->on_progress([&](const Progress& p) {
        // Once 4 points are committed, the next point's move fails: its first try and 3 retries.
        if (p.point == 4 && !armed.exchange(true)) flaky_->failures = 4;
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    auto p = engine_->progress();
    ASSERT_EQ(p.state, State::paused);
    EXPECT_NE(p.reason.find("failed 4 times"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("Connection refused"), std::string::npos) << p.reason;
    EXPECT_EQ(store_->points(p.sweep_ids[0]).size(), 4u);
    engine_->on_progress(nullptr);
    engine_->resume();  // the fault has cleared
    ASSERT_TRUE(engine_->wait_idle(60.0));
    EXPECT_EQ(engine_->progress().state, State::completed);
    expect_points_once(run, station_.profile("quick")->angles_deg.size());
}

TEST_F(EngineTest, TransientFaultIsRetriedWithoutPausing) {
    std::atomic<bool> armed{false};
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 2 && !armed.exchange(true)) flaky_->failures = 2;
    });
    engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    EXPECT_EQ(engine_->progress().state, State::completed);
}

TEST_F(EngineTest, BadRequestsAreRefusedWithTheReason) {
    auto code_of = [&](SweepRequest rq) {
        try {
            engine_->start(rq);
        } catch (const EngineError& e) {
            return std::make_pair(e.code(), std::string(e.what()));
        }
        return std::make_pair(EngineError::Code::busy, std::string("(started)"));
    };
    auto rq = request("sideways");
    EXPECT_EQ(code_of(rq).second, "no profile 'sideways'");
    rq = request();
    rq.devices = {"a", "b", "c", "d"};
    EXPECT_EQ(code_of(rq).second, "devices: 4 given in slot order, and this station has 3 DUT slots (A, B, C)");
    rq.devices = {"a", "a"};
    EXPECT_EQ(code_of(rq).second, "device 'a' is listed twice");
    rq.devices = {"", "", ""};  // every slot left empty
    EXPECT_EQ(code_of(rq).second, "devices: give at least one device serial (this station's slots: A, B, C)");
    // Slots by name: every unknown one named, with the station's.
    rq.devices = {"a", "b", "c"};
    rq.slots = {"G", "A", "Z"};
    EXPECT_EQ(code_of(rq).second, "devices: no DUT slot 'G', 'Z' on this station (its slots: A, B, C)");
    rq.devices = {"a", "b"};
    rq.slots = {"B"};
    EXPECT_EQ(code_of(rq).second, "devices: every serial needs its slot");
    rq.slots = {"B", "B"};
    EXPECT_EQ(code_of(rq).second, "devices: slot B is given twice");
    rq.slots.clear();
    rq = request();
    rq.lot = "";
    EXPECT_EQ(code_of(rq).first, EngineError::Code::bad_request);
    rq = request();
    rq.orientation_deg = 45;
    EXPECT_EQ(code_of(rq).second, "orientation must be 0, 90, 180 or 270");
    rq = request();
    rq.devices = {std::string(300, 'x')};
    EXPECT_NE(code_of(rq).second.find("serial is 300 bytes long"), std::string::npos);
    rq = request();
    rq.partner_run = 999;
    EXPECT_EQ(code_of(rq).first, EngineError::Code::not_found);
    EXPECT_THROW(engine_->resume(), EngineError);
    EXPECT_THROW(engine_->pause(), EngineError);
}

TEST_F(EngineTest, ReversalPairGivesTheDeviceAndTheFixtureOffset) {
    const auto first = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    auto rq = request();
    rq.orientation_deg = 180;
    rq.partner_run = first;
    const auto second = engine_->start(rq);
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::completed);
    for (const auto& s : store_->sweeps_of_run(second)) {
        bool found = false;
        for (const auto& e : store_->estimates(s.id))
            if (e.estimator == "reversal") {
                found = true;
                EXPECT_TRUE(e.ok);
                EXPECT_NE(e.result_json.find("device_fixture_offset_deg"), std::string::npos);
                EXPECT_NE(e.result_json.find("\"consistent\":true"), std::string::npos) << e.result_json;
            }
        EXPECT_TRUE(found) << s.serial;
        ASSERT_TRUE(store_->verdict(s.id));
        EXPECT_EQ(store_->verdict(s.id)->estimator, "reversal");
    }
    // One offset for the pair, the weighted mean of its three devices', tested.
    const auto offsets = store_->fixture_offsets(1);
    ASSERT_EQ(offsets.size(), 1u);
    EXPECT_EQ(offsets[0].devices, 3);
    EXPECT_EQ(offsets[0].run_id, std::optional<std::int64_t>(second));
    EXPECT_EQ(offsets[0].partner_run_id, std::optional<std::int64_t>(first));
    EXPECT_TRUE(offsets[0].chi2);
    EXPECT_EQ(offsets[0].consistent, std::optional<bool>(true));
}

TEST(EnginePreflight, ReportsEveryUnreachableDeviceAtOnce) {
    auto j = nlohmann::json::parse(config::default_station_json());
    j["drivers"]["fixture"] = {{"type", "modbus_tcp"}, {"host", "127.0.0.1"}, {"port", 1}, {"unit_id", 2}, {"steps_per_deg", 100},
                               {"move", {{"address", 88}, {"words", {{{"type", "i32"}, {"target", true}}}}}},
                               {"status", {{"table", "holding"}, {"address", 126}, {"type", "u32"}, {"busy_mask", 256}}}};
    j["drivers"]["inclinometer"] = {{"type", "modbus_tcp"}, {"host", "127.0.0.1"}, {"port", 1},
                                    {"angle", {{"table", "holding"}, {"address", 61}, {"type", "i16"}, {"unit", "deg"}}}};
    auto loaded = config::load_station(j.dump(), "t.json");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    char tmpl[] = "/tmp/tiltbench-pre-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    {
        drv::SteadyClock clock;
        OwnEngine own(*loaded.station, clock, std::string(tmpl) + "/t.db");
        const auto problems = own.engine->preflight();
        ASSERT_EQ(problems.size(), 2u);  // fixture and inclinometer; the sim accelerometer is fine
        EXPECT_NE(problems[0].find("fixture (modbus_tcp 127.0.0.1:1 unit 2): connect to 127.0.0.1:1: Connection refused"),
                  std::string::npos)
            << problems[0];
        EXPECT_NE(problems[1].find("inclinometer (modbus_tcp"), std::string::npos) << problems[1];
    }
    fs::remove_all(tmpl);
}

// The whole engine path (sim fixture with ringing, settling, the 0.1°-resolution
// inclinometer, N-sample averaging, the store, the analysis) over many seeds:
// sine_fit must be unbiased with honest 1σ uncertainties, and harmonic_fit's
// 2nd-harmonic test (the sim has none) must not fire more than its level says.
// 40 runs here guard against gross errors; for the statistics run it longer:
// TILTBENCH_MC_RUNS=1000 (and TILTBENCH_MC_SAMPLES=N for N samples per point,
// TILTBENCH_MC_CONFIG=FILE for another station config with the same DUTs).
// Measured that way: 16 samples per point with the fits weighted by the
// points' own deviations gave sd(z) = 1.083 and 1.9 % alarms at p < 0.01; with
// weights only when the deviations differ (Bartlett), sd(z) = 0.994, 1.07 %.
TEST(EngineMonteCarlo, SineFitIsUnbiasedWithHonestUncertaintyOverSeeds) {
    const int runs = std::getenv("TILTBENCH_MC_RUNS") ? std::atoi(std::getenv("TILTBENCH_MC_RUNS")) : 40;
    char tmpl[] = "/tmp/tiltbench-mc-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    const fs::path dir = tmpl;
    std::vector<double> z;
    int harmonic_alarms = 0, harmonic_tests = 0;
    for (int k = 0; k < runs; ++k) {
        auto j = nlohmann::json::parse(std::getenv("TILTBENCH_MC_CONFIG") ? read_file(std::getenv("TILTBENCH_MC_CONFIG"))
                                                                          : std::string(config::default_station_json()));
        j["drivers"]["inclinometer"]["seed"] = 1000 + k;
        j["drivers"]["accelerometer"]["seed"] = 5000 + k;
        if (const char* n = std::getenv("TILTBENCH_MC_SAMPLES")) j["profiles"][0]["samples_per_point"] = std::atoi(n);
        auto loaded = config::load_station(j.dump(), "(mc)");
        ASSERT_TRUE(loaded.station) << loaded.errors.front();
        drv::VirtualClock clock;
        OwnEngine own(*loaded.station, clock, (dir / ("mc" + std::to_string(k) + ".db")).string(),
                      db::OpenOptions{.durable = false});
        auto& engine = *own.engine;
        auto& store = own.store;
        ASSERT_TRUE(engine.preflight().empty());
        const auto run = engine.start({{"MA6", "MA7", "MA8"}, "MC", "MA-100", j["profiles"][0]["name"], "mc", 0, std::nullopt, true, ""});
        ASSERT_TRUE(engine.wait_idle(120.0));
        ASSERT_EQ(engine.progress().state, State::completed) << engine.progress().reason;
        const auto sweeps = store.sweeps_of_run(run);
        for (std::size_t i = 0; i < sweeps.size(); ++i)
            for (const auto& e : store.estimates(sweeps[i].id)) {
                if (e.estimator == "sine_fit") z.push_back((*e.misalignment_deg - kTruth[i]) / *e.uncertainty_deg);
                if (e.estimator == "harmonic_fit") {
                    const auto r = nlohmann::json::parse(e.result_json);
                    if (r.contains("second_harmonic_p")) {
                        ++harmonic_tests;
                        if (r["second_harmonic_p"].get<double>() < 0.01) ++harmonic_alarms;
                    }
                }
            }
    }
    fs::remove_all(dir);
    const double n = static_cast<double>(z.size());
    double mean = 0, sq = 0;
    int inside = 0;
    for (double v : z) {
        mean += v / n;
        inside += std::fabs(v) <= 1.0;
    }
    for (double v : z) sq += (v - mean) * (v - mean) / (n - 1);
    std::printf("engine path, %d runs x 3 DUTs: mean z %+.3f, sd z %.3f, 1-sigma coverage %.1f %%, "
                "2nd-harmonic alarms at p<0.01: %d of %d\n",
                runs, mean, std::sqrt(sq), 100.0 * inside / n, harmonic_alarms, harmonic_tests);
    ASSERT_EQ(z.size(), static_cast<std::size_t>(3 * runs));
    // Bounds wide enough for the sample size (mean z: 4/sqrt(n)), narrow enough to catch a
    // 1σ bias or uncertainties off by 30 %.
    EXPECT_LT(std::fabs(mean), 4.0 / std::sqrt(n));
    EXPECT_GT(std::sqrt(sq), 0.7);
    EXPECT_LT(std::sqrt(sq), 1.3);
    EXPECT_LE(harmonic_alarms, 2 + harmonic_tests / 20);
}

// Eight DUTs (the most a station takes) on one fixture sweep together, each
// with its own misalignment; a ninth slot is refused by the config.
TEST(EngineEightDuts, SweepTogetherWithResultsPerDevice) {
    auto j = nlohmann::json::parse(config::default_station_json());
    auto& duts = j["drivers"]["accelerometer"]["duts"];
    duts = nlohmann::json::array();
    j["duts"] = nlohmann::json::array();
    std::vector<std::string> serials;
    for (int i = 0; i < 8; ++i) {
        duts.push_back({{"name", "D" + std::to_string(i)}, {"offset_v", 2.0 + 0.05 * i}, {"sensitivity_v_per_g", 0.1},
                        {"misalignment_deg", -1.4 + 0.4 * i}, {"noise_v", 0.002}});
        j["duts"].push_back({{"slot", std::string(1, static_cast<char>('A' + i))}, {"channel", i}});
        serials.push_back("S8-" + std::to_string(i));
    }
    auto loaded = config::load_station(j.dump(), "(eight)");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    char tmpl[] = "/tmp/tiltbench-eight-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    drv::VirtualClock clock;
    {
        OwnEngine own(*loaded.station, clock, std::string(tmpl) + "/t.db");
        auto& engine = *own.engine;
        auto& store = own.store;
        ASSERT_TRUE(engine.preflight().empty());
        const auto run = engine.start({serials, "L8", "MA-100", "quick", "alice", 0, std::nullopt, true, ""});
        ASSERT_TRUE(engine.wait_idle(120.0));
        ASSERT_EQ(engine.progress().state, State::completed) << engine.progress().reason;
        const auto sweeps = store.sweeps_of_run(run);
        ASSERT_EQ(sweeps.size(), 8u);
        int passes = 0;
        for (std::size_t i = 0; i < 8; ++i) {
            EXPECT_EQ(sweeps[i].serial, serials[i]);
            EXPECT_EQ(store.points(sweeps[i].id).size(), loaded.station->profile("quick")->angles_deg.size());
            std::optional<double> e_deg;
            for (const auto& e : store.estimates(sweeps[i].id))
                if (e.estimator == "sine_fit") {
                    e_deg = e.misalignment_deg;
                    EXPECT_NEAR(*e.misalignment_deg, -1.4 + 0.4 * static_cast<double>(i), 4 * *e.uncertainty_deg) << i;
                }
            ASSERT_TRUE(e_deg) << i;
            // The verdict per device: its own sine_fit |E| against the part's 1.0 deg limit.
            const auto h = store.device_history(serials[i]);
            ASSERT_TRUE(h[0].verdict);
            EXPECT_EQ(h[0].verdict->pass, std::fabs(*e_deg) <= 1.0) << i << ": E = " << *e_deg;
            passes += h[0].verdict->pass;
        }
        // |E| = 0.2 and 0.6 (four devices) are far inside the limit, 1.4 (two) far outside.
        EXPECT_GE(passes, 4);
        EXPECT_LE(passes, 6);
    }
    j["duts"].push_back({{"slot", "I"}, {"channel", 0}});
    const auto nine = config::load_station(j.dump(), "(nine)");
    EXPECT_FALSE(nine.station);
    ASSERT_FALSE(nine.errors.empty());
    EXPECT_NE(nine.errors.front().find("duts: must list 1 to 8 DUT slots, not 9"), std::string::npos) << nine.errors.front();
    fs::remove_all(tmpl);
}

// sweep_timeout_s: a run that takes longer than its profile allows pauses
// between points with the reason; each resume gives it the time again; every
// point is kept once and the run completes.
TEST_F(EngineTest, ASweepOverItsTimeoutPausesWithTheReasonAndResumeGoesOn) {
    const auto first = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::completed);
    const double took_s = engine_->progress().now_s - engine_->progress().started_s;  // virtual seconds
    ASSERT_GT(took_s, 10.0);
    (void)first;
    for (auto& p : station_.profiles)
        if (p.name == "quick") p.sweep_timeout_s = took_s * 0.4;  // about 2.5 timeouts' worth of sweep
    const auto run = engine_->start(request());
    int pauses = 0;
    for (int i = 0; i < 10; ++i) {
        ASSERT_TRUE(engine_->wait_idle(60.0));
        const auto p = engine_->progress();
        if (p.state == State::completed) break;
        ASSERT_EQ(p.state, State::paused) << p.reason;
        ++pauses;
        EXPECT_NE(p.reason.find("longer than its profile's sweep_timeout_s"), std::string::npos) << p.reason;
        EXPECT_NE(p.reason.find("resume gives it another"), std::string::npos) << p.reason;
        EXPECT_GT(p.point, 0);
        EXPECT_LT(p.point, static_cast<int>(station_.profile("quick")->angles_deg.size()));
        engine_->resume();
    }
    EXPECT_EQ(engine_->progress().state, State::completed);
    EXPECT_EQ(pauses, 2);  // at 40 % and 80 % of the sweep's time
    expect_points_once(run, station_.profile("quick")->angles_deg.size());
}
