// The lab's lot summary (central schema 10, issue 34) on a real PostgreSQL
// fed the stations' real outbox batches: the lots list and a part's trend
// read it, and it equals a full recomputation from the members (each
// serial's latest determination on any station) after random retests on
// two stations sharing serials, batches of any size in any interleaving,
// batches applied twice (a replay after a kill between the lab's commit and
// the station's delete), decisions arriving after later ones of the other
// station, and after its rebuild by the migration.
#include <gtest/gtest.h>

#include <tuple>

#include "lot_summary_check.hpp"
#include "pg_server.hpp"
#include "temp_dir.hpp"
#include "tiltbench/central/central.hpp"
#include "tiltbench/central/lab.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;

namespace {

// Both stations' outboxes into the lab, a batch of 1 to 60 entries at a
// time from either, some applied twice, some applied and kept (sent again).
void drain_interleaved(central::Connection& pg, std::vector<std::pair<std::string, db::Store*>> stations, std::mt19937& rng,
                       int& replays) {
    while (!stations.empty()) {
        const auto k = rng() % stations.size();
        auto& [name, s] = stations[k];
        const auto batch = s->outbox_batch(1 + static_cast<std::int64_t>(rng() % 60));
        if (batch.entries == 0) {
            stations.erase(stations.begin() + static_cast<std::ptrdiff_t>(k));
            continue;
        }
        central::apply(pg, name, batch);
        const auto fate = rng() % 10;
        if (fate == 0) {
            central::apply(pg, name, batch);  // the same batch twice
            ++replays;
        }
        if (fate == 1) {
            ++replays;  // committed in the lab, not deleted at the station: it comes again
            continue;
        }
        s->outbox_sent(batch.last_seq);
    }
}

// Two stations replicating to one lab database of the latest schema.
struct TwoStations {
    PgServer server;
    TempDir dir;
    db::Store a = db::Store::open((dir / "a.db").string());
    db::Store b = db::Store::open((dir / "b.db").string());
    central::Connection pg = central::Connection::open(server.conninfo(), 10);
    central::Lab lab{pg};
    TwoStations() {
        a.set_replication(server.conninfo());
        b.set_replication(server.conninfo());
        central::migrate(pg);
    }
    std::tuple<db::Store&, db::Store&, central::Connection&, central::Lab&> parts() { return {a, b, pg, lab}; }
};

}  // namespace

TEST(LabLotSummary, EqualsTheMembersRecomputedAfterRetestsReplaysAndLateArrivals) {
    TwoStations t;
    auto [a, b, pg, lab] = t.parts();  // references
    std::mt19937 rng(5);
    long long clock_a = 0, clock_b = 3;
    MadeLots made;
    int replays = 0;
    for (int round = 0; round < 4; ++round) {
        // Decided within 200 s of the run: a decision of one station often
        // arrives after a later one of the other, which stays the member.
        add_random_lots(a, "bench-a", rng, 20, 30, clock_a, made, 200);
        add_random_lots(b, "bench-b", rng, 20, 30, clock_b, made, 200);
        drain_interleaved(pg, {{"bench-a", &a}, {"bench-b", &b}}, rng, replays);
        expect_summaries_match(lab, made, "round " + std::to_string(round));
        if (HasFailure()) return;
    }
    EXPECT_GT(replays, 5);  // the replays happened
    // Serials judged in one lot on both stations: members one station's determination replaced by the other's.
    const auto shared = pg.query("shared", "SELECT COUNT(*) FROM (SELECT l.name, d.serial FROM determinations t "
                                           "JOIN lots l ON l.station = t.station AND l.id = t.lot_id "
                                           "JOIN devices d ON d.station = t.station AND d.id = t.device_id "
                                           "GROUP BY l.name, d.serial HAVING COUNT(DISTINCT t.station) > 1) x");
    EXPECT_GT(std::stoi(shared.rows.at(0).at(0).value_or("0")), 20);

    // Rebuilt by the migration from the records, then kept.
    pg.exec("back to schema 9", "DROP TABLE lab_lot_station, lab_lot_tally");
    for (const char* f : {"lab_lot_member_note()", "lab_lot_lots_note()", "lab_lot_runs_note()", "lab_lot_sweeps_note()",
                          "lab_lot_count(text, bigint, text, determinations, int)"})
        pg.exec("back to schema 9", std::string("DROP FUNCTION ") + f + " CASCADE");
    pg.exec("back to schema 9", "DROP TABLE lab_lot_every_determination");  // schema 11's
    pg.exec("back to schema 9", "DROP FUNCTION lab_lot_every_determination_note() CASCADE");
    pg.exec("back to schema 9", "DELETE FROM tiltbench_schema WHERE version >= 10");
    ASSERT_EQ(central::migrate(pg), central::kLatestCentralSchema);
    expect_summaries_match(lab, made, "rebuilt");
    add_random_lots(a, "bench-a", rng, 10, 30, clock_a, made, 200);
    add_random_lots(b, "bench-b", rng, 10, 30, clock_b, made, 200);
    drain_interleaved(pg, {{"bench-a", &a}, {"bench-b", &b}}, rng, replays);
    expect_summaries_match(lab, made, "rebuilt, then kept");
}

