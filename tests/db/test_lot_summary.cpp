// The station's lot summary (schema 14, issue 34) on real SQLite files: the
// lots list and a part's trend read it, and it equals a full recomputation
// from the members after random histories of retests, reviews answered and
// undecided members, and after its rebuild by the migration.
#include <gtest/gtest.h>

#include "lot_summary_check.hpp"
#include "raw_db.hpp"
#include "temp_dir.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;

TEST(LotSummary, EqualsTheMembersRecomputedAfterRandomRetestsAndReviews) {
    for (const std::uint32_t seed : {1u, 2u, 3u}) {
        TempDir dir{"tiltbench-lot-summary"};
        const auto path = (dir / "s.db").string();
        auto s = db::Store::open(path);
        std::mt19937 rng(seed);
        long long clock = 0;
        MadeLots made;
        for (int round = 0; round < 4; ++round) {
            add_random_lots(s, "S1", rng, 25, 30, clock, made);
            expect_summaries_match(s, made, "seed " + std::to_string(seed) + ", round " + std::to_string(round));
            if (HasFailure()) return;
        }
    }
}

// A database of schema 13 with its history already in it: the migration
// builds the summary from the records, and the triggers keep it from there.
TEST(LotSummary, TheMigrationBuildsItFromTheRecords) {
    TempDir dir{"tiltbench-lot-summary"};
    const auto path = (dir / "s.db").string();
    std::mt19937 rng(11);
    long long clock = 0;
    MadeLots made;
    {
        auto s = db::Store::open(path);
        add_random_lots(s, "S1", rng, 60, 30, clock, made);
    }
    {
        RawDb raw(path);
        ASSERT_EQ(raw.exec("DROP TRIGGER lots_summary; DROP TRIGGER runs_lot_summary; DROP TRIGGER sweeps_lot_summary; "
                           "DROP TRIGGER determinations_lot_summary; DROP TABLE lot_summary; DROP TABLE lot_members; "
                           "DROP TABLE lot_tally; PRAGMA user_version = 13;"),
                  SQLITE_OK);
        ASSERT_EQ(raw.value("SELECT COUNT(*) FROM sqlite_schema WHERE name LIKE '%lot_summary%'"), "0");
    }
    auto s = db::Store::open(path);
    EXPECT_EQ(s.schema_version(), db::kLatestSchema);
    expect_summaries_match(s, made, "rebuilt");
    add_random_lots(s, "S1", rng, 30, 30, clock, made);
    expect_summaries_match(s, made, "rebuilt, then kept");
}

// The cases a running sum gets wrong: a member replaced by an undecided
// determination leaves the counts and the moments; equal values have no
// spread (and so no Cpk), exactly, after values that had one were replaced.
TEST(LotSummary, AReplacedMemberLeavesItAndEqualValuesHaveNoSpread) {
    TempDir dir{"tiltbench-lot-summary"};
    auto s = db::Store::open((dir / "s.db").string());
    const auto st = s.ensure_station("S1");
    db::RunInfo info;
    info.station_id = st;
    info.lot_id = s.ensure_lot("L-1", "MA-100");
    info.part_number = "MA-100";
    info.operator_name = "op";
    info.profile = "paper";
    const auto run = s.begin_run(info);
    std::vector<db::Determination> members;
    for (int i = 0; i < 4; ++i) {
        const auto dev = s.ensure_device("D" + std::to_string(i), "MA-100");
        const auto sweep = s.begin_sweep({run, dev, "ch" + std::to_string(i), 0, std::nullopt, ""});
        db::Determination d;
        d.device_id = dev;
        d.lot_id = info.lot_id;
        d.run_id = run;
        d.part_number = "MA-100";
        d.state = db::DeterminationState::pass;
        d.value_deg = 0.1 + 0.07 * i;
        d.limit_deg = 0.5;
        d.rule = "simple";
        d.estimator = "sine_fit";
        d.sweep_ids = {sweep};
        d.sweep_id = sweep;
        s.complete_sweeps({{sweep, {{"sine_fit", true, *d.value_deg, 0.01, "", 2.5, 1.0}}, std::nullopt}}, std::nullopt, "", {d});
        members.push_back(d);
    }
    auto trend = s.part_trend("MA-100");
    ASSERT_EQ(trend.size(), 1u);
    EXPECT_EQ(trend[0].judged, 4);
    ASSERT_TRUE(trend[0].stddev_deg);
    EXPECT_GT(*trend[0].stddev_deg, 0.05);
    // D3 judged again, under review: it is a member still, judged no longer.
    auto review = members[3];
    review.state = db::DeterminationState::review;
    s.add_determination(review);
    trend = s.part_trend("MA-100");
    EXPECT_EQ(trend[0].devices, 4);
    EXPECT_EQ(trend[0].judged, 3);
    EXPECT_NEAR(*trend[0].mean_deg, 0.1 + 0.07, 1e-12);
    EXPECT_EQ(s.lots()[0].judged, 3);
    // Every member judged again at one value: no spread, no Cpk.
    for (auto d : members) {
        d.value_deg = 0.3;
        s.add_determination(d);
    }
    trend = s.part_trend("MA-100");
    EXPECT_EQ(trend[0].judged, 4);
    EXPECT_EQ(trend[0].passed, 4);
    EXPECT_DOUBLE_EQ(*trend[0].mean_deg, 0.3);
    ASSERT_TRUE(trend[0].stddev_deg);
    EXPECT_EQ(*trend[0].stddev_deg, 0.0);
    EXPECT_FALSE(trend[0].cpk);
    EXPECT_FALSE(s.lot_statistics("L-1", {}).cpk);
}
