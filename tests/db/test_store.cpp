// The SQLite store on real files: schema and migrations, the sweep
// lifecycle, history and lot statistics, bad input, full disk, read-only.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <random>

#include <sqlite3.h>

#include "raw_db.hpp"
#include "small_disk.hpp"
#include "store_rows.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench::db;
using tiltbench::testing_support::offset_of;
using tiltbench::testing_support::RawDb;
namespace fs = std::filesystem;

namespace {

class StoreTest : public ::testing::Test {
protected:
    void SetUp() override {
        char tmpl[] = "/tmp/tiltbench-db-XXXXXX";
        ASSERT_NE(mkdtemp(tmpl), nullptr);
        dir_ = tmpl;
        path_ = (dir_ / "tiltbench.db").string();
    }
    void TearDown() override { fs::remove_all(dir_); }

    struct Bench {
        std::int64_t station, fixture, lot, run;
        std::vector<std::int64_t> devices, sweeps;
    };
    // A run's record: lot `lot_id` of ACC-100 on `station`.
    static RunInfo info(std::int64_t station, std::optional<std::int64_t> fixture, std::int64_t lot_id, const std::string& op,
                        const std::string& when, const std::string& config = "{}", const std::string& part = "ACC-100") {
        RunInfo r;
        r.station_id = station;
        r.fixture_id = fixture;
        r.lot_id = lot_id;
        r.part_number = part;
        r.operator_name = op;
        r.profile = "paper";
        r.config_json = config;
        r.software_version = "0.1.0";
        r.started_utc = when;
        return r;
    }
    // A run of `n` devices of lot L1 on station S1, started at `when`.
    Bench run_of(Store& s, int n, const std::string& when = "2026-12-01T10:00:00.000Z", const std::string& lot = "L1",
                 int first_serial = 0) {
        Bench b;
        b.station = s.ensure_station("S1");
        b.fixture = s.ensure_fixture(b.station, "plate A");
        b.lot = s.ensure_lot(lot, "ACC-100");
        b.run = s.begin_run(info(b.station, b.fixture, b.lot, "alice", when, R"({"profile":"paper"})"));
        for (int i = 0; i < n; ++i) {
            const auto d = s.ensure_device("SN" + std::to_string(first_serial + i), "ACC-100");
            b.devices.push_back(d);
            b.sweeps.push_back(s.begin_sweep({b.run, d, "ch" + std::to_string(i), 0, std::nullopt, when}));
        }
        return b;
    }
    void points(Store& s, const Bench& b, int count) {
        for (int seq = 0; seq < count; ++seq) {
            std::vector<PointRow> rows;
            for (auto sw : b.sweeps) rows.push_back({sw, seq, -110.0 + seq, -110.0 + seq, 0.01, 2.0, 0.002, 16, ""});
            s.add_points(rows);
        }
    }
    static std::vector<EstimateRow> estimates(double e) {
        return {{"sine_fit", true, e, 0.2, R"({"ok":true})", 2.09, 0.1},
                {"differential", true, e + 0.1, 2.0, "{}", std::nullopt, std::nullopt},
                {"reciprocal_differential", false, std::nullopt, std::nullopt, R"({"ok":false})", std::nullopt, std::nullopt}};
    }
    fs::path dir_;
    std::string path_;
};

template <class F>
std::string error_of(F&& f) {
    try {
        f();
    } catch (const StoreError& e) {
        return e.what();
    }
    return "(no error)";
}

}  // namespace

TEST_F(StoreTest, NewDatabaseIsAtTheLatestSchemaInWal) {
    auto s = Store::open(path_);
    EXPECT_EQ(s.schema_version(), kLatestSchema);
    EXPECT_EQ(s.integrity_check(), "ok");
    EXPECT_TRUE(fs::exists(path_ + "-wal"));
}

