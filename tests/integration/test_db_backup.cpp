// tiltbench db backup / db check on the real daemon's SQLite file: copies
// taken while a sweep commits its points are each one commit's state (a
// contiguous prefix of every sweep's points, integrity ok, no -wal beside
// them); the last equals the database; refusals leave everything as it was;
// a damaged file is found and what to do is said.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "daemon_fixture.hpp"
#include "files.hpp"
#include "raw_db.hpp"

using namespace tiltbench::testing_support;

namespace {

std::string read(const fs::path& p) { return read_file(p.string()); }

class DbCommands : public Daemon {
protected:
    int db(const std::string& args) {
        const std::string cmd = std::string(TILTBENCH_CLI) + " db " + args + " >" + (dir_ / "o").string() + " 2>" +
                                (dir_ / "e").string();
        const int st = std::system(cmd.c_str());
        return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    }
    std::string database() const { return (dir_ / "t.db").string(); }
};

// Every sweep's points in the copy are seq 0..n-1, none missing: one commit's state.
void expect_consistent(const std::string& path, long long& points) {
    RawDb raw(path);
    EXPECT_EQ(raw.value("PRAGMA integrity_check"), "ok") << path;
    EXPECT_EQ(raw.value("PRAGMA journal_mode"), "delete") << path;
    EXPECT_EQ(raw.value("SELECT count(*) FROM (SELECT sweep_id FROM points GROUP BY sweep_id "
                        "HAVING count(*) != max(seq) + 1 OR min(seq) != 0)"),
              "0")
        << path;
    points = std::stoll(raw.value("SELECT count(*) FROM points"));
}

}  // namespace

TEST_F(DbCommands, BackupsWhileASweepCommitsAreEachOneCommitsState) {
    start({"--config", fast_config()});
    auto [status, r] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202) << r.dump();
    const auto id = r["id"].get<std::int64_t>();
    // Copies one after another until three of them show the sweep at three different points.
    std::vector<long long> counts;
    const auto distinct = [&] {
        auto c = counts;
        return std::unique(c.begin(), c.end()) - c.begin();
    };
    for (int i = 0; i < 100 && distinct() < 3; ++i) {
        const auto copy = (dir_ / ("copy-" + std::to_string(i) + ".db")).string();
        ASSERT_EQ(db("backup " + copy + " --database " + database()), 0) << read(dir_ / "e");
        EXPECT_NE(read(dir_ / "o").find("integrity ok"), std::string::npos) << read(dir_ / "o");
        EXPECT_FALSE(fs::exists(copy + "-wal"));
        EXPECT_FALSE(fs::exists(copy + ".part"));
        long long n = 0;
        expect_consistent(copy, n);
        counts.push_back(n);
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    EXPECT_GE(distinct(), 3) << "the copies were taken while points were being committed";
    // Stopped there (an aborted run keeps every point): the database no longer moves.
    ASSERT_EQ(post("/api/v1/sweeps/" + std::to_string(id) + "/abort", "{}").first, 200);
    const auto run = wait_state(id, "aborted");
    EXPECT_TRUE(std::is_sorted(counts.begin(), counts.end()));
    // After the run, a copy holds every point and record the database holds.
    const auto last = (dir_ / "last.db").string();
    ASSERT_EQ(db("backup " + last + " --database " + database()), 0) << read(dir_ / "e");
    long long n = 0;
    expect_consistent(last, n);
    RawDb live(database()), copy(last);
    for (const char* q : {"SELECT count(*) FROM points", "SELECT count(*) FROM sweeps", "SELECT count(*) FROM audit",
                          "SELECT sum(output_v) FROM points", "PRAGMA user_version"})
        EXPECT_EQ(copy.value(q), live.value(q)) << q;
    EXPECT_EQ(n, 3 * run["sweeps"][0]["points"].get<long long>());
    ASSERT_EQ(db("check --database " + last), 0) << read(dir_ / "e");
    EXPECT_EQ(read(dir_ / "o"), last + ": ok (schema " + live.value("PRAGMA user_version") + ", full integrity check)\n");
}

