// The simulated bench and the driver registry, in virtual time.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "errors.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/registry.hpp"
#include "tiltbench/drivers/sim.hpp"
#include "tiltbench/estimators/sine_fit.hpp"

using namespace tiltbench;
using namespace tiltbench::drv;
using nlohmann::json;

namespace {

struct SimBench {
    VirtualClock clock;
    BuildContext ctx{clock, "", {}, {}, {}};
    std::vector<std::string> errors;
    std::unique_ptr<Fixture> fixture;
    std::unique_ptr<Inclinometer> incl;
    std::unique_ptr<Accelerometer> accel;

    explicit SimBench(const json& accel_block = default_accel(), const json& incl_block = {{"type", "sim"}}) {
        fixture = build<Fixture>(Role::fixture, {{"type", "sim"}, {"slew_deg_per_s", 10.0}}, "fixture", ctx, errors);
        incl = build<Inclinometer>(Role::inclinometer, incl_block, "inclinometer", ctx, errors);
        accel = build<Accelerometer>(Role::accelerometer, accel_block, "accelerometer", ctx, errors);
        const Io io = Io::within(clock, 1.0);
        if (fixture) fixture->open(io);
        if (incl) incl->open(io);
        if (accel) accel->open(io);
    }
    static json default_accel() {
        return {{"type", "sim"},
                {"duts",
                 {{{"name", "MA6"}, {"offset_v", 2.09}, {"misalignment_deg", 0.42}},
                  {{"name", "MA7"}, {"offset_v", 2.15}, {"misalignment_deg", 0.74}},
                  {{"name", "MA8"}, {"offset_v", 2.25}, {"misalignment_deg", -0.46}, {"nominal_phase_deg", 180.0}}}}};
    }
};

using testing_support::has_error;

}  // namespace

TEST(Registry, UnknownTypeNamesThePathAndTheKnownTypes) {
    VirtualClock clock;
    BuildContext ctx{clock, "", {}, {}, {}};
    std::vector<std::string> errors;
    EXPECT_EQ(build_device(Role::fixture, {{"type", "warp_drive"}}, "drivers.fixture", ctx, errors), nullptr);
    ASSERT_EQ(errors.size(), 1u);
    EXPECT_NE(errors[0].find("drivers.fixture.type: unknown fixture type 'warp_drive' (known: sim"), std::string::npos)
        << errors[0];
    errors.clear();
    EXPECT_EQ(build_device(Role::fixture, json::array(), "drivers.fixture", ctx, errors), nullptr);
    EXPECT_TRUE(has_error(errors, "drivers.fixture: must be an object"));
    errors.clear();
    EXPECT_EQ(build_device(Role::fixture, {{"slew", 1}}, "drivers.fixture", ctx, errors), nullptr);
    EXPECT_TRUE(has_error(errors, "drivers.fixture.type: is required"));
}

TEST(Registry, EveryProblemOfABlockIsReported) {
    VirtualClock clock;
    BuildContext ctx{clock, "", {}, {}, {}};
    std::vector<std::string> errors;
    const json block = {{"type", "sim"},
                        {"slew_deg_per_s", -1},
                        {"ringing_hz", "fast"},
                        {"colour", "blue"},
                        {"max_deg", 500}};
    EXPECT_EQ(build_device(Role::fixture, block, "f", ctx, errors), nullptr);
    EXPECT_TRUE(has_error(errors, "f.slew_deg_per_s: must be between 0.01 and 1000, not -1"));
    EXPECT_TRUE(has_error(errors, "f.ringing_hz: must be a number, not string"));
    EXPECT_TRUE(has_error(errors, "f.colour: unknown key"));
    EXPECT_TRUE(has_error(errors, "f.max_deg: must be between -360 and 360, not 500"));
    errors.clear();
    json nine = SimBench::default_accel();
    for (int i = 0; i < 6; ++i) nine["duts"].push_back({{"name", "x"}});
    EXPECT_EQ(build_device(Role::accelerometer, nine, "a", ctx, errors), nullptr);
    EXPECT_TRUE(has_error(errors, "a.duts: must list 1 to 8 DUTs, not 9"));
}

