// Test helper: the sweep engine on the simulated bench in virtual time with a
// real SQLite file (EngineTest), a fixture that fails on demand, and an
// engine on a station of its own (OwnEngine).
#pragma once

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <stdexcept>

#include "temp_dir.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/drivers/error.hpp"

namespace tiltbench::testing_support {

using namespace tiltbench::daemon;
namespace fs = std::filesystem;

// A fixture that fails its next `failures` moves, then works.
// `throw_kind` 1 or 2 makes it throw, instead of a DriverError, what a buggy
// driver might: a std::logic_error, or an int.
class FlakyFixture final : public drv::Fixture {
public:
    explicit FlakyFixture(std::unique_ptr<drv::Fixture> inner) : inner_(std::move(inner)) { set_name(inner_->name()); }
    void open(const drv::Io& io) override {
        if (unreachable) throw drv::DriverError(drv::ErrorKind::disconnected, name(), "connect to 127.0.0.1:1502: Connection refused");
        inner_->open(io);
    }
    void close() override { inner_->close(); }
    bool is_open() const override { return inner_->is_open(); }
    drv::DeviceInfo describe() const override { return inner_->describe(); }
    void move_to(double a, const drv::Io& io) override {
        if (failures > 0) {
            --failures;
            if (throw_kind == 1) throw std::logic_error("vector::_M_range_check: __n (which is 9) >= this->size()");
            if (throw_kind == 2) throw 42;
            throw drv::DriverError(drv::ErrorKind::disconnected, name(), "connect to 127.0.0.1:1502: Connection refused");
        }
        inner_->move_to(a, io);
    }
    void wait_in_position(const drv::Io& io) override { inner_->wait_in_position(io); }
    void stop(const drv::Io& io) override {
        ++stops;
        inner_->stop(io);
    }
    drv::FixtureStatus status(const drv::Io& io) override { return inner_->status(io); }
    std::optional<double> speed_deg_per_s() const override { return inner_->speed_deg_per_s(); }
    std::atomic<int> failures{0};
    std::atomic<int> throw_kind{0};
    std::atomic<int> stops{0};
    std::atomic<bool> unreachable{false};  // open() fails

private:
    std::unique_ptr<drv::Fixture> inner_;
};

class EngineTest : public ::testing::Test {
protected:
    void SetUp() override {
        auto loaded = config::load_station(config::default_station_json(), "(embedded)");
        ASSERT_TRUE(loaded.station) << loaded.errors.front();
        station_ = std::move(*loaded.station);
        make();
    }
    void TearDown() override { engine_.reset(); }  // before the folder goes
    void make() {
        engine_.reset();
        store_ = std::make_unique<db::Store>(db::Store::open((dir_ / "t.db").string()));
        std::vector<std::string> errors;
        bench_ = Bench::build(station_, clock_, errors);
        ASSERT_TRUE(errors.empty()) << errors.front();
        auto flaky = std::make_unique<FlakyFixture>(std::move(bench_.fixture));
        flaky_ = flaky.get();
        bench_.fixture = std::move(flaky);
        engine_ = std::make_unique<Engine>(station_, bench_, *store_, clock_, "test");
        ASSERT_TRUE(engine_->preflight().empty());
    }
    SweepRequest request(const std::string& profile = "quick") {
        return {{"MA6-001", "MA7-001", "MA8-001"}, "L2015-06", "MA-100", profile, "alice", 0, std::nullopt, true, ""};
    }
    void expect_points_once(std::int64_t run, std::size_t n) {
        for (const auto& s : store_->sweeps_of_run(run)) {
            const auto pts = store_->points(s.id);
            ASSERT_EQ(pts.size(), n) << "sweep " << s.id;
            for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(pts[i].seq, static_cast<int>(i));
        }
    }
    double sine_e(std::int64_t sweep) {
        for (const auto& e : store_->estimates(sweep))
            if (e.estimator == "sine_fit") return *e.misalignment_deg;
        return NAN;
    }
    TempDir tmp_{"tiltbench-engine"};
    fs::path dir_ = tmp_.path();
    config::Station station_;
    drv::VirtualClock clock_;
    std::unique_ptr<db::Store> store_;
    Bench bench_;
    FlakyFixture* flaky_ = nullptr;
    std::unique_ptr<Engine> engine_;
};

inline const double kTruth[] = {0.42, 0.74, 0.46};

// An engine of its own on `station`: the store file, the bench on `clock`
// (building it must succeed), preflight not yet run.
struct OwnEngine {
    db::Store store;
    Bench bench;
    std::unique_ptr<Engine> engine;
    OwnEngine(const config::Station& station, drv::Clock& clock, const std::string& db_path, db::OpenOptions o = {})
        : store(db::Store::open(db_path, o)) {
        std::vector<std::string> errors;
        bench = Bench::build(station, clock, errors);
        if (!errors.empty()) throw std::runtime_error(errors.front());
        engine = std::make_unique<Engine>(station, bench, store, clock, "test");
    }
};


}  // namespace tiltbench::testing_support