TEST_F(DbCommands, RefusalsChangeNothingAndADamagedFileIsFound) {
    start();
    auto [status, r] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202);
    wait_state(r["id"].get<std::int64_t>(), "completed");
    const auto copy = (dir_ / "copy.db").string();
    std::ofstream(copy) << "an older backup";
    EXPECT_EQ(db("backup " + copy + " --database " + database()), 1);
    EXPECT_EQ(read(dir_ / "e"), "tiltbench db backup: " + copy + " exists; give another name or --force to replace it\n");
    EXPECT_EQ(read(copy), "an older backup");
    ASSERT_EQ(db("backup " + copy + " --force --database " + database()), 0) << read(dir_ / "e");
    EXPECT_EQ(db("backup " + database() + " --force --database " + database()), 1);
    EXPECT_NE(read(dir_ / "e").find("is the database itself"), std::string::npos);
    EXPECT_EQ(db("backup " + (dir_ / "x.db").string() + " --database " + (dir_ / "none.db").string()), 1);
    EXPECT_NE(read(dir_ / "e").find("does not exist"), std::string::npos);
    EXPECT_EQ(db("backup " + (dir_ / "no-such-dir" / "x.db").string() + " --database " + database()), 1);
    EXPECT_NE(read(dir_ / "e").find("no-such-dir/x.db"), std::string::npos) << read(dir_ / "e");

    // Damage the copy's pages past the header: the check finds it and says what to do.
    {
        std::fstream f(copy, std::ios::in | std::ios::out | std::ios::binary);
        f.seekp(4096 * 3);
        const std::string junk(8192, '\x5a');
        f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
    }
    EXPECT_EQ(db("check --database " + copy), 1);
    const auto e = read(dir_ / "e");
    // SQLite either lists what the check found or stops at the damage: both are a finding.
    const bool named = e.find(copy + " is damaged: ") != std::string::npos || e.find(copy + " cannot be checked: ") != std::string::npos;
    EXPECT_TRUE(named) << e;
    EXPECT_NE(e.find("restore the last backup"), std::string::npos) << e;
}

// Names stored before the text rule (issue 29) stay readable, and `db check` lists each by table, column and row,
// with the refused character shown, while the file itself is sound (exit 0).
TEST_F(DbCommands, CheckListsStoredNamesThatBreakTheTextRule) {
    start();
    auto [status, r] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202);
    const auto id = r["id"].get<std::int64_t>();
    wait_state(id, "completed");
    ASSERT_EQ(db("check --database " + database()), 0) << read(dir_ / "e");
    EXPECT_EQ(read(dir_ / "o").find("break the text rule"), std::string::npos) << read(dir_ / "o");
    {
        RawDb raw(database());  // as an older version could have stored them (past the records' guards)
        raw.bypass_triggers();
        ASSERT_EQ(raw.exec("UPDATE devices SET serial = serial || char(0x2064) WHERE id = (SELECT min(id) FROM devices)"), 0);
        ASSERT_EQ(raw.exec("UPDATE runs SET calibration_override = 'ok' || char(27) || '[31m' WHERE id = " + std::to_string(id)), 0);
    }
    ASSERT_EQ(db("check --database " + database()), 0) << read(dir_ / "e");
    const auto out = read(dir_ / "o");
    EXPECT_NE(out.find("2 stored name(s) break the text rule"), std::string::npos) << out << read(dir_ / "e");
    EXPECT_NE(out.find("devices.serial of row 1"), std::string::npos) << out;
    EXPECT_NE(out.find("contains an invisible format character (U+2064)"), std::string::npos) << out;
    EXPECT_NE(out.find("runs.calibration_override of row " + std::to_string(id) + " (\"ok\\u001B[31m\"): contains a control character (U+001B)"),
              std::string::npos)
        << out;
    EXPECT_EQ(out.find('\x1b'), std::string::npos) << "the terminal never gets the ESC";
    EXPECT_EQ(get("/api/v1/sweeps/" + std::to_string(id))["id"], id) << "the record stays readable";
}

// tiltbench db verify on the records a real sweep wrote: intact (exit 0),
// then a point's reading changed by one ulp behind the service's back is
// named by table and row (exit 1); the service's own walk at start is in
// /health.
TEST_F(DbCommands, VerifyFindsAPointChangedBehindTheServicesBack) {
    start();
    json health;  // the walk at start runs beside the server: null until it ends
    for (int i = 0; i < 500 && !(health = get("/api/v1/health"))["chain"].is_object(); ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(health["chain"].is_object()) << health.dump();
    EXPECT_EQ(health["chain"]["intact"], true) << health.dump();
    EXPECT_EQ(health["chain"]["error"], nullptr) << health.dump();
    auto [status, r] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202);
    const auto id = r["id"].get<std::int64_t>();
    wait_state(id, "completed");
    ASSERT_EQ(db("verify --database " + database()), 0) << read(dir_ / "e");
    EXPECT_NE(read(dir_ / "o").find(": intact, "), std::string::npos) << read(dir_ / "o");
    {
        RawDb raw(database());
        raw.bypass_triggers();
        ASSERT_EQ(raw.exec("UPDATE points SET output_v = output_v * (1 + 2.3e-16) WHERE sweep_id = 2 AND seq = 40"), 0) << raw.error();
        ASSERT_EQ(sqlite3_changes(raw.db), 1);
    }
    EXPECT_EQ(db("verify --database " + database()), 1);
    EXPECT_NE(read(dir_ / "e").find("the chain is broken at table points, row (2, 40): its bytes no longer hash as chained"),
              std::string::npos)
        << read(dir_ / "e");
    EXPECT_EQ(db("verify --database " + (dir_ / "none.db").string()), 1);
    EXPECT_NE(read(dir_ / "e").find("does not exist"), std::string::npos);
}
