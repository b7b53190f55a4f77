// The PostgreSQL connection against a real server of the test's own
// (PgServer: initdb, pg_ctl): statements with bound parameters, NULLs, and
// errors that name the server, what was being done, PostgreSQL's message
// and SQLSTATE; a server that stops under a connection is "connection lost",
// and a new connection works once it is back.
#include <gtest/gtest.h>

#include "pg_server.hpp"
#include "tiltbench/central/pg.hpp"

using namespace tiltbench::central;
using tiltbench::testing_support::PgServer;

TEST(Pg, StatementsBindTheirParametersAndKeepNulls) {
    PgServer pg;
    auto c = Connection::open(pg.conninfo(), 10);
    EXPECT_TRUE(c.ok());
    EXPECT_NE(c.server().find("db lab"), std::string::npos) << c.server();
    c.exec("make a table", "CREATE TABLE t (id bigint PRIMARY KEY, name text, e_deg double precision)");
    // A value that would break spliced SQL goes in as data.
    c.exec("insert", "INSERT INTO t VALUES ($1, $2, $3)", {"1", "A001'); DROP TABLE t; --", "0.42"});
    c.exec("insert", "INSERT INTO t VALUES ($1, $2, $3)", {"2", std::nullopt, std::nullopt});
    // Idempotent inserts, as replication sends them.
    c.exec("insert again", "INSERT INTO t VALUES ($1, $2, $3) ON CONFLICT DO NOTHING", {"1", "other", "9"});
    const auto r = c.query("read back", "SELECT id, name, e_deg FROM t ORDER BY id");
    ASSERT_EQ(r.rows.size(), 2u);
    EXPECT_EQ(r.columns, (std::vector<std::string>{"id", "name", "e_deg"}));
    EXPECT_EQ(r.rows[0][1], "A001'); DROP TABLE t; --");
    EXPECT_EQ(r.rows[0][2], "0.42");
    EXPECT_FALSE(r.rows[1][1].has_value());
}

TEST(Pg, ErrorsNameTheServerWhatFailedAndTheSqlstate) {
    PgServer pg;
    auto c = Connection::open(pg.conninfo(), 10);
    try {
        c.exec("make the runs table", "CREATE TABEL runs (id bigint)");
        FAIL() << "a syntax error was accepted";
    } catch (const PgError& e) {
        EXPECT_EQ(e.sqlstate(), "42601");
        EXPECT_FALSE(e.connection_lost());
        const std::string w = e.what();
        EXPECT_NE(w.find("PostgreSQL at " + c.server() + ": make the runs table: "), std::string::npos) << w;
        EXPECT_NE(w.find("syntax error"), std::string::npos) << w;
    }
    c.exec("t", "CREATE TABLE u (id bigint PRIMARY KEY)");
    c.exec("t", "INSERT INTO u VALUES (1)");
    try {
        c.exec("insert run 1 again", "INSERT INTO u VALUES ($1)", {"1"});
        FAIL() << "a duplicate key was accepted";
    } catch (const PgError& e) {
        EXPECT_EQ(e.sqlstate(), "23505");
    }
    // Nobody listening: the error says where it tried.
    try {
        Connection::open("host=127.0.0.1 port=1 dbname=lab user=postgres", 2);
        FAIL() << "connected to port 1";
    } catch (const PgError& e) {
        EXPECT_TRUE(e.connection_lost());
        EXPECT_NE(std::string(e.what()).find("PostgreSQL at 127.0.0.1:1 db lab: cannot connect:"), std::string::npos) << e.what();
    }
    // libpq's message of several lines ("... failed: No such file or directory\n\tIs the server running ...")
    // on one, for a log line and a status line.
    try {
        Connection::open("host=/nonexistent-dir port=5432 dbname=lab user=postgres", 2);
        FAIL() << "connected to a socket that is not there";
    } catch (const PgError& e) {
        const std::string w = e.what();
        EXPECT_EQ(w.find_first_of("\n\t"), std::string::npos) << w;
        EXPECT_NE(w.find("No such file or directory Is the server running locally"), std::string::npos) << w;
    }
}

TEST(Pg, AServerThatStopsIsAConnectionLostAndANewConnectionWorksOnceItIsBack) {
    PgServer pg;
    auto c = Connection::open(pg.tcp_conninfo(), 10);
    c.exec("t", "CREATE TABLE t (id bigint)");
    pg.stop("immediate");
    try {
        c.exec("insert while it is down", "INSERT INTO t VALUES (1)");
        FAIL() << "a statement went through to a stopped server";
    } catch (const PgError& e) {
        EXPECT_TRUE(e.connection_lost()) << e.sqlstate() << ": " << e.what();
    }
    EXPECT_FALSE(c.ok());
    pg.start();
    auto again = Connection::open(pg.tcp_conninfo(), 10);
    again.exec("insert after the restart", "INSERT INTO t VALUES (1)");
    EXPECT_EQ(again.query("count", "SELECT count(*) FROM t").rows[0][0], "1");
}

// COPY FROM STDIN: the data arrives whole, larger than the connection's
// buffer (a non-blocking send that fills it waits for the socket); a COPY
// the server refuses at its start or mid-data is an error naming what was
// being done and the SQLSTATE, and the connection works after it.
TEST(Pg, CopyInSendsEveryRowAndItsErrorsNameWhatFailed) {
    PgServer pg;
    auto c = Connection::open(pg.conninfo(), 10);
    c.exec("make a table", "CREATE TABLE t (id bigint PRIMARY KEY, name text)");
    std::string data;
    for (int i = 0; i < 200000; ++i) data += std::to_string(i) + "\tname " + std::to_string(i) + " with\\ttab\n";
    ASSERT_GT(data.size(), 4u * 1024 * 1024);
    c.copy_in("copy the names", "COPY t FROM STDIN", data);
    const auto r = c.query("count", "SELECT COUNT(*), MAX(id), (SELECT name FROM t WHERE id = 7) FROM t");
    EXPECT_EQ(r.rows.at(0), (std::vector<std::optional<std::string>>{"200000", "199999", "name 7 with\ttab"}));
    try {
        c.copy_in("copy into no table", "COPY nope FROM STDIN", "1\tx\n");
        ADD_FAILURE() << "no error";
    } catch (const PgError& e) {
        EXPECT_EQ(e.sqlstate(), "42P01");
        EXPECT_NE(std::string(e.what()).find("copy into no table"), std::string::npos) << e.what();
    }
    try {
        c.copy_in("copy a bad row", "COPY t FROM STDIN", "200001\tok\nnot-a-number\tx\n");
        ADD_FAILURE() << "no error";
    } catch (const PgError& e) {
        EXPECT_EQ(e.sqlstate(), "22P02");
        EXPECT_NE(std::string(e.what()).find("not-a-number"), std::string::npos) << e.what();
    }
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.query("count", "SELECT COUNT(*) FROM t").rows.at(0).at(0), "200000");  // the bad COPY kept nothing
}