// A whole lot's members are read from lab_lot_determination (each serial's
// latest determination, kept by its trigger); with a date range, from every
// determination in it. The two must agree on the same members: a range that
// holds every sweep gives the whole lot's statistics, member for member,
// retest for retest, after random retests, reviews and late arrivals on two
// stations sharing serials.
TEST(LabLotStatistics, AWholeLotReadByItsLatestDeterminationsEqualsOneReadFromEveryDetermination) {
    TwoStations t;
    auto [a, b, pg, lab] = t.parts();  // references
    std::mt19937 rng(11);
    long long clock_a = 0, clock_b = 3;
    MadeLots made;
    int replays = 0;
    add_random_lots(a, "bench-a", rng, 40, 30, clock_a, made, 200);
    add_random_lots(b, "bench-b", rng, 40, 30, clock_b, made, 200);
    drain_interleaved(pg, {{"bench-a", &a}, {"bench-b", &b}}, rng, replays);
    const std::vector<std::string> estimators = {"sine_fit", "reversal"};
    int retests = 0, members = 0;
    for (const auto& [lot, m] : made) {
        const auto whole = lab.lot_statistics(lot, estimators);
        const auto ranged = lab.lot_statistics(lot, estimators, {"2000-01-01T00:00:00Z", "2100-01-01T00:00:00Z"});
        SCOPED_TRACE(lot);
        EXPECT_EQ(whole.devices, ranged.devices);
        EXPECT_EQ(whole.judged, ranged.judged);
        EXPECT_EQ(whole.passed, ranged.passed);
        EXPECT_EQ(whole.limits_deg, ranged.limits_deg);
        EXPECT_EQ(whole.judging_estimator, ranged.judging_estimator);
        EXPECT_EQ(whole.unjudged, ranged.unjudged);
        ASSERT_EQ(whole.failures.size(), ranged.failures.size());
        for (std::size_t i = 0; i < whole.failures.size(); ++i) {
            EXPECT_EQ(whole.failures[i].serial, ranged.failures[i].serial);
            EXPECT_EQ(whole.failures[i].sweep_id, ranged.failures[i].sweep_id);
        }
        ASSERT_EQ(whole.undecided.size(), ranged.undecided.size());
        for (std::size_t i = 0; i < whole.undecided.size(); ++i) {
            EXPECT_EQ(whole.undecided[i].determination_id, ranged.undecided[i].determination_id);
            EXPECT_EQ(whole.undecided[i].state, ranged.undecided[i].state);
        }
        ASSERT_EQ(whole.retests.size(), ranged.retests.size());
        for (std::size_t i = 0; i < whole.retests.size(); ++i) {
            EXPECT_EQ(whole.retests[i].serial, ranged.retests[i].serial);
            EXPECT_EQ(whole.retests[i].used_sweep_id, ranged.retests[i].used_sweep_id);
            EXPECT_EQ(whole.retests[i].earlier_sweep_ids, ranged.retests[i].earlier_sweep_ids);
        }
        ASSERT_EQ(whole.estimators.size(), ranged.estimators.size());
        for (std::size_t i = 0; i < whole.estimators.size(); ++i) {
            EXPECT_EQ(whole.estimators[i].devices, ranged.estimators[i].devices);
            EXPECT_EQ(whole.estimators[i].mean_deg, ranged.estimators[i].mean_deg);
            EXPECT_EQ(whole.estimators[i].left_out, ranged.estimators[i].left_out);
        }
        EXPECT_EQ(whole.judged_values.mean_deg, ranged.judged_values.mean_deg);
        EXPECT_EQ(whole.judged_values.outliers.size(), ranged.judged_values.outliers.size());
        retests += static_cast<int>(whole.retests.size());
        members += whole.devices;
    }
    // The case is one with members replaced across the stations and retests to list.
    EXPECT_GT(members, 30);
    EXPECT_GT(retests, 10);
    // And a range that leaves sweeps out reads fewer members: the ranged read is no copy of the whole one.
    const auto& [lot, m] = *made.begin();
    const auto before = lab.lot_statistics(lot, estimators, {"", m.first_sweep_utc});
    EXPECT_LT(before.devices, lab.lot_statistics(lot, estimators).devices);
}
