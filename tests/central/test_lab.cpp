// The lab's lots from determinations (central schema 4): a lot's members,
// yield, judged count, retests and unjudged members, the lots list and a
// part's trend read each serial's latest determination across the stations,
// as a station reads its own (db/src/queries.cpp), from a real PostgreSQL
// fed by the real replicator. Then the index dropped and rebuilt by the
// migration gives the same.
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "pg_server.hpp"
#include "raw_db.hpp"
#include "replicate.hpp"
#include "station_history.hpp"
#include "temp_dir.hpp"
#include "tiltbench/central/central.hpp"
#include "tiltbench/central/lab.hpp"
#include "tiltbench/central/replicator.hpp"
#include "tiltbench/db/lot_statistics.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;

namespace {

void replicate(const std::string& conninfo, const std::string& station, const std::string& path) {
    central::Replicator r(replicator_settings(conninfo, station, path));
    r.start();
    EXPECT_TRUE(drained(r, path)) << station << " did not drain: " << r.status().last_error;
}

// A determination of `serial`'s latest sweep in lot L-1, by the store's rules (it supersedes the latest).
db::Determination judged_again(db::Store& s, const std::string& serial, db::DeterminationState state, const std::string& reason) {
    const auto history = s.device_history(serial, {1, 0});
    EXPECT_EQ(history.size(), 1u);
    const auto& sweep = history.at(0).sweep;
    db::Determination d;
    d.device_id = sweep.device_id;
    d.lot_id = s.lot_id("L-1");
    d.run_id = sweep.run_id;
    d.part_number = "MA-100";
    d.state = state;
    d.reason = reason;
    d.value_deg = 0.61;
    d.u_deg = 0.02;
    d.expanded_u_deg = 0.04;
    d.k = 2;
    d.limit_deg = 0.5;
    d.estimator = "sine_fit";
    d.sweep_ids = {sweep.id};
    d.sweep_id = sweep.id;
    d.id = s.add_determination(d);
    return d;
}

// `serial` swept once more on this station, its determination pending (a campaign's first step).
void pending_sweep(db::Store& s, const std::string& station, const std::string& serial) {
    const auto st = s.ensure_station(station);
    db::RunInfo info;
    info.station_id = st;
    info.fixture_id = s.ensure_fixture(st, "fixture-1");
    info.lot_id = s.ensure_lot("L-1", "MA-100");
    info.part_number = "MA-100";
    info.operator_name = "op";
    info.profile = "paper";
    const auto run = s.begin_run(info);
    const auto dev = s.ensure_device(serial, "MA-100");
    const auto sweep = s.begin_sweep({run, dev, "A", 0, std::nullopt, ""});
    db::Store::SweepCompletion c;
    c.sweep_id = sweep;
    c.estimates = {{"sine_fit", true, 0.2, 0.01, "", 2.5, 1.0}};
    db::Determination d;
    d.device_id = dev;
    d.lot_id = info.lot_id;
    d.run_id = run;
    d.part_number = "MA-100";
    d.kind = db::DeterminationKind::two_axis;
    d.state = db::DeterminationState::pending;
    d.reason = "waiting for the campaign's 90, 180 and 270 deg steps";
    d.estimator = "reversal";
    d.rule = "none";
    d.sweep_ids = {sweep};
    d.sweep_id = sweep;
    s.complete_sweeps({c}, std::nullopt, "", {d});
}

std::vector<std::string> serials(const std::vector<db::LotStatistics::Undecided>& v) {
    std::vector<std::string> out;
    for (const auto& u : v) out.push_back(u.serial + ":" + db::to_string(u.state));
    return out;
}

void expect_lot(central::Lab& lab) {
    const auto st = lab.lot_statistics("L-1", {"sine_fit"});
    // bench-a-D0: its latest is bench-b's pending step (decided after every bench-a one); bench-a-D1: an
    // engineer's fail answering a review of the same sweep; bench-a-D2: a review; bench-b-D0: a pass.
    EXPECT_EQ(st.devices, 4);
    EXPECT_EQ(st.judged, 2);
    EXPECT_EQ(st.passed, 1);
    ASSERT_TRUE(st.yield);
    EXPECT_DOUBLE_EQ(*st.yield, 0.5);
    EXPECT_EQ(serials(st.undecided), (std::vector<std::string>{"bench-a-D0:pending", "bench-a-D2:review"}));
    EXPECT_EQ(st.unjudged, (std::vector<std::string>{"bench-a-D0", "bench-a-D2"}));
    ASSERT_EQ(st.failures.size(), 1u);
    EXPECT_EQ(st.failures[0].serial, "bench-a-D1");
    ASSERT_TRUE(st.failures[0].misalignment_deg);
    EXPECT_DOUBLE_EQ(*st.failures[0].misalignment_deg, 0.61);
    // Retests: earlier determinations that are not pending or review, and whose sweep no later one of the
    // station uses again: D0 its 3 runs on bench-a; D1 and D2 the first 2 (the 3rd's sweep was judged again).
    std::map<std::string, std::size_t> retests;
    for (const auto& r : st.retests) retests[r.serial] = r.earlier_sweep_ids.size();
    EXPECT_EQ(retests, (std::map<std::string, std::size_t>{{"bench-a-D0", 3}, {"bench-a-D1", 2}, {"bench-a-D2", 2}}));

    const auto lots = lab.lots();
    ASSERT_EQ(lots.size(), 1u);
    EXPECT_EQ(lots[0].devices, 4);
    EXPECT_EQ(lots[0].judged, 2);
    EXPECT_EQ(lots[0].passed, 1);
    const auto trend = lab.part_trend("MA-100");
    ASSERT_EQ(trend.size(), 1u);
    EXPECT_EQ(trend[0].devices, 4);
    EXPECT_EQ(trend[0].judged, 2);
    EXPECT_EQ(trend[0].passed, 1);
    const auto rows = lab.lot_devices("L-1");
    ASSERT_EQ(rows.size(), 4u);
    for (const auto& r : rows) ASSERT_TRUE(r.determination) << r.serial;
    EXPECT_EQ(rows[0].serial, "bench-a-D0");
    EXPECT_EQ(rows[0].station, "bench-b");
    EXPECT_EQ(rows[0].determination->state, db::DeterminationState::pending);
    EXPECT_EQ(rows[1].determination->state, db::DeterminationState::fail);

    // One determination by its lab id: the review of bench-a-D1, superseded by the engineer's answer.
    const auto d1 = lab.device_determinations("bench-a-D1");
    ASSERT_GE(d1.size(), 2u);
    ASSERT_EQ(d1[1].state, db::DeterminationState::review);
    const auto review = lab.determination(d1[1].id);
    EXPECT_EQ(review.determination.serial, "bench-a-D1");
    EXPECT_EQ(review.determination.state, db::DeterminationState::review);
    EXPECT_EQ(review.determination.sweep_ids, d1[1].sweep_ids);
    EXPECT_EQ(review.superseded_by, d1[0].id);
    EXPECT_EQ(d1[0].supersedes, d1[1].id);
    EXPECT_FALSE(lab.determination(d1[0].id).superseded_by);
    EXPECT_THROW(lab.determination(999999), db::NotFound);
}

}  // namespace

