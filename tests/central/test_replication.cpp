// Replication of a station's SQLite to a real PostgreSQL of the test's own
// (PgServer): the outbox is filled in the committing transaction, batches
// go in PostgreSQL transactions and are deleted only after the commit, and
// after a crash between commit and delete, a server killed mid-stream
// (pg_ctl stop -m immediate), a network cut (TcpProxy) and a station name
// taken twice, every row is in PostgreSQL exactly once, value for value.
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <set>
#include <thread>

#include "pg_server.hpp"
#include "raw_db.hpp"
#include "replicate.hpp"
#include "station_history.hpp"
#include "tcp_proxy.hpp"
#include "temp_dir.hpp"
#include "tiltbench/central/central.hpp"
#include "tiltbench/central/replicator.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;
using central::Connection;
using central::Replicator;

namespace {

std::int64_t count(Connection& pg, const std::string& table) {
    return std::stoll(*pg.query("count " + table, "SELECT COUNT(*) FROM " + table).rows.at(0).at(0));
}

std::string read_text(const std::string& path) {
    std::ifstream in(path);
    return std::string(std::istreambuf_iterator<char>(in), {});
}

}  // namespace

// The one list of replicated tables, the station's schema and the lab
// database's agree: every station table is sent or named as not sent,
// every sent one queues its inserts, and the lab database has its columns
// in the same order and types, with the station first.
TEST(Replication, TheCentralSchemaHasEveryStationColumnAndEveryTableQueuesItsRows) {
    PgServer server;
    TempDir dir;
    const auto path = (dir / "station.db").string();
    { db::Store::open(path); }
    auto pg = Connection::open(server.conninfo(), 10);
    EXPECT_EQ(central::migrate(pg), central::kLatestCentralSchema);
    EXPECT_EQ(central::migrate(pg), central::kLatestCentralSchema);  // again: nothing to do
    RawDb raw(path);
    std::set<std::string> sent;
    for (const auto& t : db::replicated_tables()) sent.insert(t.name);
    // Not sent: the station's own bookkeeping, and its people's credentials (hashes stay on the station);
    // its events to the factory and its publishers' places (schema 13: each station hands its own over);
    // its lots' summary (schema 14: the lab keeps its own, lab-wide, from the records).
    const std::set<std::string> not_sent = {"lot_latest", "outbox", "replication", "users", "user_tokens", "chain_pending",
                                            "events", "publish_cursors", "dead_letters", "lot_summary", "lot_members",
                                            "lot_tally"};
    sqlite3_stmt* st = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(raw.db, "SELECT name FROM sqlite_schema WHERE type = 'table' AND name NOT LIKE 'sqlite_%'", -1, &st,
                                 nullptr),
              SQLITE_OK);
    while (sqlite3_step(st) == SQLITE_ROW) {
        const std::string name = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
        EXPECT_TRUE(sent.count(name) || not_sent.count(name)) << name << " is neither replicated nor named as not sent";
    }
    sqlite3_finalize(st);
    for (const auto& t : db::replicated_tables()) {
        EXPECT_EQ(raw.value("SELECT COUNT(*) FROM sqlite_schema WHERE type = 'trigger' AND tbl_name = '" + t.name +
                            "' AND sql LIKE '%AFTER INSERT%INSERT INTO outbox%'"),
                  "1")
            << t.name;
        std::string local;
        sqlite3_stmt* c = nullptr;
        sqlite3_prepare_v2(raw.db, ("SELECT name, type FROM pragma_table_info('" + t.name + "') ORDER BY cid").c_str(), -1, &c, nullptr);
        while (sqlite3_step(c) == SQLITE_ROW) {
            const std::string type = reinterpret_cast<const char*>(sqlite3_column_text(c, 1));
            local += std::string(reinterpret_cast<const char*>(sqlite3_column_text(c, 0))) + ":" +
                     (type == "INTEGER" ? "bigint" : type == "REAL" ? "double precision" : type == "TEXT" ? "text" : type.empty() ? "text" : type) + " ";  // untyped (chain.k2: an integer or a text): text
        }
        sqlite3_finalize(c);
        std::string lab;
        for (const auto& row : pg.query("columns of " + t.name,
                                        "SELECT column_name, data_type FROM information_schema.columns WHERE table_name = $1 "
                                        "AND column_name NOT IN ('station', 'lab_id') ORDER BY ordinal_position",
                                        {t.name})
                                   .rows)
            lab += *row[0] + ":" + *row[1] + " ";
        EXPECT_EQ(lab, local) << t.name;
        const auto first = pg.query("first column of " + t.name,
                                    "SELECT column_name FROM information_schema.columns WHERE table_name = $1 AND ordinal_position = 1",
                                    {t.name});
        EXPECT_EQ(first.rows.at(0).at(0), "station") << t.name;
    }
}

