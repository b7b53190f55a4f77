// The lab's lot summary (central schema 10, issue 34) on a real PostgreSQL
// fed the stations' real outbox batches: the lots list and a part's trend
// read it, and it equals a full recomputation from the members (each
// serial's latest determination on any station) after random retests on
// two stations sharing serials, batches of any size in any interleaving,
// batches applied twice (a replay after a kill between the lab's commit and
// the station's delete), decisions arriving after later ones of the other
// station, and after its rebuild by the migration.
#include <gtest/gtest.h>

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

}  // namespace

TEST(LabLotSummary, EqualsTheMembersRecomputedAfterRetestsReplaysAndLateArrivals) {
    PgServer server;
    TempDir dir;
    auto a = db::Store::open((dir / "a.db").string());
    auto b = db::Store::open((dir / "b.db").string());
    a.set_replication(server.conninfo());
    b.set_replication(server.conninfo());
    auto pg = central::Connection::open(server.conninfo(), 10);
    central::migrate(pg);
    central::Lab lab(pg);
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
    pg.exec("back to schema 9", "DELETE FROM tiltbench_schema WHERE version >= 10");
    ASSERT_EQ(central::migrate(pg), central::kLatestCentralSchema);
    expect_summaries_match(lab, made, "rebuilt");
    add_random_lots(a, "bench-a", rng, 10, 30, clock_a, made, 200);
    add_random_lots(b, "bench-b", rng, 10, 30, clock_b, made, 200);
    drain_interleaved(pg, {{"bench-a", &a}, {"bench-b", &b}}, rng, replays);
    expect_summaries_match(lab, made, "rebuilt, then kept");
}
