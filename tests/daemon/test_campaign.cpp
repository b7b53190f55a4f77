// Campaigns on the simulated bench in virtual time, against the truth the
// simulator is given: the devices swept at 0/90/180/270 deg in turn, the
// operator prompted to remount them between runs, each run paired with the
// one 180 deg away, and a stop in the middle continued by resume.
#include <gtest/gtest.h>

#include <cmath>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "engine_fixture.hpp"
#include "mounted_station.hpp"
#include "tiltbench/daemon/campaign.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;
using nlohmann::json;

namespace {

const auto& kDuts = kMountedDuts;

CampaignRequest campaign(std::vector<int> orientations, std::string part = "MA-100") {
    CampaignRequest rq;
    rq.sweep = {{"MA6-001", "MA7-001", "MA8-001"}, "L-CAMP", std::move(part), "quick", "alice", 0, std::nullopt, true, ""};
    rq.orientations_deg = std::move(orientations);
    return rq;
}

// The prompts a campaign publishes, as the API would see them.
struct Prompts final : drv::PromptListener {
    std::mutex mu;
    std::condition_variable cv;
    std::deque<drv::Prompt> opened;
    std::vector<std::pair<std::uint64_t, std::string>> closed;
    void prompt_opened(const drv::Prompt& p) override {
        std::lock_guard<std::mutex> lock(mu);
        opened.push_back(p);
        cv.notify_all();
    }
    void prompt_reading(std::uint64_t, double, bool) override {}
    void prompt_closed(std::uint64_t id, const std::string& outcome) override {
        std::lock_guard<std::mutex> lock(mu);
        closed.emplace_back(id, outcome);
    }
    // The next prompt opened, or none when the campaign ends first.
    std::optional<drv::Prompt> next(Campaigns& c) {
        for (;;) {
            {
                std::unique_lock<std::mutex> lock(mu);
                if (cv.wait_for(lock, std::chrono::milliseconds(20), [&] { return !opened.empty(); })) {
                    auto p = opened.front();
                    opened.pop_front();
                    return p;
                }
            }
            if (c.wait_idle(0.0)) {
                std::lock_guard<std::mutex> lock(mu);
                if (opened.empty()) return std::nullopt;
            }
        }
    }
};

// An engine and its campaigns on one database file: what a service holds.
struct Station {
    OwnEngine own;
    db::Store campaign_store;
    Prompts prompts;
    Campaigns campaigns;
    Station(const config::Station& s, drv::Clock& clock, const std::string& db)
        : own(s, clock, db), campaign_store(db::Store::open(db)), campaigns(*own.engine, campaign_store, &prompts) {
        if (!own.engine->preflight().empty()) throw std::runtime_error("preflight failed");
    }
};

// The reversal estimate of `serial` in run `run`, if it has one.
std::optional<db::EstimateRow> reversal_of(db::Store& store, std::int64_t run, const std::string& serial) {
    for (const auto& s : store.sweeps_of_run(run)) {
        if (s.serial != serial) continue;
        for (const auto& e : store.estimates(s.id))
            if (e.estimator == "reversal") return e;
    }
    return std::nullopt;
}

}  // namespace