// A station made before version 7 with its history; replication turned on
// queues all of it, the triggers queue what follows, and the lab database
// ends with every row once. A batch PostgreSQL committed whose entries the
// station had not deleted yet (killed in between) is sent again on the next
// start and still kept once. Turned off, the outbox empties and stays empty.
TEST(Replication, EveryRowArrivesOnceIncludingTheHistoryBeforeAndABatchSentTwice) {
    PgServer server;
    TempDir dir;
    const auto path = (dir / "station.db").string();
    {
        // The history of a station before it replicates (replication off: nothing queued). It was
        // written at schema 6, before the outbox, until schema 9: this code writes schema 9's columns
        // (runs.started_by, audit.user_name), so no older schema. A file of schema 4 with its records
        // migrating through 7 and on is test_store's (tests/db/data/schema4-pair.sql).
        auto s = db::Store::open(path);
        add_history(s, "bench-a", {4, 3, 7, 1});
    }
    auto s = db::Store::open(path);
    EXPECT_EQ(s.schema_version(), db::kLatestSchema);
    EXPECT_EQ(outbox_rows(path), 0);  // off until a config names a lab database
    add_history(s, "bench-a", {1, 3, 7, 2});
    EXPECT_EQ(outbox_rows(path), 0);
    s.set_replication(server.conninfo());
    const auto queued = outbox_rows(path);
    EXPECT_GT(queued, 5 * 3 * 7);  // every point of five runs, and the rest
    s.set_replication(server.conninfo());
    EXPECT_EQ(outbox_rows(path), queued);  // the same target again: nothing queued twice
    add_history(s, "bench-a", {2, 3, 7, 3});
    EXPECT_GT(outbox_rows(path), queued);

    {
        Replicator r(replicator_settings(server.conninfo(), "bench-a", path));
        r.start();
        ASSERT_TRUE(drained(r, path)) << r.status().last_error;
        EXPECT_EQ(outbox_rows(path), 0);
        EXPECT_TRUE(r.status().connected);
        EXPECT_EQ(r.status().failures, 0);
    }
    auto pg = Connection::open(server.conninfo(), 10);
    expect_replicated(path, pg, "bench-a");
    EXPECT_EQ(count(pg, "points"), 7 * 3 * 7);

    // Killed between PostgreSQL's commit and the station's delete: the batch is
    // in PostgreSQL and still in the outbox.
    add_history(s, "bench-a", {2, 3, 7, 4});
    const auto batch = s.outbox_batch(1000000);
    ASSERT_GT(batch.rows(), 0u);
    central::apply(pg, "bench-a", batch);
    EXPECT_EQ(count(pg, "points"), 9 * 3 * 7);
    EXPECT_GT(outbox_rows(path), 0);
    {
        Replicator r(replicator_settings(server.conninfo(), "bench-a", path));
        r.start();
        ASSERT_TRUE(drained(r, path)) << r.status().last_error;
    }
    expect_replicated(path, pg, "bench-a");
    EXPECT_EQ(count(pg, "points"), 9 * 3 * 7);

    // A sweep's status, changed after it was sent, arrives as changed.
    const auto sweeps_before = count(pg, "sweeps");
    const auto open_sweep = s.begin_sweep({1, 1, "ch9", 0, std::nullopt, ""});
    s.set_status(open_sweep, db::SweepStatus::aborted, "the operator aborted the run");
    {
        Replicator r(replicator_settings(server.conninfo(), "bench-a", path));
        r.start();
        ASSERT_TRUE(drained(r, path)) << r.status().last_error;
    }
    EXPECT_EQ(count(pg, "sweeps"), sweeps_before + 1);
    EXPECT_EQ(pg.query("status", "SELECT status, reason FROM sweeps WHERE station = 'bench-a' AND id = $1", {std::to_string(open_sweep)})
                  .rows.at(0),
              (std::vector<std::optional<std::string>>{"aborted", "the operator aborted the run"}));

    s.set_replication("");
    EXPECT_EQ(s.replication_target(), "");
    add_history(s, "bench-a", {1, 1, 2, 5});
    EXPECT_EQ(outbox_rows(path), 0);
    // On again, for another lab database: all of it is queued for that one.
    s.set_replication(server.conninfo("other"));
    EXPECT_GT(outbox_rows(path), 10 * 3 * 7);
}

