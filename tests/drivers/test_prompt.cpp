// The operator-prompt fixture: prompt published, completion by settle and by
// confirmation, abort, cancellation, one prompt at a time.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <nlohmann/json.hpp>
#include <thread>

#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/settle.hpp"
#include "tiltbench/drivers/prompt.hpp"
#include "tiltbench/drivers/registry.hpp"
#include "tiltbench/drivers/sim.hpp"

using namespace tiltbench::drv;
using nlohmann::json;

namespace {

// An operator who, when prompted, tilts the plate to the target plus `error_deg`.
struct Operator : PromptListener {
    std::shared_ptr<SimWorld> world;
    double error_deg = 0.1;
    bool tilt = true;
    std::vector<Prompt> opened;
    std::vector<std::pair<std::uint64_t, std::string>> closed;
    int readings = 0;
    double last_reading = 0.0;
    std::function<void(const Prompt&)> also;
    void prompt_opened(const Prompt& p) override {
        opened.push_back(p);
        if (tilt) world->place(p.target_deg + error_deg);
        if (also) also(p);
    }
    void prompt_reading(std::uint64_t, double angle_deg, bool) override {
        ++readings;
        last_reading = angle_deg;
    }
    void prompt_closed(std::uint64_t id, const std::string& outcome) override { closed.emplace_back(id, outcome); }
};

template <class ClockT>
struct Manual {
    ClockT clock;
    BuildContext ctx{clock, "", {}, {}, {}};
    std::vector<std::string> errors;
    std::unique_ptr<PromptFixture> fixture;
    std::unique_ptr<Inclinometer> incl;
    Operator op;
    explicit Manual(bool with_inclinometer = true, double settle_s = 2.0) {
        fixture = build<PromptFixture>(Role::fixture, {{"type", "prompt"}, {"tolerance_deg", 0.5}, {"settle_s", settle_s}},
                                       "fixture", ctx, errors);
        incl = build<Inclinometer>(Role::inclinometer, {{"type", "sim"}, {"noise_deg", 0.01}}, "inclinometer", ctx, errors);
        op.world = sim_world(ctx);
        fixture->attach(with_inclinometer ? incl.get() : nullptr, &op);
        fixture->open(io());
        incl->open(io());
    }
    Io io(double timeout_s = 60.0) { return Io::within(clock, timeout_s); }
};

}  // namespace

TEST(PromptFixture, PublishesThePromptAndCompletesWhenTheReadingSettles) {
    Manual<VirtualClock> m;
    ASSERT_TRUE(m.errors.empty()) << m.errors.front();
    const double t0 = m.clock.now_s();
    m.fixture->move_to(-92.0, m.io());
    ASSERT_EQ(m.op.opened.size(), 1u);
    EXPECT_EQ(m.op.opened[0].text, "Tilt to -92.0 deg and hold");
    EXPECT_EQ(m.op.opened[0].target_deg, -92.0);
    ASSERT_TRUE(m.fixture->current());
    EXPECT_TRUE(m.fixture->status(m.io()).moving);
    m.fixture->wait_in_position(m.io());
    EXPECT_GE(m.clock.now_s() - t0, 2.0);  // held for the settle time
    ASSERT_EQ(m.op.closed.size(), 1u);
    EXPECT_EQ(m.op.closed[0].second, "settled");
    EXPECT_GT(m.op.readings, 10);
    EXPECT_NEAR(m.op.last_reading, -91.9, 0.1);
    EXPECT_FALSE(m.fixture->current());
}

TEST(PromptFixture, OutOfToleranceNeverSettlesButConfirmationCompletes) {
    Manual<VirtualClock> m;
    m.op.error_deg = 3.0;  // the operator stops 3 deg short
    m.op.also = [&](const Prompt& p) { (void)p; };
    m.fixture->move_to(10.0, m.io());
    try {
        m.fixture->wait_in_position(m.io(5.0));
        FAIL() << "settled out of tolerance";
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::timeout);
        EXPECT_NE(std::string(e.what()).find("did not reach +10.0 deg"), std::string::npos) << e.what();
    }
    EXPECT_EQ(m.op.closed.back().second, "timeout");
    // Now the operator presses Enter as soon as prompted.
    m.op.also = [&](const Prompt& p) { EXPECT_TRUE(m.fixture->confirm(p.id)); };
    m.fixture->move_to(20.0, m.io());
    m.fixture->wait_in_position(m.io());
    EXPECT_EQ(m.op.closed.back().second, "confirmed");
    EXPECT_FALSE(m.fixture->confirm(12345));  // no such prompt
    // Pressed twice before the point is taken: the second is refused (the
    // CLI's `prompt done 1` a second time said "point taken" again).
    bool first = false, second = true;
    m.op.also = [&](const Prompt& p) {
        first = m.fixture->confirm(p.id);
        second = m.fixture->confirm(p.id);
    };
    m.fixture->move_to(30.0, m.io());
    m.fixture->wait_in_position(m.io());
    EXPECT_TRUE(first);
    EXPECT_FALSE(second);
    EXPECT_EQ(m.op.closed.back().second, "confirmed");
}