// Four orientations: three remount prompts, each for the next orientation
// and only after the run before it completed; the 180 run pairs with the 0
// run, the 270 with the 90; each device's E_x and E_y within 3u of the truth.
TEST(Campaign, FourOrientationsRunInTurnWithRemountPromptsBetweenThem) {
    TempDir dir("tiltbench-campaign");
    const auto station = mounted_station(41);
    drv::VirtualClock clock;
    Station st(station, clock, (dir.path() / "c.db").string());
    const auto id = st.campaigns.start(campaign({0, 90, 180, 270}));
    std::vector<int> asked;
    while (const auto p = st.prompts.next(st.campaigns)) {
        EXPECT_EQ(p->kind, "remount");
        ASSERT_TRUE(p->orientation_deg);
        asked.push_back(*p->orientation_deg);
        const auto s = st.campaigns.status(id);
        EXPECT_EQ(s.state, "remount");
        ASSERT_TRUE(s.prompt);
        EXPECT_EQ(s.prompt->id, p->id);
        ASSERT_EQ(s.record.run_ids.size(), asked.size());  // the run before it is in, and completed
        EXPECT_EQ(stored_run_state(st.own.store.sweeps_of_run(s.record.run_ids.back())), "completed");
        EXPECT_NE(p->text.find("Remount MA6-001, MA7-001, MA8-001 at " + std::to_string(*p->orientation_deg) + " deg"),
                  std::string::npos)
            << p->text;
        EXPECT_FALSE(st.campaigns.answer(p->id + 1000, true));  // not the one waiting
        EXPECT_TRUE(st.campaigns.answer(p->id, true));
        // Answered, it waits no more, though the runner may not have closed it yet: a page polling
        // GET /prompts/current in between was shown it again and answered it twice (found under load).
        const auto again = st.campaigns.prompt();
        EXPECT_FALSE(again && again->id == p->id);
        EXPECT_FALSE(st.campaigns.answer(p->id, true));  // a second answer is refused
    }
    EXPECT_EQ(asked, (std::vector<int>{90, 180, 270}));
    const auto s = st.campaigns.status(id);
    ASSERT_EQ(s.state, "completed") << s.record.end_reason;
    ASSERT_EQ(s.record.run_ids.size(), 4u);
    const auto& runs = s.record.run_ids;
    for (int i = 0; i < 4; ++i)
        for (const auto& sw : st.own.store.sweeps_of_run(runs[i])) EXPECT_EQ(sw.orientation_deg, s.record.orientations_deg[i]);
    // Partners: 180 with 0, 270 with 90, found by the campaign.
    EXPECT_EQ(st.own.store.sweeps_of_run(runs[2])[0].partner_sweep_id, st.own.store.sweeps_of_run(runs[0])[0].id);
    EXPECT_EQ(st.own.store.sweeps_of_run(runs[3])[0].partner_sweep_id, st.own.store.sweeps_of_run(runs[1])[0].id);
    EXPECT_FALSE(st.own.store.sweeps_of_run(runs[1])[0].partner_sweep_id);
    for (const auto& t : kDuts) {
        const auto x = reversal_of(st.own.store, runs[2], t.serial), y = reversal_of(st.own.store, runs[3], t.serial);
        ASSERT_TRUE(x && y && x->ok && y->ok) << t.serial;
        EXPECT_NEAR(*x->misalignment_deg, t.ex_deg, 3 * *x->uncertainty_deg) << t.serial;
        EXPECT_NEAR(*y->misalignment_deg, t.ey_deg, 3 * *y->uncertainty_deg) << t.serial;
    }
    for (const auto& [pid, outcome] : st.prompts.closed) EXPECT_EQ(outcome, "confirmed") << pid;
    EXPECT_EQ(st.own.store.campaign_of_run(runs[3]), id);
}

// Refused before anything is stored, each with its reason.
TEST(Campaign, ARequestThatCannotRunIsRefusedWithItsReason) {
    TempDir dir("tiltbench-campaign");
    const auto station = mounted_station(41);
    drv::VirtualClock clock;
    Station st(station, clock, (dir.path() / "c.db").string());
    const auto refused = [&](const CampaignRequest& rq) -> std::string {
        try {
            st.campaigns.start(rq);
        } catch (const EngineError& e) {
            EXPECT_EQ(e.code(), EngineError::Code::bad_request) << e.what();
            return e.what();
        }
        ADD_FAILURE() << "started";
        return "";
    };
    EXPECT_EQ(refused(campaign({0, 90})),
              "orientation 0 has no partner: a campaign sweeps reversal pairs, so 180 must be in it too");
    EXPECT_EQ(refused(campaign({0, 180, 0})), "orientation 0 is given twice");
    EXPECT_EQ(refused(campaign({45, 225})), "orientation 45 is not 0, 90, 180 or 270");
    EXPECT_EQ(refused(campaign({0})), "a campaign sweeps at least one reversal pair: give 0,180 or 90,270 or 0,90,180,270");
    EXPECT_NE(refused(campaign({0, 180}, "NO-SUCH-PART")).find("NO-SUCH-PART"), std::string::npos);
    EXPECT_TRUE(st.own.store.campaigns().empty());
    EXPECT_TRUE(st.own.store.runs().empty());
    // One at a time.
    const auto id = st.campaigns.start(campaign({0, 180}));
    try {
        st.campaigns.start(campaign({90, 270}));
        ADD_FAILURE() << "a second campaign started";
    } catch (const EngineError& e) {
        EXPECT_EQ(e.code(), EngineError::Code::busy);
        EXPECT_EQ(std::string(e.what()), "campaign " + std::to_string(id) + " is in progress");
    }
    st.campaigns.abort(id, "test over");
    ASSERT_TRUE(st.campaigns.wait_idle(60.0));
    EXPECT_EQ(st.campaigns.status(id).state, "aborted");
    EXPECT_THROW(st.campaigns.abort(id, "again"), EngineError);  // it has ended
    EXPECT_THROW(st.campaigns.resume(id), EngineError);
}

// The operator gives up at the remount prompt: the campaign ends aborted,
// the completed run kept; the next run never starts.
TEST(Campaign, AbortAtTheRemountPromptEndsItWithTheCompletedRunsKept) {
    TempDir dir("tiltbench-campaign");
    const auto station = mounted_station(41);
    drv::VirtualClock clock;
    Station st(station, clock, (dir.path() / "c.db").string());
    const auto id = st.campaigns.start(campaign({0, 180}));
    const auto p = st.prompts.next(st.campaigns);
    ASSERT_TRUE(p);
    EXPECT_TRUE(st.campaigns.answer(p->id, false));
    ASSERT_TRUE(st.campaigns.wait_idle(60.0));
    const auto s = st.campaigns.status(id);
    EXPECT_EQ(s.state, "aborted");
    EXPECT_EQ(s.record.end_reason, "aborted by the operator at prompt " + std::to_string(p->id));
    ASSERT_EQ(s.record.run_ids.size(), 1u);
    EXPECT_EQ(stored_run_state(st.own.store.sweeps_of_run(s.record.run_ids[0])), "completed");
    EXPECT_EQ(st.own.store.runs().size(), 1u);
    EXPECT_EQ(st.prompts.closed.back(), std::make_pair(p->id, std::string("aborted")));
}