TEST(LabLots, EachSerialsLatestDeterminationAcrossTheStationsIsItsMember) {
    PgServer server;
    TempDir dir;
    const auto a_path = (dir / "a.db").string(), b_path = (dir / "b.db").string();
    {
        auto a = db::Store::open(a_path);
        a.set_replication(server.conninfo());
        add_history(a, "bench-a", {3, 3, 5, 1, "L-1", "MA-100"});  // D0 and D2 pass, D1 no verdict, 3 times
        judged_again(a, "bench-a-D1", db::DeterminationState::review, "1.5 deg from the device's history");
        judged_again(a, "bench-a-D1", db::DeterminationState::fail, "reviewed: rejected (mis-mount ruled out)");
        judged_again(a, "bench-a-D2", db::DeterminationState::review, "1.5 deg from the device's history");
        // The station alone: D0 passes on its 3rd run, 2 retests before it.
        const auto own = a.lot_statistics("L-1", {"sine_fit"});
        EXPECT_EQ(own.devices, 3);
        EXPECT_EQ(own.judged, 2);
        EXPECT_EQ(own.passed, 1);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));  // bench-b decides later (decided_utc has milliseconds)
    {
        auto b = db::Store::open(b_path);
        b.set_replication(server.conninfo());
        add_history(b, "bench-b", {1, 1, 5, 2, "L-1", "MA-100"});
        pending_sweep(b, "bench-b", "bench-a-D0");
    }
    replicate(server.conninfo(), "bench-a", a_path);
    replicate(server.conninfo(), "bench-b", b_path);
    auto pg = central::Connection::open(server.conninfo(), 10);
    central::Lab lab(pg);
    expect_lot(lab);

    // A lab database migrated to schema 4 with determinations already in it: the index is built from them.
    pg.exec("back to schema 3", "DROP TABLE lab_lot_determination");
    pg.exec("back to schema 3", "DROP FUNCTION lab_lot_determination_note() CASCADE");
    pg.exec("back to schema 3", "ALTER TABLE audit DROP COLUMN lab_id");  // schema 5's
    pg.exec("back to schema 3", "DROP INDEX audit_run");
    pg.exec("back to schema 3", "ALTER TABLE audit DROP COLUMN user_name");  // schema 6's
    pg.exec("back to schema 3", "ALTER TABLE runs DROP COLUMN started_by");
    pg.exec("back to schema 3", "DROP TABLE signatures");  // schema 7's
    pg.exec("back to schema 3", "DROP TABLE chain");       // schema 8's
    for (const char* c : {"customer", "received_date", "item_condition"})  // schema 9's
        pg.exec("back to schema 3", std::string("ALTER TABLE runs DROP COLUMN ") + c);
    pg.exec("back to schema 3", "DROP TABLE certificates");
    for (const char* c : {"temperature_c", "humidity_pct"}) pg.exec("back to schema 3", std::string("ALTER TABLE points DROP COLUMN ") + c);
    pg.exec("back to schema 3", "DROP TABLE lab_lot_station, lab_lot_tally");  // schema 10's
    for (const char* f : {"lab_lot_member_note()", "lab_lot_lots_note()", "lab_lot_runs_note()", "lab_lot_sweeps_note()",
                          "lab_lot_count(text, bigint, text, determinations, int)"})
        pg.exec("back to schema 3", std::string("DROP FUNCTION ") + f + " CASCADE");
    pg.exec("back to schema 3", "DROP TABLE lab_lot_every_determination");  // schema 11's
    pg.exec("back to schema 3", "DROP FUNCTION lab_lot_every_determination_note() CASCADE");
    pg.exec("back to schema 3", "DELETE FROM tiltbench_schema WHERE version >= 4");
    ASSERT_EQ(central::migrate(pg), central::kLatestCentralSchema);  // 4 again, and those after it
    expect_lot(lab);
}