// PostgreSQL killed mid-stream (no checkpoint, as a crash) while a station
// keeps committing: the station's commits go on (nothing waits on the lab
// database), the backlog grows and says so, and once PostgreSQL is back
// every row is there once.
TEST(Replication, APostgresqlKilledMidStreamLosesNothingAndHoldsNoCommitUp) {
    PgServer server;
    TempDir dir;
    const auto path = (dir / "station.db").string();
    auto s = db::Store::open(path);
    s.set_replication(server.conninfo());
    Replicator r(replicator_settings(server.conninfo(), "bench-a", path));
    r.start();
    add_history(s, "bench-a", {3, 3, 20, 1});
    server.stop("immediate");
    // The station commits three more runs with the lab database gone.
    add_history(s, "bench-a", {3, 3, 20, 2});
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const auto down = r.status();
    EXPECT_GT(down.backlog_rows, 0);
    EXPECT_TRUE(down.oldest_age_s.has_value());
    EXPECT_FALSE(down.connected);
    EXPECT_GT(down.failures, 0);
    EXPECT_NE(down.last_error.find("PostgreSQL at"), std::string::npos) << down.last_error;
    server.start();
    ASSERT_TRUE(drained(r, path)) << r.status().last_error;
    auto pg = Connection::open(server.conninfo(), 10);
    expect_replicated(path, pg, "bench-a");
    EXPECT_EQ(count(pg, "points"), 6 * 3 * 20);
}

// The network cut under a connection (nothing answers, nothing closes): the
// statement under way ends at its deadline, the replicator retries, and
// once the line is back every row is there once.
TEST(Replication, ANetworkCutEndsAtTheDeadlineAndTheRowsFollowOnceItIsBack) {
    PgServer server;
    TcpProxy proxy(server.port());
    TempDir dir;
    const auto path = (dir / "station.db").string();
    const auto via = "host=127.0.0.1 port=" + std::to_string(proxy.port()) + " dbname=lab user=postgres";
    auto s = db::Store::open(path);
    s.set_replication(via);
    Replicator r(replicator_settings(via, "bench-a", path));
    r.start();
    add_history(s, "bench-a", {2, 3, 20, 1});
    ASSERT_TRUE(drained(r, path)) << r.status().last_error;
    proxy.cut();
    add_history(s, "bench-a", {4, 3, 20, 2});
    // Each statement and each new connection gives up after timeout_s (2 s): within 6 s a failure shows.
    std::string error;
    for (int i = 0; i < 600 && error.empty(); ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        error = r.status().last_error;
    }
    EXPECT_FALSE(error.empty());
    EXPECT_GT(r.status().backlog_rows, 0);
    proxy.restore();
    ASSERT_TRUE(drained(r, path)) << r.status().last_error;
    auto pg = Connection::open(server.conninfo(), 10);
    expect_replicated(path, pg, "bench-a");
    EXPECT_EQ(count(pg, "points"), 6 * 3 * 20);
    EXPECT_GT(proxy.connections(), 1);  // it connected again
}

