// Every failure path of a run ends in a run that can be finished: noiseless
// data, a driver that throws what it should not, the database locked or full
// while sweeping and while analysing, a stop that cut the analysis off. Real
// SQLite files; a second real connection holds the locks.
#include <gtest/gtest.h>
#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>
#include <sqlite3.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <nlohmann/json.hpp>

#include "engine_fixture.hpp"
#include "raw_db.hpp"
#include "small_disk.hpp"
#include "tiltbench/drivers/sim.hpp"

using namespace tiltbench;
using namespace tiltbench::daemon;
using namespace tiltbench::testing_support;

namespace {

// The service's log, as the tests read it: spdlog's default logger into a ring.
struct CapturedLog {
    std::shared_ptr<spdlog::sinks::ringbuffer_sink_mt> ring = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(256);
    std::shared_ptr<spdlog::logger> before = spdlog::default_logger();
    CapturedLog() { spdlog::set_default_logger(std::make_shared<spdlog::logger>("test", ring)); }
    ~CapturedLog() { spdlog::set_default_logger(before); }
    std::string text() const {
        std::string all;
        for (const auto& line : ring->last_formatted()) all += line;
        return all;
    }
};

std::size_t quick_points(const config::Station& s) { return s.profile("quick")->angles_deg.size(); }

std::string estimates_text(db::Store& s, std::int64_t sweep) {
    std::string out;
    for (const auto& e : s.estimates(sweep)) out += e.estimator + "=" + e.result_json + ";";
    return out;
}

}  // namespace

// Regression: the simulated bench with no noise at all aborted tiltbenchd at
// the end of every sweep (an unwritten note of harmonic_fit), and again on resume.
TEST(EngineNoiseless, ASweepWithoutNoiseCompletesWithItsEstimates) {
    auto j = nlohmann::json::parse(config::default_station_json());
    j["drivers"]["fixture"]["ringing_deg"] = 0.0;  // at rest when sampled: V is the model to the last bit
    j["drivers"]["inclinometer"]["noise_deg"] = 0.0;
    j["drivers"]["inclinometer"]["resolution_deg"] = 0.0;
    for (auto& d : j["drivers"]["accelerometer"]["duts"]) d["noise_v"] = 0.0;
    auto loaded = config::load_station(j.dump(), "(noiseless)");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    const TempDir tmp("tiltbench-noiseless");
    drv::VirtualClock clock;
    {
        OwnEngine own(*loaded.station, clock, (tmp / "t.db").string());
        ASSERT_TRUE(own.engine->preflight().empty());
        const auto run = own.engine->start({{"N1", "N2", "N3"}, "LN", "MA-100", "quick", "", 0, std::nullopt, true, ""});
        ASSERT_TRUE(own.engine->wait_idle(60.0));
        ASSERT_EQ(own.engine->progress().state, State::completed) << own.engine->progress().reason;
        for (const auto& s : own.store.sweeps_of_run(run)) {
            EXPECT_EQ(s.status, tiltbench::db::SweepStatus::completed);
            bool harmonic = false;
            for (const auto& e : own.store.estimates(s.id))
                if (e.estimator == "harmonic_fit") {
                    harmonic = true;
                    ASSERT_TRUE(e.ok);
                    EXPECT_NE(e.result_json.find("residuals at rounding level"), std::string::npos) << e.result_json;
                }
            EXPECT_TRUE(harmonic);
        }
    }
}

