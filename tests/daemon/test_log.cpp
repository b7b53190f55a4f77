// Structured log fields (journald's RUN_ID, DEVICE, STATE): what the journal
// sink sends for a record, and that the engine's records carry their run,
// state and faulty device. A sink in the test reads the fields as each record
// is logged, on the logging thread, as the journal sink does.
#include <gtest/gtest.h>
#include <spdlog/sinks/base_sink.h>
#include <spdlog/spdlog.h>

#include <mutex>

#include "engine_fixture.hpp"
#include "tiltbench/daemon/log.hpp"

using namespace tiltbench::testing_support;
namespace tlog = tiltbench::daemon::log;

namespace {

struct Seen {
    std::string message;
    tlog::Fields fields;
};

class CapturingSink final : public spdlog::sinks::base_sink<std::mutex> {
public:
    std::vector<Seen> records() {
        std::lock_guard<std::mutex> lock(mutex_);
        return seen_;
    }

protected:
    void sink_it_(const spdlog::details::log_msg& m) override {
        seen_.push_back({std::string(m.payload.data(), m.payload.size()), tlog::current()});
    }
    void flush_() override {}

private:
    std::vector<Seen> seen_;
};

}  // namespace

TEST(Log, JournalFieldsCarryTheScopesFieldsAndNothingEmpty) {
    EXPECT_EQ(tlog::journal_fields(6, "run 3 completed", {}, "tiltbenchd"),
              (std::vector<std::string>{"MESSAGE=run 3 completed", "PRIORITY=6", "SYSLOG_IDENTIFIER=tiltbenchd"}));
    const auto f = tlog::journal_fields(4, "retry", {12, "inclinometer", "moving"}, "tiltbenchd");
    EXPECT_EQ(f, (std::vector<std::string>{"MESSAGE=retry", "PRIORITY=4", "SYSLOG_IDENTIFIER=tiltbenchd", "RUN_ID=12",
                                           "DEVICE=inclinometer", "STATE=moving"}));
    // A message with a newline stays one field (sd_journal_sendv takes it whole).
    EXPECT_EQ(tlog::journal_fields(3, "a\nb", {}, "x").front(), "MESSAGE=a\nb");
}

TEST(Log, ScopesNestAndRestoreAndArePerThread) {
    {
        const tlog::Scope run({7, "", "moving"});
        {
            const tlog::Scope dev({0, "fixture", ""});
            EXPECT_EQ(tlog::current().run_id, 7);
            EXPECT_EQ(tlog::current().device, "fixture");
            EXPECT_EQ(tlog::current().state, "moving");
            std::thread([] { EXPECT_EQ(tlog::current().run_id, 0); }).join();
        }
        EXPECT_EQ(tlog::current().device, "");
        EXPECT_EQ(tlog::current().run_id, 7);
    }
    EXPECT_EQ(tlog::current().run_id, 0);
    EXPECT_EQ(tlog::current().state, "");
}

TEST_F(EngineTest, EveryRecordOfARunCarriesItsRunAndAFaultItsDevice) {
    auto sink = std::make_shared<CapturingSink>();
    auto before = spdlog::default_logger();
    spdlog::set_default_logger(std::make_shared<spdlog::logger>("test", sink));
    std::atomic<bool> armed{false};
    engine_->on_progress([&](const Progress& p) {
        if (p.point == 2 && !armed.exchange(true)) flaky_->failures = 1;  // one retry, then it works
    });
    const auto run = engine_->start(request());
    ASSERT_TRUE(engine_->wait_idle(60.0));
    engine_->on_progress(nullptr);
    ASSERT_EQ(engine_->progress().state, State::completed);
    spdlog::set_default_logger(before);

    bool retry = false, completed = false;
    for (const auto& r : sink->records()) {
        if (r.message.rfind("run " + std::to_string(run), 0) != 0) continue;
        EXPECT_EQ(r.fields.run_id, run) << r.message;
        if (r.message.find("(retry 1 of") != std::string::npos) {
            retry = true;
            EXPECT_EQ(r.fields.device, flaky_->name()) << r.message;
        }
        if (r.message == "run " + std::to_string(run) + " completed") {
            completed = true;
            EXPECT_EQ(r.fields.state, "completed");
            EXPECT_EQ(r.fields.device, "");
        }
    }
    EXPECT_TRUE(retry);
    EXPECT_TRUE(completed);
}