// The worst cut: the session that was writing a batch lives on at the
// server (it never learns that the client went), idle in its transaction,
// holding the locks of the rows it wrote, so the next connection's batch
// waits on them. The replicator's session limits make the server end it,
// and the batch goes through.
TEST(Replication, ABatchLeftOpenAtTheServerByACutDoesNotHoldTheNextOneUp) {
    PgServer server;
    TcpProxy proxy(server.port());
    TempDir dir;
    const auto path = (dir / "station.db").string();
    const auto via = "host=127.0.0.1 port=" + std::to_string(proxy.port()) + " dbname=lab user=postgres";
    auto s = db::Store::open(path);
    s.set_replication(via);
    add_history(s, "bench-a", {4, 3, 2500, 1});  // 30,000 points: one batch takes a while
    auto pg = Connection::open(server.conninfo(), 10);
    auto sets = replicator_settings(via, "bench-a", path);
    sets.batch_entries = 1000000;  // all of it in one transaction
    // The batch's transaction is held at its audit rows (after every point)
    // by a lock of the test's, so the cut lands inside it, not after its
    // COMMIT: waiting for "a transaction is open" raced with the short ones
    // (the migration's, the claim's), and a cut after them left no session
    // in a transaction for the server to end.
    ASSERT_EQ(tiltbench::central::migrate(pg), tiltbench::central::kLatestCentralSchema);
    auto locker = Connection::open(server.conninfo(), 10);
    locker.exec("hold the audit table", "BEGIN");
    locker.exec("hold the audit table", "LOCK TABLE audit IN SHARE MODE");
    Replicator r(sets);
    r.start();
    const std::string waiting =
        "SELECT COUNT(*) FROM pg_stat_activity WHERE datname = 'lab' AND wait_event_type = 'Lock' AND query LIKE 'INSERT INTO \"audit\"%'";
    bool in_batch = false;
    for (int i = 0; i < 4000 && !in_batch; ++i) {
        in_batch = *pg.query("the replicator's batch waiting", waiting).rows.at(0).at(0) == "1";
        if (!in_batch) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    ASSERT_TRUE(in_batch);
    proxy.cut();
    locker.exec("let the batch go on, its client gone", "COMMIT");
    proxy.restore(/*close_held=*/false);
    ASSERT_TRUE(drained(r, path)) << r.status().last_error;
    EXPECT_GT(r.status().failures, 0);  // the cut was felt
    expect_replicated(path, pg, "bench-a");
    EXPECT_EQ(count(pg, "points"), 4 * 3 * 2500);
    // The session the cut left was ended by the server, not by the proxy.
    EXPECT_EQ(*pg.query("sessions idle in transaction",
                        "SELECT COUNT(*) FROM pg_stat_activity WHERE datname = 'lab' AND state = 'idle in transaction'")
                   .rows.at(0).at(0),
              "0");
    EXPECT_NE(read_text(server.log()).find("terminating connection due to idle-in-transaction timeout"), std::string::npos);
}

// Two stations' databases under one station name: the second is refused
// with the name and both database ids, and nothing of it is taken for the
// first one's; under its own name it is sent beside the first.
TEST(Replication, ASecondStationUnderATakenNameIsRefusedAndNothingOfItMixesIn) {
    PgServer server;
    TempDir dir;
    const auto a = (dir / "a.db").string(), b = (dir / "b.db").string();
    auto sa = db::Store::open(a);
    auto sb = db::Store::open(b);
    sa.set_replication(server.conninfo());
    sb.set_replication(server.conninfo());
    add_history(sa, "station-1", {2, 2, 5, 1});
    add_history(sb, "station-1", {3, 2, 5, 2});
    {
        Replicator ra(replicator_settings(server.conninfo(), "station-1", a));
        ra.start();
        ASSERT_TRUE(drained(ra, a)) << ra.status().last_error;
    }
    {
        Replicator rb(replicator_settings(server.conninfo(), "station-1", b));
        rb.start();
        std::string error;
        for (int i = 0; i < 1000 && error.empty(); ++i) {
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
            error = rb.status().last_error;
        }
        EXPECT_NE(error.find("the station name \"station-1\" is taken"), std::string::npos) << error;
        EXPECT_NE(error.find(sb.database_id()), std::string::npos) << error;
        EXPECT_NE(error.find(sa.database_id()), std::string::npos) << error;
        EXPECT_GT(rb.status().backlog_rows, 0);  // kept on the station
    }
    auto pg = Connection::open(server.conninfo(), 10);
    expect_replicated(a, pg, "station-1");
    {
        Replicator rb(replicator_settings(server.conninfo(), "station-2", b));
        rb.start();
        ASSERT_TRUE(drained(rb, b)) << rb.status().last_error;
    }
    expect_replicated(b, pg, "station-2");
    expect_replicated(a, pg, "station-1");
}

// A batch whose value is not of its column's declared type (SQLite keeps
// what it is given) is refused whole, naming the station, the table, the
// column and the value; nothing of it is kept, and the good batch after it
// arrives.
TEST(Replication, AValueNotOfItsColumnsTypeIsRefusedNamingItAndNothingOfTheBatchIsKept) {
    PgServer server;
    TempDir dir;
    const auto path = (dir / "station.db").string();
    auto s = db::Store::open(path);
    s.set_replication(server.conninfo());
    add_history(s, "bench-a", {1, 2, 3, 4});
    auto pg = Connection::open(server.conninfo(), 10);
    central::migrate(pg);
    auto batch = s.outbox_batch(1000000);
    auto bad = batch;
    bool changed = false;
    for (auto& t : bad.tables)
        if (t.spec->name == "points")
            for (std::size_t c = 0; c < t.columns.size(); ++c)
                if (t.columns[c] == "samples") {
                    t.rows.back()[c] = "12 counts";
                    changed = true;
                    break;
                }
    ASSERT_TRUE(changed);
    try {
        central::apply(pg, "bench-a", bad);
        ADD_FAILURE() << "no error";
    } catch (const central::PgError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("station bench-a: points."), std::string::npos) << what;
        EXPECT_NE(what.find("holds '12 counts', not the integer its schema declares"), std::string::npos) << what;
    }
    EXPECT_EQ(count(pg, "runs"), 0);
    EXPECT_EQ(count(pg, "points"), 0);
    central::apply(pg, "bench-a", batch);
    s.outbox_sent(batch.last_seq);
    expect_replicated(path, pg, "bench-a");
}