TEST_F(EngineTest, ADriverThrowingAnythingButDriverErrorIsAFaultNamingTheDevice) {
    for (int kind : {1, 2}) {
        std::atomic<bool> armed{false};
        engine_->on_progress([&](const Progress& p) {
            if (p.point == 3 && !armed.exchange(true)) {
                flaky_->throw_kind = kind;
                flaky_->failures = 4;  // the first try and its 3 retries
            }
        });
        const auto run = engine_->start(request());
        ASSERT_TRUE(engine_->wait_idle(60.0));
        const auto p = engine_->progress();
        ASSERT_EQ(p.state, State::paused) << p.reason;
        EXPECT_NE(p.reason.find(flaky_->name() + ": unexpected error"), std::string::npos) << p.reason;
        if (kind == 1) {
            EXPECT_NE(p.reason.find("_M_range_check"), std::string::npos) << p.reason;
        }
        EXPECT_EQ(store_->points(p.sweep_ids[0]).size(), 3u);
        engine_->on_progress(nullptr);
        engine_->resume();
        ASSERT_TRUE(engine_->wait_idle(60.0));
        ASSERT_EQ(engine_->progress().state, State::completed) << engine_->progress().reason;
        expect_points_once(run, quick_points(station_));
    }
    // GET /metrics counts them: each failed attempt by its device and kind, each point once, each run's end.
    const auto m = engine_->metrics();
    EXPECT_EQ(m.faults.at({flaky_->name(), "unexpected"}), 8u);  // 4 attempts in each of the 2 runs
    EXPECT_EQ(m.faults.size(), 1u);
    EXPECT_EQ(m.points_taken, 2 * quick_points(station_));
    EXPECT_EQ(m.runs_ended.at("completed"), 2u);
    EXPECT_EQ(m.runs_ended.count("failed"), 0u);
    EXPECT_GE(m.settle_count, m.points_taken);
    EXPECT_LE(m.settle_buckets[std::size(EngineMetrics::kSettleBucketsS) - 1], m.settle_count);  // cumulative: the last bucket holds most
}

// Regression: another process holding the database for longer than the busy
// timeout failed the run for good (one sweep left running, resume refused).
TEST_F(EngineTest, ALockedDatabasePausesTheRunAndResumeCompletesItWithoutARestart) {
    engine_.reset();
    drv::VirtualClock clock;
    db::OpenOptions o;
    o.busy_timeout_ms = 20;
    OwnEngine own(station_, clock, (dir_ / "locked.db").string(), o);
    ASSERT_TRUE(own.engine->preflight().empty());
    CapturedLog log;
    RawDb other((dir_ / "locked.db").string());
    std::atomic<int> locked{-1};
    own.engine->on_progress([&](const Progress& p) {
        if (p.point == 3 && p.state == State::sampling && locked < 0) locked = other.exec("BEGIN EXCLUSIVE");
    });
    const auto run = own.engine->start(request());
    ASSERT_TRUE(own.engine->wait_idle(60.0));
    auto p = own.engine->progress();
    ASSERT_EQ(locked, SQLITE_OK);
    ASSERT_EQ(p.state, State::paused) << p.reason;
    EXPECT_NE(p.reason.find("point 3"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("database is locked"), std::string::npos) << p.reason;
    // Regression: neither a locked nor a full database reached the log.
    EXPECT_NE(log.text().find("database is locked (retry 1 of 3"), std::string::npos) << log.text();
    EXPECT_NE(log.text().find("run " + std::to_string(run) + " paused: point 3"), std::string::npos) << log.text();
    EXPECT_EQ(own.engine->metrics().faults.at({"database", "storage"}), 4u);  // the first try and its 3 retries
    own.engine->on_progress(nullptr);
    ASSERT_EQ(other.exec("ROLLBACK"), SQLITE_OK);
    for (const auto& s : own.store.sweeps_of_run(run)) EXPECT_EQ(s.status, tiltbench::db::SweepStatus::running);  // not failed
    own.engine->resume();
    ASSERT_TRUE(own.engine->wait_idle(60.0));
    ASSERT_EQ(own.engine->progress().state, State::completed) << own.engine->progress().reason;
    for (const auto& s : own.store.sweeps_of_run(run)) {
        EXPECT_EQ(s.status, tiltbench::db::SweepStatus::completed);
        EXPECT_EQ(s.points, static_cast<int>(quick_points(station_)));
    }
}

TEST_F(EngineTest, ALockedDatabaseRefusesANewRunAsUnavailable) {
    engine_.reset();
    drv::VirtualClock clock;
    db::OpenOptions o;
    o.busy_timeout_ms = 20;
    OwnEngine own(station_, clock, (dir_ / "locked.db").string(), o);
    RawDb other((dir_ / "locked.db").string());
    ASSERT_EQ(other.exec("BEGIN EXCLUSIVE"), SQLITE_OK);
    try {
        own.engine->start(request());
        FAIL() << "started on a locked database";
    } catch (const EngineError& e) {
        EXPECT_EQ(e.code(), EngineError::Code::unavailable);
        EXPECT_NE(std::string(e.what()).find("database is locked"), std::string::npos) << e.what();
    }
    EXPECT_EQ(own.engine->progress().state, State::idle);
}

// Regression: a full disk left the sweeps running while resume answered
// "the run is not paused"; only a restart made the run resumable.
TEST_F(EngineTest, AFullDiskPausesTheRunAndResumeCompletesItOnceThereIsRoom) {
    CapturedLog log;
    // The file may grow no further from point 5 on (what free room its pages have fills first).
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 5 && p.state == State::sampling) store_->set_max_page_count(1);
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    const auto p = engine_->progress();
    ASSERT_EQ(p.state, State::paused) << p.reason;
    EXPECT_NE(p.reason.find("database or disk is full"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("point " + std::to_string(p.point)), std::string::npos) << p.reason;
    EXPECT_GE(p.point, 5);
    EXPECT_NE(log.text().find("database or disk is full"), std::string::npos) << log.text();
    EXPECT_LT(p.point, static_cast<int>(quick_points(station_)));
    for (const auto& s : store_->sweeps_of_run(run)) {
        EXPECT_EQ(s.points, p.point);  // every point before the refused one, each once
        EXPECT_EQ(s.status, tiltbench::db::SweepStatus::running);
    }
    engine_->on_progress(nullptr);
    store_->set_max_page_count(1 << 30);
    engine_->resume();
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::completed) << engine_->progress().reason;
    expect_points_once(run, quick_points(station_));
}

