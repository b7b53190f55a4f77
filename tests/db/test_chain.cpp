// The tamper-evident trail (schema 11): a station's history made through the
// Store is intact; a byte changed in any one table of a copy (its triggers
// off, as a person with the sqlite3 shell could) is found and named; a row
// deleted, a row slipped in without a link and a link changed are found; a
// row another connection writes with the triggers on is chained at the
// Store's next write.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <algorithm>
#include <sstream>

#include "raw_db.hpp"
#include "station_history.hpp"
#include "temp_dir.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using tiltbench::testing_support::RawDb;
using tiltbench::testing_support::TempDir;
namespace fs = std::filesystem;

namespace {

// A station's history in every chained table (add_history: runs, sweeps,
// points, estimates, verdicts, determinations, audit, a campaign, a
// fixture offset), a signature and a certificate.
std::string made_history(const TempDir& dir) {
    const auto path = (dir / "station.db").string();
    auto s = db::Store::open(path);
    testing_support::add_history(s, "bench-a", {3, 2, 5, 7, "L-1", "MA-100"});
    db::SignatureRow g;
    g.record_kind = "determination";
    g.record_key = "1";
    g.user_name = "emil";
    g.printed_name = "Emil Example";
    g.role = "engineer";
    g.meaning = db::SignatureMeaning::approved;
    g.record_sha256 = std::string(64, 'e');
    s.add_signature(g);
    s.issue_certificate(1, "bench-a", "emil");
    return path;
}

db::ChainReport verify(const std::string& path) {
    db::OpenOptions o;
    o.read_only = true;
    return db::Store::open(path, o).verify_chain();
}

// One byte of the first row changed, in its first column that is not its key
// and takes the change (a CHECK or UNIQUE constraint refuses some). The column.
std::string change_a_byte(RawDb& raw, const std::string& table, const std::vector<std::string>& key) {
    sqlite3_stmt* st = nullptr;
    std::vector<std::string> columns;
    sqlite3_prepare_v2(raw.db, ("SELECT name FROM pragma_table_info('" + table + "') ORDER BY cid").c_str(), -1, &st, nullptr);
    while (sqlite3_step(st) == SQLITE_ROW) {
        const std::string c = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
        if (std::find(key.begin(), key.end(), c) == key.end() && c != "id") columns.push_back(c);
    }
    sqlite3_finalize(st);
    std::string keys;
    for (const auto& k : key) keys += (keys.empty() ? "" : ", ") + k;
    for (const auto& column : columns) {
        const std::string c = "\"" + column + "\"";
        const auto sql = "UPDATE " + table + " SET " + c + " = CASE typeof(" + c + ") WHEN 'text' THEN CASE WHEN length(" + c +
                         ") = 0 THEN 'a' ELSE substr(" + c + ", 1, length(" + c + ") - 1) || CASE substr(" + c +
                         ", -1) WHEN 'a' THEN 'b' ELSE 'a' END END WHEN 'integer' THEN " + c + " + 1000003 WHEN 'real' THEN " + c +
                         " * (1 + 1e-15) WHEN 'null' THEN 0 ELSE x'00' END WHERE (" + keys + ") = (SELECT " + keys + " FROM " +
                         table + " ORDER BY " + keys + " LIMIT 1)";
        if (raw.exec(sql) == SQLITE_OK && sqlite3_changes(raw.db) == 1) return column;
    }
    ADD_FAILURE() << table << ": no column took a change";
    return "";
}

}  // namespace

TEST(Chain, AByteChangedInAnyTableIsFoundAndNamed) {
    TempDir dir;
    const auto path = made_history(dir);
    const auto clean = verify(path);
    ASSERT_TRUE(clean.intact()) << clean.table << " " << clean.key << ": " << clean.problem;
    EXPECT_GT(clean.links, 80);
    EXPECT_EQ(clean.pending, 0);
    int tables = 0;
    for (const auto& t : db::replicated_tables()) {
        if (t.name == "chain") continue;
        ++tables;
        const auto copy = (dir / ("copy-" + t.name + ".db")).string();
        fs::copy_file(path, copy);
        std::string column;
        {
            RawDb raw(copy);
            raw.bypass_triggers();
            column = change_a_byte(raw, t.name, t.key);
        }
        const auto r = verify(copy);
        EXPECT_FALSE(r.intact()) << t.name << "." << column << " changed and not found";
        EXPECT_EQ(r.table, t.name) << r.problem;
        EXPECT_NE(r.problem.find("its bytes no longer hash as chained at link "), std::string::npos) << t.name << ": " << r.problem;
        EXPECT_GT(r.seq, 0);
    }
    EXPECT_EQ(tables, 17);  // every table of the records, signatures, certificates and the audit log included
}