TEST(PromptFixture, ConfirmationFromAnotherThreadWithoutInclinometer) {
    Manual<SteadyClock> m(false);
    m.op.tilt = false;
    m.fixture->move_to(45.0, m.io());
    const auto id = m.op.opened.at(0).id;
    std::thread operator_thread([&] {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        m.fixture->confirm(id);
    });
    m.fixture->wait_in_position(m.io(5.0));
    operator_thread.join();
    EXPECT_EQ(m.op.closed.back().second, "confirmed");
}

TEST(PromptFixture, OperatorAbortAndCancellationAndStop) {
    Manual<VirtualClock> m;
    m.op.also = [&](const Prompt& p) { m.fixture->abort(p.id); };
    m.fixture->move_to(5.0, m.io());
    try {
        m.fixture->wait_in_position(m.io());
        FAIL();
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::cancelled);
        EXPECT_NE(std::string(e.what()).find("the operator aborted the prompt"), std::string::npos);
    }
    EXPECT_EQ(m.op.closed.back().second, "aborted");

    m.op.also = nullptr;
    m.fixture->move_to(6.0, m.io());
    Io io = m.io();
    io.cancel.cancel();
    EXPECT_THROW(m.fixture->wait_in_position(io), DriverError);
    EXPECT_EQ(m.op.closed.back().second, "cancelled");

    m.fixture->move_to(7.0, m.io());
    m.fixture->stop(m.io());
    EXPECT_THROW(m.fixture->wait_in_position(m.io()), DriverError);
    EXPECT_EQ(m.op.closed.back().second, "stopped");
}

TEST(PromptFixture, OnePromptAtATime) {
    Manual<VirtualClock> m;
    m.fixture->move_to(1.0, m.io());
    m.fixture->move_to(2.0, m.io());
    ASSERT_EQ(m.op.closed.size(), 1u);
    EXPECT_EQ(m.op.closed[0].first, m.op.opened[0].id);
    EXPECT_EQ(m.op.closed[0].second, "superseded");
    EXPECT_EQ(m.fixture->current()->target_deg, 2.0);
    EXPECT_NE(m.op.opened[0].id, m.op.opened[1].id);
}

// Regression: readings on an exact grid (every 0.02 s, a 0.2 s window) span
// 0.19999999999 s after rounding at some clock origins: the window never
// covered its length, and a run sat in `settling` until its timeout, then
// prompted the same target again. Every origin must settle on the 11th reading.
TEST(SettleWindow, ReadingsOnAnExactGridSpanTheWindowAtEveryClockOrigin) {
    int never = 0;
    for (int k = 0; k < 2000; ++k) {
        const double origin = 1000.0 + 997.0 * k + 0.0791;  // steady-clock seconds since boot, any
        tiltbench::drv::SettleWindow w(0.2);
        double last = origin;
        int readings = 0;
        for (int i = 0; i < 40 && !(w.spans() && w.size() >= 3); ++i) {
            w.add(last, 0.0);
            last += 0.02;  // as Io::next_sample paces them: last + period
            ++readings;
        }
        if (readings != 11) ++never;
    }
    EXPECT_EQ(never, 0);
}

TEST(SettleWindow, DeviationAndDriftOfTheWindow) {
    tiltbench::drv::SettleWindow w(1.0);
    for (int i = 0; i <= 10; ++i) w.add(0.1 * i, 2.0 + 0.5 * 0.1 * i);  // 0.5 deg/s, no noise
    ASSERT_TRUE(w.spans());
    EXPECT_NEAR(w.drift_per_s(), 0.5, 1e-12);
    EXPECT_NEAR(w.deviation(), 0.05 * std::sqrt(11.0), 1e-12);  // sample deviation of 0..10 is sqrt(11)
    w.clear();
    for (int i = 0; i <= 20; ++i) w.add(0.1 * i, (i % 2) ? 1.0 : -1.0);
    EXPECT_EQ(w.size(), 11u);  // the shortest tail that spans 1 s
    EXPECT_NEAR(w.deviation(), std::sqrt((11.0 - 1.0 / 11.0) / 10.0), 1e-12);  // six -1, five +1
}