TEST_F(StoreTest, MigratesAVersion1DatabaseWithNothingLost) {
    std::int64_t sweep = 1;
    {
        auto old = Store::open(path_, {1});
        ASSERT_EQ(old.schema_version(), 1);
    }
    // What a version-1 station wrote, in version 1's own columns (today's
    // Store writes today's): a run of two sweeps, one completed with its
    // estimates and verdict, one still running; five points each.
    sqlite3* raw = nullptr;
    ASSERT_EQ(sqlite3_open(path_.c_str(), &raw), SQLITE_OK);
    std::string sql =
        "INSERT INTO stations VALUES (1, 'S1', '2026-12-01T00:00:00.000Z');"
        "INSERT INTO fixtures(id, station_id, name) VALUES (1, 1, 'plate A');"
        "INSERT INTO lots VALUES (1, 'L1', 'ACC-100', '2026-12-01T00:00:00.000Z');"
        "INSERT INTO devices VALUES (1, 'SN0', 1, 'ACC-100', '', '2026-12-01T00:00:00.000Z'),"
        "                           (2, 'SN1', 1, 'ACC-100', '', '2026-12-01T00:00:00.000Z');"
        "INSERT INTO runs VALUES (1, 1, 1, 'alice', 'paper', '{}', 'fnv1a64:0', '0.1.0', '2026-12-01T10:00:00.000Z');"
        "INSERT INTO sweeps(id, run_id, device_id, channel, status, started_utc) VALUES"
        "  (1, 1, 1, 'ch0', 'completed', '2026-12-01T10:00:00.000Z'), (2, 1, 2, 'ch1', 'running', '2026-12-01T10:00:00.000Z');"
        "INSERT INTO estimates VALUES (1, 'sine_fit', 1, 0.42, 0.2, '{}'), (1, 'differential', 1, 0.52, 2.0, '{}'),"
        "  (1, 'reciprocal_differential', 0, NULL, NULL, '{}');"
        "INSERT INTO verdicts VALUES (1, 1, 1.0, 'sine_fit', 0.42, '2026-12-01T10:30:00.000Z');";
    for (int sw = 1; sw <= 2; ++sw)
        for (int seq = 0; seq < 5; ++seq)
            sql += "INSERT INTO points VALUES (" + std::to_string(sw) + ", " + std::to_string(seq) +
                   ", -110, -110, 0.01, 2.0, 0.002, 16, '2026-12-01T10:00:00.000Z');";
    ASSERT_EQ(sqlite3_exec(raw, sql.c_str(), nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(raw);
    sqlite3_close(raw);
    {
        // Version 1 has no fixture offset history.
        auto old = Store::open(path_, {1});
        EXPECT_NE(error_of([&] { old.record_fixture_offset(offset_of(1, 0.1, 0.05, 1, 2)); }).find("no such table"), std::string::npos);
    }
    // That open marked sweep 2 interrupted; it was running when version 1 stopped.
    ASSERT_EQ(sqlite3_open(path_.c_str(), &raw), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(raw, "UPDATE sweeps SET status = 'running' WHERE id = 2", nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(raw);
    auto s = Store::open(path_);
    EXPECT_EQ(s.schema_version(), kLatestSchema);
    EXPECT_EQ(s.points(sweep).size(), 5u);
    EXPECT_FALSE(s.sweep(sweep).points_planned);  // not recorded before version 3
    EXPECT_EQ(s.sweep(sweep).points, 5);
    const auto h = s.device_history("SN0");
    ASSERT_EQ(h.size(), 1u);
    EXPECT_EQ(h[0].sweep.status, tiltbench::db::SweepStatus::completed);
    EXPECT_EQ(h[0].estimates.size(), 3u);
    ASSERT_TRUE(h[0].verdict);
    EXPECT_TRUE(h[0].verdict->pass);
    // The second sweep was left running: interrupted by the reopen.
    EXPECT_EQ(s.interrupted_at_open().size(), 1u);
    s.record_fixture_offset(offset_of(1, 0.12, 0.05, sweep, sweep + 1, "2026-12-03T00:00:00.000Z"));
    s.record_fixture_offset(offset_of(1, 0.15, 0.05, sweep, sweep + 1, "2026-12-04T00:00:00.000Z"));
    const auto drift = s.fixture_offsets(1);
    ASSERT_EQ(drift.size(), 2u);
    EXPECT_DOUBLE_EQ(drift[1].offset_deg, 0.15);
    EXPECT_EQ(drift[0].sweep_id, sweep);
    EXPECT_THROW(s.record_fixture_offset(offset_of(77, 0.1, 0.05, sweep, sweep)), NotFound);
    EXPECT_EQ(s.fixture_offsets(1).size(), 2u);  // the failed one left nothing
    EXPECT_EQ(s.integrity_check(), "ok");
}

TEST_F(StoreTest, RefusesADatabaseFromNewerSoftware) {
    { auto s = Store::open(path_); }
    sqlite3* raw = nullptr;
    ASSERT_EQ(sqlite3_open(path_.c_str(), &raw), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(raw, "PRAGMA user_version = 99", nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(raw);
    EXPECT_EQ(error_of([&] { Store::open(path_); }),
              "database " + path_ + " has schema 99, newer than this software (" + std::to_string(kLatestSchema) +
                  "): upgrade tiltbench");
}

TEST_F(StoreTest, SweepLifecycleAndHistoryNewestFirst) {
    auto s = Store::open(path_);
    const auto first = run_of(s, 3, "2026-12-01T10:00:00.000Z");
    points(s, first, 201);
    EXPECT_EQ(s.last_point_seq(first.sweeps[1]), 200);
    EXPECT_EQ(s.points(first.sweeps[2]).size(), 201u);
    for (std::size_t i = 0; i < 3; ++i)
        s.complete_sweep(first.sweeps[i], estimates(0.4 + 0.1 * i), Verdict{true, 1.0, "sine_fit", 0.4 + 0.1 * i});
    // SN0 again, a day later, with a failing verdict.
    const auto retest = s.begin_run(info(first.station, first.fixture, first.lot, "bob", "2026-12-02T09:00:00.000Z"));
    const auto again = s.begin_sweep({retest, first.devices[0], "ch0", 180, first.sweeps[0], "2026-12-02T09:00:00.000Z"});
    s.complete_sweep(again, estimates(1.7), Verdict{false, 1.0, "sine_fit", 1.7});

    auto h = s.device_history("SN0");
    ASSERT_EQ(h.size(), 2u);
    EXPECT_EQ(h[0].sweep.id, again);
    EXPECT_EQ(h[0].sweep.orientation_deg, 180);
    EXPECT_EQ(h[0].sweep.partner_sweep_id, first.sweeps[0]);
    EXPECT_EQ(h[0].sweep.operator_name, "bob");
    EXPECT_FALSE(h[0].verdict->pass);
    EXPECT_EQ(h[1].sweep.id, first.sweeps[0]);
    EXPECT_EQ(h[1].sweep.lot, "L1");
    EXPECT_EQ(h[1].sweep.part_number, "ACC-100");
    EXPECT_EQ(h[1].sweep.config_hash, text_hash(R"({"profile":"paper"})"));
    // Estimates come in estimator order: differential, reciprocal_differential, sine_fit.
    ASSERT_EQ(h[1].estimates.size(), 3u);
    EXPECT_EQ(h[1].estimates[0].estimator, "differential");
    EXPECT_TRUE(h[1].estimates[0].ok);
    EXPECT_EQ(h[1].estimates[1].estimator, "reciprocal_differential");
    EXPECT_FALSE(h[1].estimates[1].ok);  // could not run: kept as such, with no number
    EXPECT_FALSE(h[1].estimates[1].misalignment_deg);
    EXPECT_EQ(h[1].estimates[2].estimator, "sine_fit");
    EXPECT_DOUBLE_EQ(*h[1].estimates[2].misalignment_deg, 0.4);
    // Pagination.
    EXPECT_EQ(s.device_history("SN0", {1, 0}).front().sweep.id, again);
    EXPECT_EQ(s.device_history("SN0", {1, 1}).front().sweep.id, first.sweeps[0]);
    // A page's sweeps each with their own estimates, and only theirs (one statement for the page's estimates).
    const auto second = s.device_history("SN0", {1, 1});
    ASSERT_EQ(second.front().estimates.size(), 3u);
    EXPECT_DOUBLE_EQ(*second.front().estimates[2].misalignment_deg, 0.4);
    const auto newest = s.device_history("SN0", {1, 0});
    ASSERT_EQ(newest.front().estimates.size(), 3u);
    EXPECT_DOUBLE_EQ(*newest.front().estimates[2].misalignment_deg, 1.7);
    EXPECT_TRUE(s.device_history("SN0", {10, 2}).empty());
    EXPECT_THROW(s.device_history("SN-none"), NotFound);
}

TEST_F(StoreTest, RunningSweepsBecomeInterruptedAndResumeFromTheirLastPoint) {
    std::int64_t sweep = 0;
    {
        auto s = Store::open(path_);
        const auto b = run_of(s, 1);
        points(s, b, 37);
        sweep = b.sweeps[0];
    }  // the service "stops" mid-sweep
    auto s = Store::open(path_);
    ASSERT_EQ(s.interrupted_at_open(), std::vector<std::int64_t>{sweep});
    EXPECT_EQ(s.sweep(sweep).status, tiltbench::db::SweepStatus::interrupted);
    EXPECT_EQ(s.last_point_seq(sweep), 36);
    s.resume_sweep(sweep);
    EXPECT_EQ(s.sweep(sweep).status, tiltbench::db::SweepStatus::running);
    EXPECT_NE(error_of([&] { s.resume_sweep(sweep); }).find("only an interrupted sweep resumes"), std::string::npos);
}

TEST_F(StoreTest, InputsAreDataNeverSql) {
    auto s = Store::open(path_);
    const auto lot = s.ensure_lot("L'; DROP TABLE lots;--", "P\"1");
    for (const std::string& serial : {std::string("O'Brien; DELETE FROM devices;"), std::string("Ünïcødé-ᚠ-加速度計-🧭"),
                                     std::string("a\"b`c\\d%e_f")}) {
        const auto id = s.ensure_device(serial, "P\"1");
        EXPECT_EQ(*s.device_id(serial), id);
        const auto st = s.ensure_station("S1");
        const auto run = s.begin_run(info(st, std::nullopt, lot, "op", "", "{}", "P\"1"));
        s.begin_sweep({run, id, "ch0", 0, std::nullopt, ""});
        const auto h = s.device_history(serial);
        ASSERT_EQ(h.size(), 1u);
        EXPECT_EQ(h[0].sweep.serial, serial);  // stored exactly
        EXPECT_EQ(h[0].sweep.lot, "L'; DROP TABLE lots;--");
    }
    EXPECT_EQ(s.lots().size(), 1u);  // still there
    EXPECT_EQ(error_of([&] { s.ensure_device(std::string(10240, 'x'), "P\"1"); }),
              "serial is 10240 bytes long; at most 256");
    EXPECT_EQ(error_of([&] { s.ensure_device("bad\nserial", "P\"1"); }), "serial contains a control character (U+000A) at byte 3");
    EXPECT_EQ(error_of([&] { s.ensure_device("bad\xff", "P\"1"); }), "serial is not valid UTF-8 (byte 3)");
    EXPECT_EQ(error_of([&] { s.ensure_device("", "P\"1"); }), "serial is empty");
    EXPECT_EQ(error_of([&] { s.ensure_lot("L'; DROP TABLE lots;--", "OTHER"); }),
              "lot 'L'; DROP TABLE lots;--' is of part number 'P\"1', not 'OTHER'");
}

TEST_F(StoreTest, BadPointsAndSweepsAreRefusedAndNothingIsLost) {
    auto s = Store::open(path_);
    const auto b = run_of(s, 1);
    points(s, b, 3);
    PointRow nan{b.sweeps[0], 3, 0, std::numeric_limits<double>::quiet_NaN(), 0, 2, 0, 1, ""};
    EXPECT_EQ(error_of([&] { s.add_points({nan}); }), "point 3 of sweep 1: angle is not a finite number");
    PointRow dup{b.sweeps[0], 1, 0, 0, 0, 2, 0, 1, ""};
    EXPECT_NE(error_of([&] { s.add_points({dup}); }).find("insert point 1 of sweep 1: points are append-only: that point is committed already"),
              std::string::npos);
    PointRow zero{b.sweeps[0], 5, 0, 0, 0, 2, 0, 0, ""};
    EXPECT_EQ(error_of([&] { s.add_points({zero}); }), "point 5 of sweep 1: sample count 0 is below 1");
    EXPECT_NE(error_of([&] { s.begin_sweep({b.run, b.devices[0], "ch0", 45, std::nullopt, ""}); }).find("CHECK constraint failed"),
              std::string::npos);
    EXPECT_NE(error_of([&] { s.begin_sweep({b.run, 999, "ch0", 0, std::nullopt, ""}); }).find("FOREIGN KEY constraint failed"),
              std::string::npos);
    EXPECT_THROW(s.set_status(12345, SweepStatus::aborted), NotFound);
    EXPECT_EQ(s.points(b.sweeps[0]).size(), 3u);
    EXPECT_EQ(s.integrity_check(), "ok");
}

TEST_F(StoreTest, FullDiskIsAClearErrorAndTheDatabaseStaysConsistent) {
    auto s = Store::open(path_);
    const auto b = run_of(s, 1);
    points(s, b, 10);
    // Let the file grow no further.
    s.set_max_page_count(1);
    std::string err;
    int seq = 10;
    for (; seq < 100000 && err.empty(); ++seq) {
        err = error_of([&] { s.add_points({{b.sweeps[0], seq, 0, 0, 0, 2, 0, 1, std::string(200, 'x')}}); });
        if (err == "(no error)") err.clear();
    }
    EXPECT_NE(err.find("insert point"), std::string::npos) << err;
    EXPECT_NE(err.find("database or disk is full"), std::string::npos) << err;
    const int kept = s.last_point_seq(b.sweeps[0]);
    EXPECT_EQ(kept, seq - 2);  // every point before the failing one
    // A sweep whose estimates cannot be written is never completed.
    std::vector<EstimateRow> big = {{"sine_fit", true, 0.4, 0.2, std::string(100000, 'j'), std::nullopt, std::nullopt}};
    EXPECT_NE(error_of([&] { s.complete_sweep(b.sweeps[0], big, Verdict{true, 1, "sine_fit", 0.4}); }).find("full"),
              std::string::npos);
    EXPECT_NE(s.sweep(b.sweeps[0]).status, tiltbench::db::SweepStatus::completed);
    EXPECT_TRUE(s.device_history("SN0")[0].estimates.empty());
    EXPECT_EQ(s.integrity_check(), "ok");
    s.set_max_page_count(1 << 30);
    // Reopened, everything committed is there.
    s = Store::open(path_);
    EXPECT_EQ(s.last_point_seq(b.sweeps[0]), kept);
    EXPECT_EQ(s.integrity_check(), "ok");
}

// Issue 29: a start on a disk that is full to the last byte said "check the
// database (PRAGMA quick_check): disk I/O error", which reads as a damaged
// file (SQLite cannot make its 32 KiB -shm before it reads a page). Now it
// says "disk full" with the bytes free where the file is, is not Damaged,
// and once there is room the file opens with everything in it. A real full
// disk: a 2 MiB tmpfs of the test's own.
TEST_F(StoreTest, OpeningOnAFullDiskSaysDiskFullWithTheBytesFreeNotDamaged) {
    tiltbench::testing_support::SmallDisk disk(2 << 20);
    if (!disk) GTEST_SKIP() << disk.why_not();
    const std::string path = (disk / "t.db").string();
    {
        auto s = Store::open(path);
        points(s, run_of(s, 1), 40);
    }  // closed: checkpointed, no -wal or -shm left
    ASSERT_FALSE(fs::exists(path + "-shm"));
    disk.fill();
    ASSERT_EQ(disk.free_bytes(), 0u);
    try {
        Store::open(path);
        FAIL() << "opened on a full disk";
    } catch (const Damaged& e) {
        FAIL() << "a full disk taken for damage: " << e.what();
    } catch (const StoreError& e) {
        const std::string what = e.what();
        EXPECT_TRUE(e.disk_full()) << what;
        EXPECT_TRUE(e.is_storage_fault()) << what;
        EXPECT_NE(what.find("disk full: 0 bytes free on " + disk.path().string()), std::string::npos) << what;
        EXPECT_EQ(what.find("damaged"), std::string::npos) << what;
    }
    disk.free_up();
    auto s = Store::open(path);
    EXPECT_EQ(s.points(1).size(), 40u);
    EXPECT_EQ(s.integrity_check(), "ok");
}

// A write refused by the file's own limit (max_page_count) with room on the
// disk is "full" for the engine (kept, tried again), but no "disk full" is said.
TEST_F(StoreTest, AFullMaxPageCountIsFullButNotADiskFull) {
    auto s = Store::open(path_);
    const auto b = run_of(s, 1);
    s.set_max_page_count(1);
    try {
        for (int seq = 0; seq < 100000; ++seq) s.add_points({{b.sweeps[0], seq, 0, 0, 0, 2, 0, 1, std::string(200, 'x')}});
        FAIL() << "no limit";
    } catch (const StoreError& e) {
        EXPECT_TRUE(e.disk_full()) << e.what();
        EXPECT_EQ(std::string(e.what()).find("bytes free"), std::string::npos) << e.what();
    }
}

TEST_F(StoreTest, ReadOnlyDatabaseRefusesWritesClearly) {
    {
        auto s = Store::open(path_);
        points(s, run_of(s, 1), 4);
    }
    auto ro = Store::open(path_, {kLatestSchema, true});
    EXPECT_EQ(ro.points(1).size(), 4u);
    EXPECT_NE(error_of([&] { ro.add_points({{1, 9, 0, 0, 0, 2, 0, 1, ""}}); }).find("readonly database"), std::string::npos);
    EXPECT_NE(error_of([&] { ro.ensure_station("S2"); }).find("readonly"), std::string::npos);
    EXPECT_EQ(ro.points(1).size(), 4u);
    EXPECT_NE(error_of([&] { Store::open((dir_ / "missing" / "x.db").string(), {kLatestSchema, true}); }).find("open database "),
              std::string::npos);
}

// What the REST readers' answer cache rests on: a read-only connection's
// data_version moves when another connection commits, and only then; a read
// transaction sees one snapshot whatever is committed during it.
TEST_F(StoreTest, DataVersionMovesOnAnotherConnectionsCommitOnly) {
    auto w = Store::open(path_);
    const auto b = run_of(w, 1);
    OpenOptions o;
    o.read_only = true;
    o.check = false;
    o.one_thread = true;
    auto r = Store::open(path_, o);
    const auto v0 = r.data_version();
    EXPECT_EQ(r.data_version(), v0);
    EXPECT_EQ(r.device_history("SN0").size(), 1u);
    EXPECT_EQ(r.data_version(), v0);  // its own reads move nothing
    points(w, b, 1);
    const auto v1 = r.data_version();
    EXPECT_NE(v1, v0);
    std::size_t seen = 0;
    r.read_transaction("a snapshot", [&] {
        seen = r.device_history("SN0")[0].estimates.size();
        w.complete_sweep(b.sweeps[0], estimates(0.3), Verdict{true, 1.0, "sine_fit", 0.3});  // committed meanwhile
        EXPECT_EQ(r.device_history("SN0")[0].estimates.size(), seen);
    });
    EXPECT_EQ(seen, 0u);
    EXPECT_NE(r.data_version(), v1);
    const auto v = r.verdict(b.sweeps[0]);
    ASSERT_TRUE(v);
    EXPECT_TRUE(v->pass);
    EXPECT_EQ(v->estimator, "sine_fit");
    EXPECT_DOUBLE_EQ(*v->misalignment_deg, 0.3);
    EXPECT_FALSE(r.verdict(b.sweeps[0] + 999));  // no such sweep: no verdict
    const auto h = r.device_history("SN0");
    ASSERT_EQ(h[0].estimates.size(), 3u);
    ASSERT_TRUE(h[0].verdict);
    EXPECT_TRUE(h[0].verdict->pass);
}

// People (schema 9): a user once by name, never deleted; a token found by its
// hash while it lives (not revoked, not expired); failed sign-ins counted to
// a lockout that a new password or an enable lifts.
TEST_F(StoreTest, UsersAndTokens) {
    auto s = Store::open(path_);
    UserRow u;
    u.name = "olga";
    u.role = Role::engineer;
    u.password_hash = "$argon2id$v=19$m=65536,t=2,p=1$test";
    const auto id = s.add_user(u);
    EXPECT_THROW(s.add_user(u), StoreError);
    u.name = "a/b";
    EXPECT_THROW(s.add_user(u), StoreError);
    const auto olga = s.user("olga");
    ASSERT_TRUE(olga);
    EXPECT_EQ(olga->role, Role::engineer);
    EXPECT_TRUE(olga->pin_hash.empty());
    EXPECT_FALSE(s.user("nobody"));
    const std::string sha(64, 'a'), old_sha(64, 'b'), gone_sha(64, 'c');
    TokenRow t;
    t.user_id = id;
    t.token_sha256 = sha;
    const auto live = s.add_token(t);
    t.token_sha256 = old_sha;
    t.kind = TokenKind::session;
    t.expires_utc = "2026-01-01T00:00:00.000Z";
    s.add_token(t);
    t.token_sha256 = gone_sha;
    t.expires_utc = "";
    s.revoke_token(s.add_token(t));
    const auto found = s.token_user(sha, "2026-06-01T00:00:00.000Z");
    ASSERT_TRUE(found);
    EXPECT_EQ(found->first.name, "olga");
    EXPECT_EQ(found->second.id, live);
    EXPECT_FALSE(s.token_user(old_sha, "2026-06-01T00:00:00.000Z"));  // expired
    EXPECT_TRUE(s.token_user(old_sha, "2025-12-31T00:00:00.000Z"));   // before it expired
    EXPECT_FALSE(s.token_user(gone_sha, "2026-06-01T00:00:00.000Z"));  // revoked
    EXPECT_EQ(s.tokens_of(id).size(), 3u);
    // Five in a row lock; the count starts again after.
    for (int i = 1; i < 5; ++i) EXPECT_EQ(s.user_login_failed(id, 5, "2099-01-01T00:00:00.000Z"), i);
    EXPECT_TRUE(s.user("olga")->locked_until_utc.empty());
    EXPECT_EQ(s.user_login_failed(id, 5, "2099-01-01T00:00:00.000Z"), 5);
    EXPECT_EQ(s.user("olga")->locked_until_utc, "2099-01-01T00:00:00.000Z");
    EXPECT_EQ(s.user("olga")->failed_logins, 0);
    s.set_user_password(id, "$argon2id$new");
    EXPECT_TRUE(s.user("olga")->locked_until_utc.empty());
    s.set_user_disabled(id, true);
    EXPECT_TRUE(s.user("olga")->disabled);
    // Never deleted: the records name them.
    sqlite3* raw = nullptr;
    ASSERT_EQ(sqlite3_open(path_.c_str(), &raw), SQLITE_OK);
    EXPECT_NE(sqlite3_exec(raw, "DELETE FROM users", nullptr, nullptr, nullptr), SQLITE_OK);
    EXPECT_NE(std::string(sqlite3_errmsg(raw)).find("never deleted"), std::string::npos) << sqlite3_errmsg(raw);
    sqlite3_close(raw);
    EXPECT_TRUE(s.user("olga"));
}

// A history's sweep shows the device's latest determination (highest id)
// whose sweeps include it, as one statement a sweep found it before
// (kSweepDetermination's LIKE): held to that statement on a device with
// singles, pairs naming older sweeps, reviews and retests, page by page.
TEST_F(StoreTest, AHistorysDeterminationIsTheDevicesLatestThatUsesEachSweep) {
    auto s = Store::open(path_);
    std::mt19937 rng(5);
    std::vector<std::int64_t> swept;  // SN0's sweeps
    std::int64_t other_device = 0, other_sweep = 0;
    const DeterminationState states[] = {DeterminationState::pass, DeterminationState::fail, DeterminationState::pending,
                                         DeterminationState::review, DeterminationState::no_verdict};
    for (int k = 0; k < 40; ++k) {
        char when[40];
        std::snprintf(when, sizeof when, "2026-12-%02dT10:%02d:00.000Z", 1 + k / 20, k % 60);
        const auto b = run_of(s, 2, when);  // SN0 and SN1
        swept.push_back(b.sweeps[0]);
        other_device = b.devices[1];
        other_sweep = b.sweeps[1];
        s.complete_sweeps({{b.sweeps[0], estimates(0.3), std::nullopt}, {b.sweeps[1], estimates(0.4), std::nullopt}}, std::nullopt);
        for (int n = 0; n < static_cast<int>(rng() % 3); ++n) {  // 0, 1 or 2 determinations of SN0 this run
            Determination d;
            d.device_id = b.devices[0];
            d.lot_id = b.lot;
            d.run_id = b.run;
            d.part_number = "ACC-100";
            d.state = states[rng() % 5];
            d.estimator = "sine_fit";
            d.sweep_id = b.sweeps[0];
            const auto older = swept[rng() % swept.size()];
            d.sweep_ids = rng() % 2 && older != b.sweeps[0] ? std::vector<std::int64_t>{older, b.sweeps[0]} : std::vector<std::int64_t>{b.sweeps[0]};
            s.add_determination(d);
        }
        Determination o;  // SN1's, on its own sweep: never SN0's
        o.device_id = other_device;
        o.lot_id = b.lot;
        o.run_id = b.run;
        o.part_number = "ACC-100";
        o.state = DeterminationState::pass;
        o.estimator = "sine_fit";
        o.sweep_id = o.sweep_ids.emplace_back(other_sweep);
        s.add_determination(o);
    }
    RawDb raw(path_);
    int with = 0, without = 0;
    for (const Page page : {Page{7, 0}, Page{7, 7}, Page{7, 14}, Page{7, 21}, Page{7, 28}, Page{7, 35}, Page{100, 0}}) {
        const auto h = s.device_history("SN0", page);
        ASSERT_FALSE(h.empty());
        for (const auto& e : h) {
            const auto id = std::to_string(e.sweep.id);
            const auto want = raw.value("SELECT t.id || ' ' || t.state FROM determinations t WHERE t.device_id = " +
                                        std::to_string(e.sweep.device_id) + " AND (' ' || t.sweep_ids || ' ') LIKE ('% ' || " + id +
                                        " || ' %') ORDER BY t.id DESC LIMIT 1");
            SCOPED_TRACE("sweep " + id);
            if (want.empty()) {
                EXPECT_FALSE(e.determination);
                ++without;
            } else {
                ASSERT_TRUE(e.determination);
                EXPECT_EQ(std::to_string(e.determination->id) + " " + to_string(e.determination->state), want);
                ++with;
            }
        }
    }
    EXPECT_GT(with, 20);
    EXPECT_GT(without, 5);  // the case has sweeps no determination uses
}