TEST_F(EngineTest, AFullDiskWhileAnalysingPausesAndResumeStoresTheEstimates) {
    engine_->on_progress([&](const Progress& p) {
        if (p.state == State::analysing) store_->set_max_page_count(1);
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    const auto p = engine_->progress();
    ASSERT_EQ(p.state, State::paused) << p.reason;
    EXPECT_NE(p.reason.find("the analysis of run"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("full"), std::string::npos) << p.reason;
    int waiting = 0;
    for (const auto& s : store_->sweeps_of_run(run)) {
        if (s.status == tiltbench::db::SweepStatus::completed) continue;  // its estimates fitted in the pages' free room
        ++waiting;
        EXPECT_EQ(s.status, tiltbench::db::SweepStatus::running);
        EXPECT_FALSE(s.analysed);  // nothing half-stored
    }
    EXPECT_GE(waiting, 1);
    engine_->on_progress(nullptr);
    store_->set_max_page_count(1 << 30);
    engine_->resume();
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::completed) << engine_->progress().reason;
    for (const auto& s : store_->sweeps_of_run(run)) {
        EXPECT_EQ(s.status, tiltbench::db::SweepStatus::completed);
        EXPECT_EQ(store_->estimates(s.id).size(), 5u);
    }
}

// Regression: kill -9 while analysing left "completed, interrupted,
// interrupted" (those without estimates) and resume answered 400. The same
// state, made by hand: the run is found at start-up, and resume (or analyse)
// finishes it without touching the sweep already completed, with no device
// needed for it.
TEST_F(EngineTest, ARunCutOffWhileAnalysingIsFinishedAndItsCompletedSweepKept) {
    for (const bool by_resume : {false, true}) {
        make();
        const auto run = engine_->start(request());
        ASSERT_TRUE(engine_->wait_idle(60.0));
        ASSERT_EQ(engine_->progress().state, State::completed);
        const auto sweeps = store_->sweeps_of_run(run);
        const std::string first = estimates_text(*store_, sweeps[0].id);
        engine_.reset();
        {
            RawDb raw((dir_ / "t.db").string());
            // The store refuses to delete estimates (append-only); only a crash
            // before their commit leaves a sweep without them.
            ASSERT_NE(raw.exec("DELETE FROM estimates WHERE sweep_id = " + std::to_string(sweeps[1].id)), SQLITE_OK);
            EXPECT_NE(raw.error().find("estimates are append-only"), std::string::npos) << raw.error();
            raw.bypass_triggers();
            for (std::size_t i = 1; i < 3; ++i) {
                const auto id = std::to_string(sweeps[i].id);
                ASSERT_EQ(raw.exec("DELETE FROM estimates WHERE sweep_id = " + id + "; DELETE FROM verdicts WHERE sweep_id = " +
                                   id + "; UPDATE sweeps SET status = 'running', finished_utc = NULL WHERE id = " + id),
                          SQLITE_OK);
            }
        }
        make();  // the restart: the two become interrupted
        const auto states = store_->sweeps_of_run(run);
        EXPECT_EQ(states[0].status, tiltbench::db::SweepStatus::completed);
        EXPECT_EQ(states[1].status, tiltbench::db::SweepStatus::interrupted);
        EXPECT_EQ(stored_run_state(states), "interrupted");
        EXPECT_EQ(engine_->runs_awaiting_analysis(), std::vector<std::int64_t>{run});
        // Only the analysis is left: it needs no device (the fixture is unplugged now).
        flaky_->close();
        flaky_->unreachable = true;
        if (by_resume) engine_->resume_interrupted(run);
        else engine_->analyse_run(run);
        ASSERT_TRUE(engine_->wait_idle(60.0));
        ASSERT_EQ(engine_->progress().state, State::completed) << engine_->progress().reason;
        const auto after = store_->sweeps_of_run(run);
        for (const auto& s : after) {
            EXPECT_EQ(s.status, tiltbench::db::SweepStatus::completed);
            EXPECT_EQ(store_->estimates(s.id).size(), 5u);
            EXPECT_TRUE(store_->device_history(s.serial)[0].verdict);
        }
        EXPECT_EQ(estimates_text(*store_, after[0].id), first);  // untouched
        EXPECT_EQ(stored_run_state(after), "completed");
        EXPECT_TRUE(engine_->runs_awaiting_analysis().empty());
        EXPECT_EQ(flaky_->stops.load(), 0);
    }
}

TEST_F(EngineTest, AnalyseRefusesARunWithPointsMissingOrNothingToDo) {
    std::atomic<bool> stopped{false};
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 7 && !stopped.exchange(true)) engine_->pause();
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::paused);
    engine_->on_progress(nullptr);
    make();  // a restart while paused: interrupted at point 7
    EXPECT_TRUE(engine_->runs_awaiting_analysis().empty());
    try {
        engine_->analyse_run(run);
        FAIL() << "analysed a run with points missing";
    } catch (const EngineError& e) {
        EXPECT_NE(std::string(e.what()).find("has 7 of its " + std::to_string(quick_points(station_)) + " points: resume it"),
                  std::string::npos)
            << e.what();
    }
    engine_->resume_interrupted(run);
    ASSERT_TRUE(engine_->wait_idle(60.0));
    ASSERT_EQ(engine_->progress().state, State::completed);
    try {
        engine_->analyse_run(run);
        FAIL() << "analysed a completed run again";
    } catch (const EngineError& e) {
        EXPECT_NE(std::string(e.what()).find("nothing to analyse"), std::string::npos) << e.what();
    }
}