// A stop in the middle of a campaign's second run, as a service stops: the
// run is interrupted and the campaign with it. After a "restart" (a new
// engine and campaigns on the same file) resume continues the run from its
// last committed point, every point once, and the pair completes.
TEST(Campaign, AStopMidRunLeavesItInterruptedAndResumeFinishesIt) {
    TempDir dir("tiltbench-campaign");
    const auto station = mounted_station(41);
    const auto db = (dir.path() / "c.db").string();
    std::int64_t id = 0, second = 0;
    {
        drv::VirtualClock clock;
        Station st(station, clock, db);
        id = st.campaigns.start(campaign({0, 180}));
        const auto p = st.prompts.next(st.campaigns);
        ASSERT_TRUE(p);
        std::atomic<bool> reached{false}, release{false};
        st.own.engine->on_progress([&](const Progress& pr) {
            if (pr.run_id != st.campaigns.status(id).record.run_ids.front() && pr.point == 20 && !reached.exchange(true))
                while (!release) std::this_thread::yield();
        });
        ASSERT_TRUE(st.campaigns.answer(p->id, true));
        while (!reached) std::this_thread::yield();
        std::thread stopper([&] { st.own.engine->shutdown(); });
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        release = true;
        stopper.join();
        ASSERT_TRUE(st.campaigns.wait_idle(60.0));
        const auto s = st.campaigns.status(id);
        EXPECT_EQ(s.state, "interrupted");
        ASSERT_EQ(s.record.run_ids.size(), 2u);
        second = s.record.run_ids[1];
        EXPECT_EQ(stored_run_state(st.own.store.sweeps_of_run(second)), "interrupted");
    }
    drv::VirtualClock clock;
    Station st(station, clock, db);
    EXPECT_EQ(st.campaigns.status(id).state, "interrupted");  // nothing runs it after the restart
    st.campaigns.resume(id);
    ASSERT_TRUE(st.campaigns.wait_idle(120.0));
    const auto s = st.campaigns.status(id);
    ASSERT_EQ(s.state, "completed") << s.record.end_reason;
    EXPECT_EQ(s.record.run_ids.size(), 2u);
    const auto total = station.profile("quick")->angles_deg.size();
    for (const auto& sw : st.own.store.sweeps_of_run(second)) {
        const auto pts = st.own.store.points(sw.id);
        ASSERT_EQ(pts.size(), total);
        for (std::size_t i = 0; i < total; ++i) ASSERT_EQ(pts[i].seq, static_cast<int>(i));
    }
    for (const auto& t : kDuts) {
        const auto x = reversal_of(st.own.store, second, t.serial);
        ASSERT_TRUE(x && x->ok) << t.serial;
        EXPECT_NEAR(*x->misalignment_deg, t.ex_deg, 3 * *x->uncertainty_deg) << t.serial;
    }
    EXPECT_TRUE(st.prompts.opened.empty());  // resumed into its run: no remount asked again
}

// A stop while the operator is remounting: the campaign is interrupted, and
// resume asks for the remount again before the next run.
TEST(Campaign, AStopAtTheRemountPromptAsksAgainOnResume) {
    TempDir dir("tiltbench-campaign");
    const auto station = mounted_station(41);
    const auto db = (dir.path() / "c.db").string();
    std::int64_t id = 0;
    {
        drv::VirtualClock clock;
        Station st(station, clock, db);
        id = st.campaigns.start(campaign({90, 270}));
        ASSERT_TRUE(st.prompts.next(st.campaigns));
        st.campaigns.stop();
        EXPECT_EQ(st.prompts.closed.back().second, "stopped");
        EXPECT_EQ(st.campaigns.status(id).state, "interrupted");
    }
    drv::VirtualClock clock;
    Station st(station, clock, db);
    st.campaigns.resume(id);
    const auto p = st.prompts.next(st.campaigns);
    ASSERT_TRUE(p);
    EXPECT_EQ(p->orientation_deg, std::optional<int>(270));
    st.campaigns.answer(p->id, true);
    ASSERT_TRUE(st.campaigns.wait_idle(120.0));
    const auto s = st.campaigns.status(id);
    ASSERT_EQ(s.state, "completed") << s.record.end_reason;
    ASSERT_EQ(s.record.run_ids.size(), 2u);
    for (const auto& t : kDuts) {
        const auto y = reversal_of(st.own.store, s.record.run_ids[1], t.serial);
        ASSERT_TRUE(y && y->ok) << t.serial;
        EXPECT_NEAR(*y->misalignment_deg, t.ey_deg, 3 * *y->uncertainty_deg) << t.serial;
    }
}