TEST(SimBench, VirtualTimeSweepRecoversEachDutsMisalignment) {
    SimBench b;
    ASSERT_TRUE(b.errors.empty()) << b.errors.front();
    ASSERT_EQ(b.accel->channel_count(), 3u);
    const double t0 = b.clock.now_s();
    std::vector<est::Channel> ch(3);
    ch[2].nominal_phase_deg = 180.0;
    for (int target = -110; target <= 90; ++target) {
        const Io io = Io::within(b.clock, 60.0);
        b.fixture->move_to(target, io);
        b.fixture->wait_in_position(io);
        double angle = 0;
        const int n_incl = 10, n_accel = 20;
        for (int k = 0; k < n_incl; ++k) angle += b.incl->read(io).angle_deg / n_incl;
        std::vector<double> v(3, 0.0);
        for (int k = 0; k < n_accel; ++k) {
            const auto s = b.accel->read(io);
            for (int c = 0; c < 3; ++c) v[c] += s.volts[c] / n_accel;
        }
        for (int c = 0; c < 3; ++c) {
            ch[c].angle_deg.push_back(angle);
            ch[c].output_v.push_back(v[c]);
        }
    }
    // 200 deg at 10 deg/s, plus settling and sampling: all virtual.
    EXPECT_GT(b.clock.now_s() - t0, 20.0);
    const double truth[] = {0.42, 0.74, -0.46};
    for (int c = 0; c < 3; ++c) {
        const auto e = est::sine_fit(*est::prepare_sweep(ch[c]).sweep);
        ASSERT_TRUE(e.ok()) << e.error;
        EXPECT_NEAR(e.misalignment_deg, truth[c], 4 * e.uncertainty_deg) << "DUT " << c;
        EXPECT_LT(e.uncertainty_deg, 0.2);
    }
}

TEST(SimBench, FixtureSlewsAndSettles) {
    SimBench b;
    auto world = sim_world(b.ctx);
    const Io io = Io::within(b.clock, 60.0);
    b.fixture->move_to(30.0, io);
    EXPECT_TRUE(b.fixture->status(io).moving);
    b.clock.advance_s(1.5);  // half way at 10 deg/s
    EXPECT_NEAR(world->angle_deg(), 15.0, 1e-9);
    b.fixture->wait_in_position(io);
    EXPECT_GE(b.clock.now_s(), 3.0);
    EXPECT_NEAR(world->angle_deg(), 30.0, world->motion().in_position_deg + 1e-12);
    EXPECT_FALSE(b.fixture->status(io).moving);
}

TEST(SimBench, FixtureErrorsAreTyped) {
    SimBench b;
    const Io io = Io::within(b.clock, 60.0);
    try {
        b.fixture->move_to(400.0, io);
        FAIL() << "no error";
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::device_exception);
        EXPECT_NE(std::string(e.what()).find("fixture (sim in-process): move to +400.000 deg is outside the travel"),
                  std::string::npos)
            << e.what();
    }
    b.fixture->move_to(90.0, io);
    try {
        b.fixture->wait_in_position(Io::within(b.clock, 1.0));
        FAIL() << "no timeout";
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::timeout);
    }
    Io cancelled = Io::within(b.clock, 60.0);
    cancelled.cancel.cancel();
    try {
        b.fixture->wait_in_position(cancelled);
        FAIL() << "not cancelled";
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::cancelled);
    }
    b.fixture->close();
    EXPECT_THROW(b.fixture->move_to(0.0, io), DriverError);
}

TEST(SimBench, InclinometerHasResolutionOffsetAndLag) {
    SimBench b(SimBench::default_accel(),
               {{"type", "sim"}, {"resolution_deg", 0.1}, {"zero_offset_deg", 0.3}, {"lag_s", 0.5}});
    const Io io = Io::within(b.clock, 60.0);
    b.fixture->move_to(10.0, io);
    b.fixture->wait_in_position(io);
    b.clock.advance_s(1.0);
    const auto r = b.incl->read(io);
    EXPECT_NEAR(r.angle_deg, 10.3, 1e-9);
    EXPECT_NEAR(std::fmod(std::fabs(r.angle_deg) * 10.0, 1.0), 0.0, 1e-6);  // a multiple of 0.1
    ASSERT_TRUE(r.temperature_c);
    // Right after a move starts the lagged reading still shows the old angle.
    b.fixture->move_to(20.0, io);
    b.clock.advance_s(0.2);
    EXPECT_NEAR(b.incl->read(io).angle_deg, 10.3, 1e-9);
}