TEST(StoredRunState, DerivedFromTheSweepsInOnePlace) {
    auto rows = [](std::vector<std::string> statuses) {
        std::vector<db::SweepRow> v;
        for (auto& s : statuses) {
            db::SweepRow r;
            r.status = *db::sweep_status(s);
            v.push_back(r);
        }
        return v;
    };
    EXPECT_EQ(stored_run_state(rows({"completed", "completed"})), "completed");
    EXPECT_EQ(stored_run_state(rows({"completed", "interrupted", "interrupted"})), "interrupted");
    EXPECT_EQ(stored_run_state(rows({"running", "running"})), "interrupted");
    EXPECT_EQ(stored_run_state(rows({"completed", "failed"})), "failed");
    EXPECT_EQ(stored_run_state(rows({"aborted", "aborted"})), "aborted");
    EXPECT_EQ(stored_run_state(rows({"failed", "interrupted"})), "interrupted");
}

// Issue 29: a stuck stage waited out point_timeout_s (60 s) four times before
// the run paused, about 5 minutes. Now each move has its own motion timeout,
// 1.5·distance/speed + 5 s at the fixture's speed (the sim's slew here, 30
// deg/s): the stage jammed at -62 deg pauses the run after two of them,
// well within a minute, with "stalled" in the reason and the fault counted
// as the fixture's. Cleared, resume completes the run.
TEST(EngineMotion, AJammedStagePausesWithinAMinuteByItsMotionTimeoutAndResumeCompletesTheRun) {
    auto j = nlohmann::json::parse(config::default_station_json());
    j["drivers"]["fixture"]["start_deg"] = -180;
    j["drivers"]["fixture"]["jam_at_deg"] = -62;  // on the way from -65 to -60
    auto loaded = config::load_station(j.dump(), "(jammed)");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    ASSERT_GE(loaded.station->profile("quick")->point_timeout_s, 60.0);
    const TempDir tmp("tiltbench-jam");
    drv::VirtualClock clock;
    OwnEngine own(*loaded.station, clock, (tmp / "t.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    std::atomic<double> first_move_s{-1};
    own.engine->on_progress([&](const Progress& p) {
        if (p.state == State::moving && p.target_deg == -60.0 && first_move_s.load() < 0) first_move_s = clock.now_s();
    });
    const auto run = own.engine->start({{"J1", "J2", "J3"}, "LJ", "MA-100", "quick", "", 0, std::nullopt, true, ""});
    ASSERT_TRUE(own.engine->wait_idle(60.0));
    const auto p = own.engine->progress();
    ASSERT_EQ(p.state, State::paused) << p.reason;
    ASSERT_GE(first_move_s.load(), 0.0);
    const double waited_s = clock.now_s() - first_move_s.load();
    EXPECT_LT(waited_s, 60.0) << p.reason;
    // The motion timeouts of the 5 deg move (1.5 x 5/30 + 5 s) and of the 2 deg left from where it
    // stopped (1.5 x 2/30 + 5 s), the backoff between them.
    EXPECT_NEAR(waited_s, (1.5 * 5.0 / 30.0 + 5.0) + 0.5 + (1.5 * 2.0 / 30.0 + 5.0), 0.5) << p.reason;
    EXPECT_NE(p.reason.find("point 56 at -60.00 deg failed 2 times"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("stalled: not in position at -60.00 deg within its motion timeout of 5.1 s (2.0 deg at "
                            "30.0 deg/s, the fixture's speed"),
              std::string::npos)
        << p.reason;
    std::uint64_t stalls = 0;
    for (const auto& [source, n] : own.engine->metrics().faults) {
        EXPECT_EQ(source.first.rfind("fixture", 0), 0u) << source.first;
        EXPECT_EQ(source.second, "stalled");
        stalls += n;
    }
    EXPECT_EQ(stalls, 2u);
    for (const auto& s : own.store.sweeps_of_run(run)) EXPECT_EQ(own.store.points(s.id).size(), 56u) << "every point before -60";
    own.engine->on_progress(nullptr);
    auto m = drv::sim_world(*own.bench.ctx)->motion();
    m.jam_at_deg.reset();  // the operator freed the stage
    drv::sim_world(*own.bench.ctx)->set_motion(m);
    own.engine->resume();
    ASSERT_TRUE(own.engine->wait_idle(60.0));
    ASSERT_EQ(own.engine->progress().state, State::completed) << own.engine->progress().reason;
}

// A profile that states a speed the stage cannot make (ten times its slew)
// is believed: the move's motion timeout is then too short and says where
// its speed came from.
TEST(EngineMotion, AProfilesMoveSpeedIsTheOneTimedAndSaysSo) {
    auto j = nlohmann::json::parse(config::default_station_json());
    j["drivers"]["fixture"]["slew_deg_per_s"] = 1.0;
    for (auto& pr : j["profiles"])
        if (pr["name"] == "quick") pr["move_speed_deg_per_s"] = 10.0;
    auto loaded = config::load_station(j.dump(), "(slow)");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    const TempDir tmp("tiltbench-speed");
    drv::VirtualClock clock;
    OwnEngine own(*loaded.station, clock, (tmp / "t.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    own.engine->start({{"S1"}, "LS", "MA-100", "quick", "", 0, std::nullopt, true, ""});
    ASSERT_TRUE(own.engine->wait_idle(60.0));
    const auto p = own.engine->progress();
    ASSERT_EQ(p.state, State::paused) << p.reason;
    // From 0 to -180 deg: 1.5 x 180/10 + 5 = 32 s, where the stage needs 180 s; it has come 32.5 deg
    // (32 s and the 0.5 s backoff at 1 deg/s) when it is tried again: 1.5 x 147.5/10 + 5 = 27.1 s.
    EXPECT_NE(p.reason.find("point 0 at -180.00 deg failed 2 times"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("within its motion timeout of 27.1 s (147.5 deg at 10.0 deg/s, the profile's "
                            "move_speed_deg_per_s"),
              std::string::npos)
        << p.reason;
}

// Issue 29: on a full disk an abort answered but was not written, so after a
// restart the run showed as interrupted. Now the abort is kept: the run is
// `aborting` with "storage full" and the disk's free bytes, nothing else
// starts or pauses it meanwhile, and once there is room the engine writes it
// by itself, with the time it was asked. A real full disk (tmpfs).
TEST(EngineFullDisk, AnAbortTheDiskRefusesIsKeptAsAbortingAndWrittenOnceThereIsRoom) {
    SmallDisk disk(8 << 20);
    if (!disk) GTEST_SKIP() << disk.why_not();
    auto loaded = config::load_station(config::default_station_json(), "(embedded)");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    drv::VirtualClock clock;
    OwnEngine own(*loaded.station, clock, (disk / "t.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    std::atomic<bool> filled{false};
    std::string asked_utc;
    own.engine->on_progress([&](const Progress& p) {
        if (p.point == 5 && p.state == State::sampling && !filled.exchange(true)) {
            disk.fill();
            asked_utc = db::utc_now();
            own.engine->abort();
        }
    });
    const auto run = own.engine->start({{"F1", "F2", "F3"}, "LF", "MA-100", "quick", "", 0, std::nullopt, true, ""});
    Progress p;
    for (int i = 0; i < 500 && (p = own.engine->progress()).state != State::aborting; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_EQ(p.state, State::aborting) << p.reason;
    EXPECT_EQ(p.reason.rfind("storage full: the abort is kept and written once the database takes it", 0), 0u) << p.reason;
    EXPECT_NE(p.reason.find("disk full: "), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find(" bytes free on " + disk.path().string()), std::string::npos) << p.reason;
    EXPECT_FALSE(own.engine->wait_run_end(run, 1.5));  // tried again every half second, still refused
    EXPECT_EQ(own.engine->progress().state, State::aborting);
    try {
        own.engine->start({{"G1"}, "LG", "MA-100", "quick", "", 0, std::nullopt, true, ""});
        FAIL() << "started a run while one is aborting";
    } catch (const EngineError& e) {
        EXPECT_EQ(e.code(), EngineError::Code::busy);
        EXPECT_NE(std::string(e.what()).find("is aborting"), std::string::npos) << e.what();
    }
    EXPECT_THROW(own.engine->pause(), EngineError);
    EXPECT_NO_THROW(own.engine->abort());  // asked again: the same abort, still kept
    for (const auto& s : own.store.sweeps_of_run(run)) EXPECT_EQ(s.status, db::SweepStatus::running);
    const std::string freed_utc = db::utc_now();  // 1.5 s and more after the abort was asked
    disk.free_up();
    ASSERT_EQ(own.engine->wait_run_end(run, 10.0), State::aborted) << own.engine->progress().reason;
    for (const auto& s : own.store.sweeps_of_run(run)) {
        EXPECT_EQ(s.status, db::SweepStatus::aborted);
        EXPECT_EQ(s.reason, "aborted by the operator");
        EXPECT_GE(s.finished_utc, asked_utc);
        EXPECT_LT(s.finished_utc, freed_utc) << "written with the time it was asked, not when there was room";
        EXPECT_GE(s.points, 5);
    }
    EXPECT_EQ(own.engine->metrics().runs_ended.at("aborted"), 1u);
    own.engine->on_progress(nullptr);
}
