// Records a quality engineer can sign (issue 12), on real SQLite files: a run
// owns its lot, the schema-3 migration, append-only history, robust lot
// statistics against the spec, the lists and their cursors, exports, audit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "raw_db.hpp"
#include "temp_dir.hpp"
#include "store_rows.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench::db;
using tiltbench::testing_support::offset_of;
using tiltbench::testing_support::RawDb;
using tiltbench::testing_support::TempDir;

namespace {

template <class F>
std::string error_of(F&& f) {
    try {
        f();
    } catch (const StoreError& e) {
        return e.what();
    }
    return "(no error)";
}

// A station that runs sweeps, one device each or several, judged by sine_fit.
struct Lab {
    TempDir dir{"tiltbench-records"};
    std::string path = (dir / "t.db").string();
    Store s = Store::open(path);
    std::int64_t station = s.ensure_station("S1");
    std::int64_t fixture = s.ensure_fixture(station, "plate A");

    struct Run {
        std::int64_t id = 0;
        std::vector<std::int64_t> sweeps;
    };
    // A completed run of `serials` in `lot` whose sine_fit E are `e`, each judged against `limit` (none: not judged).
    Run run(const std::vector<std::string>& serials, const std::string& lot, const std::vector<double>& e,
            const std::string& when, std::optional<double> limit = 1.0, const std::string& op = "alice",
            const std::string& part = "MA-100", const std::string& station_name = "S1") {
        RunInfo info;
        info.station_id = s.ensure_station(station_name);
        info.fixture_id = fixture;
        info.lot_id = s.ensure_lot(lot, part);
        info.part_number = part;
        info.operator_name = op;
        info.profile = "paper";
        info.software_version = "0.1.0";
        info.started_utc = when;
        info.judged = limit.has_value();
        Run r;
        r.id = s.begin_run(info);
        for (std::size_t i = 0; i < serials.size(); ++i) {
            const auto dev = s.ensure_device(serials[i], part);
            const auto sw = s.begin_sweep({r.id, dev, "ch" + std::to_string(i), 0, std::nullopt, when});
            s.add_points({{sw, 0, -110, -110, 0.01, 2.0, 0.002, 16, when}});
            std::vector<EstimateRow> est = {
                {"sine_fit", true, e[i], 0.01, R"({"crb_deg":0.01})", 2.0 + 0.01 * static_cast<double>(i), 0.1},
                {"differential", true, e[i] + 0.05, 0.5, "{}", std::nullopt, std::nullopt}};
            std::optional<Verdict> v;
            if (limit) v = Verdict{std::fabs(e[i]) <= *limit, *limit, "sine_fit", e[i]};
            // The device's determination, as the engine makes one of a single sweep (schema 8).
            Determination d;
            d.device_id = dev;
            d.lot_id = info.lot_id;
            d.run_id = r.id;
            d.part_number = part;
            d.kind = DeterminationKind::single;
            d.state = !limit ? DeterminationState::no_verdict : v->pass ? DeterminationState::pass : DeterminationState::fail;
            if (!limit) d.reason = "swept without a verdict";
            d.value_deg = e[i];
            d.u_deg = 0.01;
            d.expanded_u_deg = 0.02;
            d.limit_deg = limit;
            d.rule = limit ? "simple" : "none";
            d.estimator = "sine_fit";
            d.sweep_ids = {sw};
            d.sweep_id = sw;
            s.complete_sweeps({{sw, est, v}}, std::nullopt, when, {d});
            r.sweeps.push_back(sw);
        }
        return r;
    }
};

std::vector<std::string> serials(const std::string& prefix, int n) {
    std::vector<std::string> v;
    for (int i = 1; i <= n; ++i) v.push_back(prefix + (i < 10 ? "00" : "0") + std::to_string(i));
    return v;
}

const EstimatorStatistics& stats_of(const LotStatistics& s, const std::string& name) {
    for (const auto& e : s.estimators)
        if (e.estimator == name) return e;
    throw std::runtime_error("no statistics of " + name);
}

std::string read_file(const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

}  // namespace

// The defect this schema fixes: a retest under another lot moved the device
// and its whole history there. Now the retest is a run of its own lot and
// nothing about the past runs changes.
TEST(Records, ARetestUnderAnotherLotChangesNothingPast) {
    Lab lab;
    const auto a = serials("A", 8);
    const std::vector<double> e = {0.30, 0.35, 0.28, 0.33, 0.31, 0.29, 1.80, 0.34};
    const auto first = lab.run(a, "L-A", e, "2026-12-01T10:00:00.000Z");
    lab.run(serials("B", 8), "L-B", e, "2026-12-02T10:00:00.000Z");
    const auto typo = lab.run({"A001"}, "L-TYPO", {0.31}, "2026-12-03T10:00:00.000Z");

    const auto h = lab.s.device_history("A001");
    ASSERT_EQ(h.size(), 2u);
    EXPECT_EQ(h[0].sweep.run_id, typo.id);
    EXPECT_EQ(h[0].sweep.lot, "L-TYPO");
    EXPECT_EQ(h[1].sweep.run_id, first.id);
    EXPECT_EQ(h[1].sweep.lot, "L-A");  // run 1 still reads lot L-A
    EXPECT_EQ(lab.s.run(first.id).lot, "L-A");
    EXPECT_EQ(lab.s.lot_statistics("L-A", {"sine_fit"}).devices, 8);  // not 7
    EXPECT_EQ(lab.s.lot_statistics("L-TYPO", {"sine_fit"}).devices, 1);
    const auto lots = lab.s.lots();
    ASSERT_EQ(lots.size(), 3u);
    for (const auto& l : lots) EXPECT_EQ(l.devices, l.name == "L-TYPO" ? 1 : 8) << l.name;
    // A lot with no completed sweep has no statistics: null, not zeros.
    lab.s.ensure_lot("L-EMPTY", "MA-100");
    const auto empty = lab.s.lot_statistics("L-EMPTY", {"sine_fit"});
    EXPECT_EQ(empty.devices, 0);
    EXPECT_FALSE(stats_of(empty, "sine_fit").mean_deg);
    EXPECT_FALSE(stats_of(empty, "sine_fit").stddev_deg);
    EXPECT_FALSE(empty.yield);
    EXPECT_FALSE(empty.cpk);
    EXPECT_THROW(lab.s.lot_statistics("L-NONE", {"sine_fit"}), NotFound);
}

// A version-3 database made by the code before schema 4 (tests/db/data): the
// migration keeps every point, estimate and verdict, gives each run the lot
// most of its devices had, and from then on history is append-only.
TEST(Records, MigratesASchema3DatabaseMadeByThePreviousCode) {
    TempDir dir{"tiltbench-migrate"};
    const std::string path = (dir / "v3.db").string();
    {
        RawDb raw(path);
        ASSERT_EQ(raw.exec(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/tests/db/data/schema3-retest.sql")), SQLITE_OK)
            << raw.error();
        ASSERT_EQ(raw.value("PRAGMA user_version"), "3");
        ASSERT_EQ(raw.value("SELECT l.name FROM devices d JOIN lots l ON l.id = d.lot_id WHERE d.serial = 'A001'"), "L-TYPO");
    }
    std::string counts_before;
    {
        RawDb raw(path);
        counts_before = raw.value("SELECT (SELECT COUNT(*) FROM points) || ' ' || (SELECT COUNT(*) FROM estimates) || ' ' || "
                                  "(SELECT COUNT(*) FROM verdicts) || ' ' || (SELECT COUNT(*) FROM sweeps)");
        EXPECT_EQ(counts_before, "342 30 6 6");
    }
    auto s = Store::open(path);
    EXPECT_EQ(s.schema_version(), kLatestSchema);
    EXPECT_EQ(s.integrity_check(), "ok");
    {
        RawDb raw(path);
        EXPECT_EQ(raw.value("SELECT (SELECT COUNT(*) FROM points) || ' ' || (SELECT COUNT(*) FROM estimates) || ' ' || "
                            "(SELECT COUNT(*) FROM verdicts) || ' ' || (SELECT COUNT(*) FROM sweeps)"),
                  counts_before);
        EXPECT_EQ(raw.value("SELECT COUNT(*) FROM pragma_table_info('devices') WHERE name = 'lot_id'"), "0");
    }
    // Run 1 (A001 A002 A003 in L-A) keeps L-A although the retest moved A001; run 3 is L-TYPO.
    EXPECT_EQ(s.run(1).lot, "L-A");
    EXPECT_EQ(s.run(1).operator_name, "alice");
    EXPECT_EQ(s.run(1).part_number, "MA-100");
    EXPECT_EQ(s.run(2).lot, "L-B");
    EXPECT_EQ(s.run(3).lot, "L-TYPO");
    const auto h = s.device_history("A001");
    ASSERT_EQ(h.size(), 2u);
    EXPECT_EQ(h[0].sweep.lot, "L-TYPO");
    EXPECT_EQ(h[1].sweep.lot, "L-A");
    EXPECT_EQ(h[1].estimates.size(), 5u);
    ASSERT_TRUE(h[1].verdict);
    // A and B moved out of the result JSON into their columns.
    for (const auto& e : h[1].estimates)
        if (e.estimator == "sine_fit") {
            ASSERT_TRUE(e.offset_v);
            EXPECT_NEAR(*e.offset_v, 2.09, 0.01);
            EXPECT_NEAR(*e.sensitivity_v_per_g, 0.1, 0.002);
        }
    const auto la = s.lot_statistics("L-A", {"sine_fit"});
    EXPECT_EQ(la.devices, 3);
    EXPECT_EQ(la.judged, 3);
    EXPECT_EQ(s.lot_statistics("L-TYPO", {"sine_fit"}).devices, 1);
    // Migrated history is append-only too.
    RawDb raw(path);
    EXPECT_NE(raw.exec("DELETE FROM points WHERE sweep_id = 1"), SQLITE_OK);
    EXPECT_NE(raw.error().find("append-only"), std::string::npos) << raw.error();
}

// A version-4 database made by the code before schema 5 (tests/db/data): a
// reversal pair stored one fixture offset per device. The migration keeps
// them all, with their runs filled in and their pair test NULL (never made);
// the latest stays the fixture's current one; estimates and verdicts are kept,
// not assessed (informative NULL, no flags, no offset applied).
TEST(Records, MigratesASchema4PairMadeByThePreviousCode) {
    TempDir dir{"tiltbench-migrate4"};
    const std::string path = (dir / "v4.db").string();
    const std::string counts = "SELECT (SELECT COUNT(*) FROM points) || ' ' || (SELECT COUNT(*) FROM estimates) || ' ' || "
                               "(SELECT COUNT(*) FROM verdicts) || ' ' || (SELECT COUNT(*) FROM fixture_offsets)";
    {
        RawDb raw(path);
        ASSERT_EQ(raw.exec(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/tests/db/data/schema4-pair.sql")), SQLITE_OK)
            << raw.error();
        ASSERT_EQ(raw.value("PRAGMA user_version"), "4");
        EXPECT_EQ(raw.value(counts), "228 22 4 2");
    }
    auto s = Store::open(path);
    EXPECT_EQ(s.schema_version(), kLatestSchema);
    EXPECT_EQ(s.integrity_check(), "ok");
    {
        RawDb raw(path);
        EXPECT_EQ(raw.value(counts), "228 22 4 2");
    }
    const auto offsets = s.fixture_offsets(1);
    ASSERT_EQ(offsets.size(), 2u);
    for (const auto& o : offsets) {
        EXPECT_EQ(o.run_id, std::optional<std::int64_t>(2));
        EXPECT_EQ(o.partner_run_id, std::optional<std::int64_t>(1));
        EXPECT_EQ(o.devices, 1);
        EXPECT_FALSE(o.consistent);
        EXPECT_FALSE(o.chi2);
    }
    EXPECT_NEAR(offsets[0].offset_deg, 0.0778755, 1e-6);
    const auto current = s.current_fixture_offset(1);
    ASSERT_TRUE(current);
    EXPECT_EQ(current->id, offsets[1].id);
    const auto h = s.device_history("A001");
    ASSERT_EQ(h.size(), 2u);
    ASSERT_EQ(h[0].estimates.size(), 6u);  // the five methods and reversal
    for (const auto& e : h[0].estimates) {
        EXPECT_FALSE(e.informative) << e.estimator;
        EXPECT_EQ(e.flags, "");
        EXPECT_FALSE(e.fixture_offset_id);
    }
    ASSERT_TRUE(h[0].verdict);
    EXPECT_EQ(h[0].verdict->estimator, "sine_fit");  // as schema 4 judged it: kept
    EXPECT_EQ(h[0].verdict->reason, "");
    // Still append-only, the fixture offsets' trigger put back.
    RawDb raw(path);
    EXPECT_NE(raw.exec("UPDATE fixture_offsets SET offset_deg = 0"), SQLITE_OK);
    EXPECT_NE(raw.error().find("append-only"), std::string::npos) << raw.error();
}

// Points, estimates, verdicts, fixture offsets, the audit log and runs refuse
// UPDATE and DELETE from any connection; a sweep's identity never changes and
// a completed sweep is final; a sweep is analysed once.
TEST(Records, HistoryIsAppendOnlyForEveryConnection) {
    Lab lab;
    const auto r = lab.run({"A001", "A002"}, "L-A", {0.3, 0.4}, "2026-12-01T10:00:00.000Z");
    lab.s.record_fixture_offset(offset_of(lab.fixture, 0.1, 0.01, r.sweeps[0], r.sweeps[1]));
    AuditEntry a;
    a.client = "127.0.0.1:5000";
    a.action = "POST /api/v1/sweeps";
    lab.s.add_audit(a);
    // A sweep still running (sweep 3), whose status may move on but not what it is.
    RunInfo info;
    info.station_id = lab.station;
    info.lot_id = lab.s.lot_id("L-A");
    info.part_number = "MA-100";
    const auto open_run = lab.s.begin_run(info);
    ASSERT_EQ(lab.s.begin_sweep({open_run, *lab.s.device_id("A002"), "ch0", 0, std::nullopt, ""}), 3);
    RawDb raw(lab.path);
    const std::vector<std::pair<std::string, std::string>> refused = {
        {"UPDATE points SET output_v = 0", "points are append-only"},
        {"DELETE FROM points", "points are append-only"},
        {"UPDATE estimates SET misalignment_deg = 0", "estimates are append-only"},
        {"DELETE FROM estimates", "estimates are append-only"},
        {"UPDATE verdicts SET pass = 1", "verdicts are append-only"},
        {"DELETE FROM verdicts", "verdicts are append-only"},
        {"UPDATE fixture_offsets SET offset_deg = 0", "fixture offsets are append-only"},
        {"DELETE FROM fixture_offsets", "fixture offsets are append-only"},
        {"UPDATE audit SET outcome = 'refused'", "the audit log is append-only"},
        {"DELETE FROM audit", "the audit log is append-only"},
        {"UPDATE runs SET operator = 'mallory'", "a run never changes once begun"},
        {"UPDATE runs SET lot_id = NULL", "a run never changes once begun"},
        {"DELETE FROM runs", "a run is never deleted"},
        {"UPDATE sweeps SET device_id = 2 WHERE id = 1", "a completed sweep is final"},
        {"UPDATE sweeps SET device_id = 1 WHERE id = 3", "sweep's run, device, slot"},  // running
        {"UPDATE sweeps SET orientation_deg = 180 WHERE id = 3", "sweep's run, device, slot"},
        {"UPDATE sweeps SET status = 'failed' WHERE id = 1", "a completed sweep is final"},
        {"DELETE FROM sweeps", "a sweep is never deleted"},
        {"INSERT OR REPLACE INTO verdicts(sweep_id, pass, limit_deg, estimator, misalignment_deg, decided_utc) "
         "VALUES (1, 1, 5.0, 'sine_fit', 0.3, 'x')", "verdicts are append-only"},
        {"INSERT OR REPLACE INTO estimates(sweep_id, estimator, ok, result_json) VALUES (1, 'sine_fit', 0, '{}')",
         "estimates are append-only"},
        {"REPLACE INTO points VALUES (1, 0, 0, 0, 0, 9.9, 0, 1, 'x', 20.0, 40.0)", "points are append-only"},
        {"INSERT OR REPLACE INTO audit(id, time_utc, action, outcome) VALUES (1, 'x', 'y', 'ok')", "the audit log is append-only"},
        {"INSERT OR REPLACE INTO runs(id, station_id, config_json, config_hash, software_version, started_utc) "
         "VALUES (1, 1, '{}', 'h', 'v', 'x')",
         "a run never changes once begun"},
        {"INSERT OR REPLACE INTO sweeps(id, run_id, device_id, channel, status, started_utc) VALUES (1, 1, 1, 'c', 'running', 'x')",
         "a sweep is never replaced"},
        {"INSERT OR REPLACE INTO fixture_offsets(id, fixture_id, offset_deg, uncertainty_deg, measured_utc) "
         "VALUES (1, 1, 9, 9, 'x')",
         "fixture offsets are append-only"},
    };
    for (const auto& [sql, said] : refused) {
        EXPECT_NE(raw.exec(sql), SQLITE_OK) << sql;
        EXPECT_NE(raw.error().find(said), std::string::npos) << sql << ": " << raw.error();
    }
    EXPECT_EQ(raw.value("SELECT COUNT(*) FROM points"), "2");
    EXPECT_EQ(raw.value("SELECT output_v FROM points WHERE sweep_id = 1"), "2.0");
    EXPECT_EQ(raw.value("SELECT limit_deg FROM verdicts WHERE sweep_id = 1"), "1.0");
    EXPECT_EQ(raw.exec("UPDATE sweeps SET status = 'aborted', reason = 'by hand' WHERE id = 3"), SQLITE_OK) << raw.error();
    EXPECT_EQ(raw.value("SELECT operator FROM runs"), "alice");
    // The store's own calls: a second analysis and a status change of a completed sweep are refused.
    EXPECT_NE(error_of([&] { lab.s.complete_sweep(r.sweeps[0], {}, std::nullopt); }).find("is analysed already"),
              std::string::npos);
    EXPECT_NE(error_of([&] { lab.s.set_status(r.sweeps[0], SweepStatus::aborted); }).find("a completed sweep is final"),
              std::string::npos);
    EXPECT_EQ(lab.s.sweep(r.sweeps[0]).status, SweepStatus::completed);
    EXPECT_EQ(lab.s.estimates(r.sweeps[0]).size(), 2u);
    EXPECT_EQ(lab.s.integrity_check(), "ok");
}

// The issue's lot: A007 at 1.80 deg among seven near 0.32 deg. k sigma of a
// deviation that includes the outlier cannot flag it in a lot of 8; the
// modified z-score on the median and MAD does.
TEST(Records, RobustOutliersSpecFailuresCpkAndRetests) {
    Lab lab;
    const auto a = serials("A", 8);
    const std::vector<double> e = {0.30, 0.35, 0.28, 0.33, 0.31, 0.29, 1.80, 0.34};
    lab.run(a, "L-A", e, "2026-12-01T10:00:00.000Z", 1.0);
    const auto st = lab.s.lot_statistics("L-A", {"sine_fit", "differential", "harmonic_fit"});
    const auto& sf = stats_of(st, "sine_fit");
    ASSERT_EQ(sf.devices, 8);
    // By hand: median 0.32, |E - median| = .02 .03 .04 .01 .01 .03 1.48 .02, MAD = 0.025.
    EXPECT_NEAR(*sf.median_deg, 0.32, 1e-12);
    EXPECT_NEAR(*sf.mad_deg, 0.025, 1e-12);
    ASSERT_EQ(sf.outliers.size(), 1u);
    EXPECT_EQ(sf.outliers[0].serial, "A007");
    // z = (x - median) / sqrt(s^2 + u^2), s = MAD / 0.6745, u its own (sine_fit's 0.01 here).
    const double s_sf = 0.025 / 0.6745;
    EXPECT_NEAR(sf.outliers[0].z, (1.80 - 0.32) / std::sqrt(s_sf * s_sf + 0.01 * 0.01), 1e-9);
    EXPECT_EQ(sf.outliers[0].u_deg, 0.01);
    // What the old rule saw: A007 within 3 sd of the mean (the sd includes it).
    EXPECT_LT(std::fabs(1.80 - *sf.mean_deg), 3 * *sf.stddev_deg);
    // differential's values are uncertain by 0.5 deg each: its 1.48 deg from the median is within 3.5 of its own
    // u and the spread (z = 1.48 / sqrt(s^2 + 0.25) = 2.95), so it is not called an outlier of the process.
    const auto& df = stats_of(st, "differential");
    EXPECT_TRUE(df.outliers.empty());
    EXPECT_NEAR(1.48 / std::sqrt(std::pow(*df.mad_deg / 0.6745, 2) + 0.25), 2.95, 0.01);
    EXPECT_EQ(stats_of(st, "harmonic_fit").devices, 0);  // never ran: nulls
    EXPECT_FALSE(stats_of(st, "harmonic_fit").median_deg);
    // Against the spec (|E| <= 1.0 by sine_fit): A007 fails, listed by serial.
    EXPECT_EQ(st.judging_estimator, "sine_fit");
    ASSERT_TRUE(st.limit_deg);
    EXPECT_EQ(*st.limit_deg, 1.0);
    EXPECT_EQ(st.judged, 8);
    EXPECT_EQ(st.passed, 7);
    EXPECT_NEAR(*st.yield, 7.0 / 8, 1e-12);
    ASSERT_EQ(st.failures.size(), 1u);
    EXPECT_EQ(st.failures[0].serial, "A007");
    EXPECT_NEAR(*st.failures[0].misalignment_deg, 1.80, 1e-12);
    // Cpk = (L - |mean|) / (3 sd) over the judged devices' E, by hand.
    double mean = 0, ss = 0;
    for (double x : e) mean += x / 8;
    for (double x : e) ss += (x - mean) * (x - mean);
    EXPECT_NEAR(*st.cpk, (1.0 - std::fabs(mean)) / (3 * std::sqrt(ss / 7)), 1e-12);
    EXPECT_TRUE(st.retests.empty());

    // A007 retested in the same lot: its latest counts, the first is listed as a retest.
    const auto again = lab.run({"A007"}, "L-A", {0.32}, "2026-12-02T10:00:00.000Z", 1.0, "bob");
    const auto st2 = lab.s.lot_statistics("L-A", {"sine_fit"});
    EXPECT_EQ(st2.devices, 8);
    EXPECT_TRUE(stats_of(st2, "sine_fit").outliers.empty());
    EXPECT_EQ(st2.passed, 8);
    ASSERT_EQ(st2.retests.size(), 1u);
    EXPECT_EQ(st2.retests[0].serial, "A007");
    EXPECT_EQ(st2.retests[0].used_sweep_id, again.sweeps[0]);
    EXPECT_EQ(st2.retests[0].earlier_sweep_ids.size(), 1u);
    // Within a range before the retest, the first sweep counts again.
    EXPECT_EQ(lab.s.lot_statistics("L-A", {"sine_fit"}, {"", "2026-12-01T23:59:59.999Z"}).passed, 7);
}

TEST(Records, RobustOutliersWhenMostValuesAreEqualAndMixedLimits) {
    Lab lab;
    // Five equal, one off: MAD = 0, the mean absolute deviation stands in.
    lab.run(serials("C", 6), "L-C", {0.5, 0.5, 0.5, 0.5, 0.5, 0.9}, "2026-12-01T10:00:00.000Z", 1.0);
    const auto st = lab.s.lot_statistics("L-C", {"sine_fit"});
    const auto& sf = stats_of(st, "sine_fit");
    EXPECT_EQ(*sf.mad_deg, 0.0);
    ASSERT_EQ(sf.outliers.size(), 1u);
    EXPECT_EQ(sf.outliers[0].serial, "C006");
    EXPECT_NEAR(sf.outliers[0].z, 0.4 / std::sqrt(std::pow(1.253314 * 0.4 / 6, 2) + 0.01 * 0.01), 1e-9);
    // Three devices, one far off: too few to call anything an outlier.
    lab.run(serials("G", 3), "L-G", {0.39, 0.42, 1.26}, "2026-12-01T10:30:00.000Z", 2.0);
    const auto g = lab.s.lot_statistics("L-G", {"sine_fit"});
    EXPECT_TRUE(stats_of(g, "sine_fit").outliers.empty());
    EXPECT_NEAR(*stats_of(g, "sine_fit").mad_deg, 0.03, 1e-12);
    // All equal: nothing is an outlier, Cpk has no spread to speak of.
    lab.run(serials("D", 4), "L-D", {0.2, 0.2, 0.2, 0.2}, "2026-12-01T11:00:00.000Z", 1.0);
    const auto d = lab.s.lot_statistics("L-D", {"sine_fit"});
    EXPECT_TRUE(stats_of(d, "sine_fit").outliers.empty());
    EXPECT_FALSE(d.cpk);
    // Two limits in one lot (the config changed between runs): both shown, no single limit, no Cpk.
    lab.run({"E001", "E002"}, "L-E", {0.2, 0.3}, "2026-12-01T12:00:00.000Z", 1.0);
    lab.run({"E003", "E004"}, "L-E", {0.2, 0.3}, "2026-12-01T13:00:00.000Z", 0.5);
    const auto mixed = lab.s.lot_statistics("L-E", {"sine_fit"});
    EXPECT_EQ(mixed.limits_deg, (std::vector<double>{0.5, 1.0}));
    EXPECT_FALSE(mixed.limit_deg);
    EXPECT_FALSE(mixed.cpk);
    EXPECT_EQ(mixed.judged, 4);
    // Not judged (started with "verdict": false): members, listed as unjudged, no yield.
    lab.run({"F001", "F002"}, "L-F", {0.2, 0.3}, "2026-12-01T14:00:00.000Z", std::nullopt, "alice", "NEW-PART");
    const auto f = lab.s.lot_statistics("L-F", {"sine_fit"});
    EXPECT_EQ(f.devices, 2);
    EXPECT_EQ(f.unjudged, (std::vector<std::string>{"F001", "F002"}));
    EXPECT_FALSE(f.yield);
    EXPECT_FALSE(lab.s.run(1).judged == false);
    EXPECT_FALSE(lab.s.runs({}).front().judged);
}

TEST(Records, RunsListFiltersAndItsCursorPagesThroughEveryRunOnce) {
    Lab lab;
    for (int i = 0; i < 25; ++i) {
        const std::string day = std::string("2026-12-") + (i + 1 < 10 ? "0" : "") + std::to_string(i + 1) + "T10:00:00.000Z";
        lab.run({"P" + std::to_string(i), "Q" + std::to_string(i % 3)}, i >= 20 ? "L-200" : i % 2 ? "L-ODD" : "L-EVEN",
                {0.1, 0.2}, day, 1.0, i % 5 ? "alice" : "bob", i < 20 ? "MA-100" : "MA-200", i < 10 ? "S1" : "S2");
    }
    std::vector<std::int64_t> seen;
    RunFilter f;
    f.limit = 7;
    for (;;) {
        const auto page = lab.s.runs(f);
        for (const auto& r : page) seen.push_back(r.id);
        if (static_cast<std::int64_t>(page.size()) < f.limit) break;
        f.before_id = page.back().id;
    }
    ASSERT_EQ(seen.size(), 25u);
    EXPECT_TRUE(std::is_sorted(seen.rbegin(), seen.rend()));  // newest first, none twice
    EXPECT_EQ(std::adjacent_find(seen.begin(), seen.end()), seen.end());
    const auto count = [&](RunFilter q) {
        q.limit = 1000;
        return lab.s.runs(q).size();
    };
    RunFilter q;
    q.lot = "L-ODD";
    EXPECT_EQ(count(q), 10u);
    q = {};
    q.device = "Q1";
    EXPECT_EQ(count(q), 8u);
    q = {};
    q.part_number = "MA-200";
    EXPECT_EQ(count(q), 5u);
    q = {};
    q.station = "S2";
    EXPECT_EQ(count(q), 15u);
    q = {};
    q.range = {"2026-12-05", "2026-12-07T99"};
    EXPECT_EQ(count(q), 3u);
    q = {};
    q.state = "completed";
    EXPECT_EQ(count(q), 25u);
    q.state = "aborted";
    EXPECT_EQ(count(q), 0u);
    q = {};
    q.lot = "L-ODD";
    q.device = "Q1";
    q.station = "S2";
    EXPECT_EQ(count(q), 2u);  // by hand: i odd, i % 3 == 1, 10 <= i < 20: 13 and 19
    const auto one = lab.s.runs({}).front();
    EXPECT_EQ(one.lot, "L-200");
    EXPECT_EQ(one.part_number, "MA-200");
    EXPECT_EQ(one.state, "completed");
    ASSERT_EQ(one.sweeps.size(), 2u);
    EXPECT_EQ(one.sweeps[0].serial, "P24");
    ASSERT_TRUE(one.sweeps[0].verdict);
    EXPECT_TRUE(one.sweeps[0].verdict->pass);
}

TEST(Records, DevicesByPrefixLotsWithYieldPartTrendAndExports) {
    Lab lab;
    lab.run({"A001", "A002", "A003"}, "L-1", {0.2, 0.3, 1.5}, "2026-12-01T10:00:00.000Z");
    lab.run({"A004", "B001"}, "L-2", {0.2, 0.4}, "2026-12-03T10:00:00.000Z");
    lab.run({"Ünï-1"}, "L-3", {0.2}, "2026-12-05T10:00:00.000Z", 1.0, "alice", "MA-200");
    auto devs = lab.s.devices("A00", "", 50);
    ASSERT_EQ(devs.size(), 4u);
    EXPECT_EQ(devs[0].serial, "A001");
    EXPECT_EQ(devs[2].last_lot, "L-1");
    EXPECT_EQ(devs[2].last_pass, false);
    EXPECT_EQ(devs[0].sweeps, 1);
    EXPECT_EQ(lab.s.devices("A00", "A002", 50).size(), 2u);  // the cursor
    EXPECT_EQ(lab.s.devices("", "", 2).size(), 2u);
    EXPECT_EQ(lab.s.devices("Ünï", "", 50).size(), 1u);
    EXPECT_TRUE(lab.s.devices("Z", "", 50).empty());
    EXPECT_TRUE(lab.s.devices("%", "", 50).empty());  // no LIKE: a prefix is a prefix

    auto lots = lab.s.lots();
    ASSERT_EQ(lots.size(), 3u);
    EXPECT_EQ(lots[0].name, "L-3");  // latest activity first
    const auto& l1 = lots[2];
    EXPECT_EQ(l1.name, "L-1");
    EXPECT_EQ(l1.devices, 3);
    EXPECT_EQ(l1.judged, 3);
    EXPECT_EQ(l1.passed, 2);
    EXPECT_NEAR(*l1.yield, 2.0 / 3, 1e-12);
    EXPECT_EQ(l1.first_utc, "2026-12-01T10:00:00.000Z");
    LotFilter lf;
    lf.part_number = "MA-100";
    EXPECT_EQ(lab.s.lots(lf).size(), 2u);
    lf = {};
    lf.range = {"2026-12-02", ""};
    EXPECT_EQ(lab.s.lots(lf).size(), 2u);

    const auto trend = lab.s.part_trend("MA-100");
    ASSERT_EQ(trend.size(), 2u);
    EXPECT_EQ(trend[0].lot, "L-1");  // time order
    EXPECT_EQ(trend[1].lot, "L-2");
    EXPECT_NEAR(*trend[0].mean_deg, (0.2 + 0.3 + 1.5) / 3, 1e-12);
    EXPECT_NEAR(*trend[0].yield, 2.0 / 3, 1e-12);
    EXPECT_EQ(trend[0].estimator, "sine_fit");
    ASSERT_TRUE(trend[1].cpk);
    EXPECT_NEAR(*trend[1].cpk, (1.0 - 0.3) / (3 * std::sqrt(0.02)), 1e-9);
    EXPECT_TRUE(lab.s.part_trend("NOPE").empty());

    const auto rows = lab.s.lot_devices("L-1");
    ASSERT_EQ(rows.size(), 3u);
    EXPECT_EQ(rows[2].serial, "A003");
    EXPECT_EQ(rows[2].estimator, "sine_fit");
    EXPECT_NEAR(*rows[2].misalignment_deg, 1.5, 1e-12);
    EXPECT_NEAR(*rows[2].offset_v, 2.02, 1e-12);
    EXPECT_NEAR(*rows[2].sensitivity_v_per_g, 0.1, 1e-12);
    EXPECT_FALSE(rows[2].verdict->pass);
    EXPECT_EQ(rows[2].operator_name, "alice");
    EXPECT_EQ(rows[2].station, "S1");
    const auto diff = lab.s.lot_devices("L-1", "differential");
    EXPECT_NEAR(*diff[0].misalignment_deg, 0.25, 1e-12);
    EXPECT_NEAR(*diff[0].offset_v, 2.0, 1e-12);  // A and B from the sine fit
    EXPECT_THROW(lab.s.lot_devices("L-9"), NotFound);
}

TEST(Records, TheAuditLogKeepsEveryEntryNewestFirst) {
    Lab lab;
    for (int i = 0; i < 5; ++i) {
        AuditEntry a;
        a.time_utc = "2026-12-0" + std::to_string(i + 1) + "T10:00:00.000Z";
        a.client = "127.0.0.1:" + std::to_string(40000 + i);
        a.action = "POST /api/v1/sweeps/3/pause";
        a.run_id = i % 2 ? std::optional<std::int64_t>(3) : std::nullopt;
        a.outcome = i == 4 ? "refused" : "ok";
        a.status = i == 4 ? 409 : 200;
        a.reason = i == 4 ? "run 3 is not in progress" : "";
        a.detail_json = R"({"action":"pause"})";
        lab.s.add_audit(a);
    }
    auto all = lab.s.audit();
    ASSERT_EQ(all.size(), 5u);
    EXPECT_EQ(all[0].outcome, "refused");
    EXPECT_EQ(all[0].reason, "run 3 is not in progress");
    EXPECT_EQ(all[0].client, "127.0.0.1:40004");
    AuditFilter f;
    f.run_id = 3;
    EXPECT_EQ(lab.s.audit(f).size(), 2u);
    f = {};
    f.range = {"2026-12-02", "2026-12-03T99"};
    EXPECT_EQ(lab.s.audit(f).size(), 2u);
    f = {};
    f.before_id = all[1].id;
    f.limit = 2;
    const auto page = lab.s.audit(f);
    ASSERT_EQ(page.size(), 2u);
    EXPECT_EQ(page[0].id, all[2].id);
    AuditEntry bad;
    bad.action = "x";
    bad.outcome = "maybe";
    EXPECT_NE(error_of([&] { lab.s.add_audit(bad); }).find("is not ok, refused or failed"), std::string::npos);
    EXPECT_EQ(lab.s.audit().size(), 5u);
}

TEST(Records, ARunRecordsItsInstrumentsAndRefusesBadOnes) {
    Lab lab;
    RunInfo info;
    info.station_id = lab.station;
    info.lot_id = lab.s.ensure_lot("L-1", "MA-100");
    info.part_number = "MA-100";
    info.git_commit = "0123456789ab";
    info.inclinometer = {"WitMotion WT901C-485", "WT-42", "2027-06-30"};
    info.fixture = {"Oriental Motor AZM46", "AZ-7", ""};
    info.calibration_override = "";
    const auto id = lab.s.begin_run(info);
    const auto r = lab.s.run(id);
    EXPECT_EQ(r.git_commit, "0123456789ab");
    EXPECT_EQ(r.inclinometer.serial, "WT-42");
    EXPECT_EQ(r.inclinometer.calibration_due, "2027-06-30");
    EXPECT_EQ(r.fixture_instrument.model, "Oriental Motor AZM46");
    EXPECT_EQ(r.fixture, "");  // no fixture row given
    info.inclinometer.calibration_due = "30/06/2027";
    EXPECT_EQ(error_of([&] { lab.s.begin_run(info); }), "inclinometer calibration due date '30/06/2027' is not a date (YYYY-MM-DD)");
    info.inclinometer.calibration_due = "";
    info.part_number = "";
    EXPECT_EQ(error_of([&] { lab.s.begin_run(info); }), "part number is empty");
    EXPECT_EQ(lab.s.runs({}).size(), 1u);
}

// lot_latest (what membership and the lots list read) is kept by a trigger
// as sweeps complete: a sweep started earlier but completed later (resumed
// after an interruption) does not displace a later one; it always equals the
// window query over the sweeps, and a range gives the same answer.
TEST(Records, EachDevicesLatestSweepInALotIsKeptRightWhateverOrderSweepsComplete) {
    Lab lab;
    RunInfo info;
    info.station_id = lab.station;
    info.lot_id = lab.s.ensure_lot("L-A", "MA-100");
    info.part_number = "MA-100";
    info.started_utc = "2026-12-01T10:00:00.000Z";
    const auto early = lab.s.begin_run(info);
    const auto dev = lab.s.ensure_device("A001", "MA-100");
    const auto early_sweep = lab.s.begin_sweep({early, dev, "ch0", 0, std::nullopt, info.started_utc});
    const auto later = lab.run({"A001", "A002"}, "L-A", {0.5, 0.6}, "2026-12-02T10:00:00.000Z");
    Determination d;
    d.device_id = dev;
    d.lot_id = info.lot_id;
    d.run_id = early;
    d.part_number = "MA-100";
    d.state = DeterminationState::pass;
    d.value_deg = 0.1;
    d.u_deg = 0.01;
    d.limit_deg = 1.0;
    d.estimator = "sine_fit";
    d.sweep_ids = {early_sweep};
    d.sweep_id = early_sweep;
    lab.s.complete_sweeps({{early_sweep, {{"sine_fit", true, 0.1, 0.01, "{}", 2.0, 0.1}}, Verdict{true, 1.0, "sine_fit", 0.1}}},
                          std::nullopt, "", {d});
    // A lot's member is the device's latest determination, the one decided last: here the early-started sweep's,
    // completed after the later one (a run resumed after the other); it supersedes the other.
    auto st = lab.s.lot_statistics("L-A", {"sine_fit"});
    EXPECT_EQ(st.devices, 2);
    ASSERT_EQ(st.retests.size(), 1u);
    EXPECT_EQ(st.retests[0].used_sweep_id, early_sweep);
    EXPECT_EQ(st.retests[0].earlier_sweep_ids, std::vector<std::int64_t>{later.sweeps[0]});
    EXPECT_EQ(lab.s.device_determinations("A001").front().supersedes, lab.s.device_determinations("A001").back().id);
    const auto ranged = lab.s.lot_statistics("L-A", {"sine_fit"}, {"2026-01-01", "2027-01-01"});
    EXPECT_EQ(ranged.retests[0].used_sweep_id, early_sweep);
    EXPECT_NEAR(*stats_of(ranged, "sine_fit").mean_deg, *stats_of(st, "sine_fit").mean_deg, 1e-15);
    lab.run({"A002"}, "L-B", {0.2}, "2026-12-03T10:00:00.000Z");
    RawDb raw(lab.path);
    const std::string window =
        "SELECT group_concat(lot_id || ':' || device_id || ':' || id, ' ') FROM (SELECT r.lot_id, s.device_id, s.id, "
        "ROW_NUMBER() OVER (PARTITION BY r.lot_id, s.device_id ORDER BY s.started_utc DESC, s.id DESC) AS k "
        "FROM runs r JOIN sweeps s ON s.run_id = r.id WHERE s.status = 'completed' ORDER BY r.lot_id, s.device_id) WHERE k = 1";
    const std::string kept =
        "SELECT group_concat(lot_id || ':' || device_id || ':' || sweep_id, ' ') FROM (SELECT * FROM lot_latest ORDER BY lot_id, device_id)";
    EXPECT_EQ(raw.value(kept), raw.value(window));
    EXPECT_EQ(raw.value(kept), "1:1:2 1:2:3 2:2:4");
}