TEST(Chain, ARowGoneARowInNoLinkAndAChangedLinkAreFound) {
    TempDir dir;
    const auto path = made_history(dir);
    const auto copy = [&](const std::string& name) {
        const auto p = (dir / name).string();
        fs::copy_file(path, p);
        return p;
    };
    const auto gone = copy("gone.db"), slipped = copy("slipped.db"), relinked = copy("relinked.db");
    {
        RawDb raw(gone);
        raw.bypass_triggers();
        ASSERT_EQ(raw.exec("DELETE FROM points WHERE sweep_id = 2 AND seq = 3"), SQLITE_OK) << raw.error();
    }
    auto r = verify(gone);
    EXPECT_EQ(r.table, "points");
    EXPECT_EQ(r.key, "(2, 3)");
    EXPECT_NE(r.problem.find("the row is gone"), std::string::npos) << r.problem;
    {
        RawDb raw(slipped);
        raw.bypass_triggers();
        ASSERT_EQ(raw.exec("INSERT INTO audit(time_utc, client, action, outcome) VALUES ('2026-01-01T00:00:00.000Z', 'x', "
                           "'POST /api/v1/sweeps', 'ok')"),
                  SQLITE_OK)
            << raw.error();
    }
    r = verify(slipped);
    EXPECT_EQ(r.table, "audit");
    EXPECT_NE(r.problem.find("in no link of the chain"), std::string::npos) << r.problem;
    {
        RawDb raw(relinked);
        raw.bypass_triggers();
        ASSERT_EQ(raw.exec("UPDATE chain SET row_sha256 = 'f' || substr(row_sha256, 2) WHERE seq = 10"), SQLITE_OK) << raw.error();
    }
    r = verify(relinked);
    EXPECT_EQ(r.seq, 10);
    EXPECT_NE(r.problem.find("link 10 does not follow from the one before it"), std::string::npos) << r.problem;
}

// Rows another connection writes with the triggers on wait in chain_pending
// (reported, not a break) and are chained at the Store's next open or write.
TEST(Chain, RowsWrittenElsewhereAreChainedAtTheStoresNextWrite) {
    TempDir dir;
    const auto path = made_history(dir);
    {
        RawDb raw(path);
        ASSERT_EQ(raw.exec("INSERT INTO audit(time_utc, client, action, outcome) VALUES ('2026-01-01T00:00:00.000Z', 'shell', "
                           "'POST /api/v1/sweeps', 'ok')"),
                  SQLITE_OK)
            << raw.error();
    }
    auto r = verify(path);
    EXPECT_TRUE(r.intact()) << r.problem;
    EXPECT_EQ(r.pending, 1);
    { auto s = db::Store::open(path); }
    r = verify(path);
    EXPECT_TRUE(r.intact()) << r.problem;
    EXPECT_EQ(r.pending, 0);
}

// A database of schema 4 with its records (tests/db/data) migrates to 11 with every row chained.
TEST(Chain, AnOlderDatabaseIsChainedWhenItMigrates) {
    TempDir dir;
    const auto path = (dir / "old.db").string();
    {
        RawDb raw(path);
        std::ifstream in(std::string(TILTBENCH_SOURCE_DIR) + "/tests/db/data/schema4-pair.sql");
        std::stringstream ss;
        ss << in.rdbuf();
        ASSERT_EQ(raw.exec(ss.str()), SQLITE_OK) << raw.error();
    }
    { auto s = db::Store::open(path); }
    const auto r = verify(path);
    EXPECT_TRUE(r.intact()) << r.table << " " << r.key << ": " << r.problem;
    RawDb raw(path);
    EXPECT_EQ(std::to_string(r.links), raw.value("SELECT COUNT(*) FROM chain"));
    EXPECT_GT(r.rows, 100);
    EXPECT_EQ(raw.value("SELECT COUNT(*) FROM points"), raw.value("SELECT COUNT(*) FROM chain WHERE tbl = 'points'"));
}
