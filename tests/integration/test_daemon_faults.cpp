// The real tiltbenchd where things go wrong: killed while analysing, a
// damaged database file, bad token files, a restart mid-run, hostile query
// strings and serials, events missed by a late client, config mistakes.
#include <gtest/gtest.h>
#include <httplib.h>
#include <sqlite3.h>
#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "daemon_fixture.hpp"
#include "raw_db.hpp"
#include "files.hpp"
#include "small_disk.hpp"
#include "webhook_receiver.hpp"
#include "tiltbench/config/config.hpp"
#include "tiltbench/db/store.hpp"

using nlohmann::json;
using tiltbench::testing_support::Daemon;
using tiltbench::testing_support::DaemonProcess;
using tiltbench::testing_support::read_file;
namespace fs = std::filesystem;

namespace {

struct Shell {
    int code = -1;
    std::string out, err;
};
Shell shell(const std::string& cmd, const fs::path& dir) {
    const auto out = dir / "sh.out", err = dir / "sh.err";
    const int status = std::system((cmd + " > " + out.string() + " 2> " + err.string() + " < /dev/null").c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read_file(out.string()), read_file(err.string())};
}

// A daemon that must refuse to start: its exit code and what it said.
Shell refused_start(const fs::path& dir, const std::vector<std::string>& args) {
    std::string cmd = std::string(TILTBENCHD) + " --port 0";
    for (const auto& a : args) cmd += " '" + a + "'";
    return shell("timeout 20 " + cmd, dir);
}

}  // namespace

// Regression: 3 of 8 kill -9 during `analysing` left sweeps "completed,
// interrupted, interrupted" without estimates, and resume answered 400. Now
// start-up finishes the analysis by itself.
TEST_F(Daemon, KilledWhileAnalysingTheNextStartFinishesTheAnalysis) {
    int caught = 0;
    std::int64_t id = 0;
    for (int attempt = 0; attempt < 8 && caught == 0; ++attempt) {
        start();
        auto [st, body] = post("/api/v1/sweeps", sweep_body("paper", "K" + std::to_string(attempt)));
        ASSERT_EQ(st, 202) << body.dump();
        id = body["id"].get<std::int64_t>();
        // Virtual time: the points come at once; the analysis takes real time.
        for (int i = 0; i < 20000; ++i) {
            const auto state = get("/api/v1/sweeps/" + std::to_string(id)).value("state", "");
            if (state == "analysing") {
                d_->kill9();
                // Caught only if the kill came before the last estimates were
                // committed: the analysis may have ended between the GET and the kill.
                tiltbench::testing_support::RawDb raw((dir_ / "t.db").string());
                if (raw.value("SELECT COUNT(*) FROM sweeps WHERE status = 'running' AND run_id = " + std::to_string(id)) != "0")
                    ++caught;
                break;
            }
            if (state == "completed") break;
        }
        if (caught == 0) d_->terminate();  // (a no-op once killed)
    }
    ASSERT_EQ(caught, 1) << "the analysis was never caught in progress";
    start();
    const auto run = wait_state(id, "completed", 60);
    for (const auto& s : run["sweeps"]) {
        EXPECT_EQ(s["status"], "completed");
        EXPECT_EQ(s["estimates"].size(), 5u) << s.dump();
        EXPECT_TRUE(s["verdict"].is_object()) << s.dump();
    }
    const auto err = read_file((dir_ / "daemon.err").string());
    EXPECT_NE(err.find("run " + std::to_string(id) + ": every point is in but its analysis was cut off by the last stop"),
              std::string::npos)
        << err;
    // Nothing left to analyse: a clear 409, and the CLI says so too.
    auto [st, body] = post("/api/v1/sweeps/" + std::to_string(id) + "/analyse", "");
    EXPECT_EQ(st, 409) << body.dump();
    EXPECT_NE(body.value("detail", "").find("nothing to analyse"), std::string::npos) << body.dump();
    const auto cli = shell(std::string(TILTBENCH_CLI) + " sweep analyse " + std::to_string(id) + " --url http://127.0.0.1:" +
                               std::to_string(d_->port) + " --token-file " + (dir_ / "token").string(),
                           dir_);
    EXPECT_EQ(cli.code, 1) << cli.out << cli.err;
    EXPECT_NE((cli.out + cli.err).find("nothing to analyse"), std::string::npos) << cli.out << cli.err;
}

// Regression: with a table's root page overwritten the daemon started,
// accepted a sweep and failed at point 0; points.csv answered 500.
TEST_F(Daemon, ADamagedDatabaseIsRefusedAtStartAndLeftAsItWas) {
    start();
    auto [st, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202);
    wait_state(body["id"].get<std::int64_t>(), "completed");
    ASSERT_EQ(d_->terminate(), 0);
    d_.reset();
    const std::string db = (dir_ / "t.db").string();
    const auto good = shell(std::string(TILTBENCHD) + " --check-db --database " + db, dir_);
    EXPECT_EQ(good.code, 0) << good.err;
    EXPECT_NE(good.out.find(": ok (schema "), std::string::npos) << good.out;
    // Overwrite the root page of `points` (and nothing else).
    int root = 0, page_size = 0;
    {
        sqlite3* raw = nullptr;
        ASSERT_EQ(sqlite3_open(db.c_str(), &raw), SQLITE_OK);
        sqlite3_stmt* q = nullptr;
        sqlite3_prepare_v2(raw, "SELECT rootpage FROM sqlite_master WHERE name = 'points'", -1, &q, nullptr);
        ASSERT_EQ(sqlite3_step(q), SQLITE_ROW);
        root = sqlite3_column_int(q, 0);
        sqlite3_finalize(q);
        sqlite3_prepare_v2(raw, "PRAGMA page_size", -1, &q, nullptr);
        ASSERT_EQ(sqlite3_step(q), SQLITE_ROW);
        page_size = sqlite3_column_int(q, 0);
        sqlite3_finalize(q);
        sqlite3_close(raw);
    }
    ASSERT_GT(root, 1);
    {
        std::fstream f(db, std::ios::in | std::ios::out | std::ios::binary);
        f.seekp(static_cast<std::streamoff>(root - 1) * page_size);
        const std::string junk(static_cast<std::size_t>(page_size), '\x5a');
        f.write(junk.data(), page_size);
    }
    const auto before = read_file(db);
    const auto r = refused_start(dir_, {"--database", db, "--token-file", (dir_ / "token").string()});
    EXPECT_EQ(r.code, 1) << r.out << r.err;
    EXPECT_NE(r.err.find("database " + db + " is damaged"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("nothing was written to it"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(".recover"), std::string::npos) << r.err;
    EXPECT_EQ(r.out.find("listening"), std::string::npos) << r.out;  // it never served
    EXPECT_TRUE(read_file(db) == before) << "the damaged file was written to";
    const auto full = shell(std::string(TILTBENCHD) + " --check-db --database " + db, dir_);
    EXPECT_EQ(full.code, 1);
    EXPECT_NE(full.err.find(db + " is damaged"), std::string::npos) << full.err;
    EXPECT_TRUE(read_file(db) == before) << "--check-db wrote to the file";
}

// Regression: a world-readable token was accepted silently, 18 tabs were a
// token, and a directory "held fewer than 16 characters".
TEST(DaemonToken, BadTokenFilesAreRefusedSayingWhy) {
    const tiltbench::testing_support::TempDir tmp("tiltbench-token");
    const fs::path& dir = tmp.path();
    const std::string token = (dir / "token").string();
    auto start_with = [&](const std::string& path) {
        return refused_start(dir, {"--virtual-time", "--database", (dir / "t.db").string(), "--token-file", path});
    };
    std::ofstream(token) << "0123456789abcdef0123456789abcdef\n";
    ::chmod(token.c_str(), 0644);
    auto r = start_with(token);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("token file " + token + " has mode 0644: others can read or change it; chmod 600"), std::string::npos)
        << r.err;
    std::ofstream(token) << std::string(18, '\t') << "\n";
    ::chmod(token.c_str(), 0600);
    r = start_with(token);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("holds a token of 0 characters; it needs 16 to 4096 visible characters"), std::string::npos) << r.err;
    std::ofstream(token) << "0123456789\tabcdef0123456789\n";
    r = start_with(token);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("character 11 of the token is not printable ASCII"), std::string::npos) << r.err;
    fs::create_directory(dir / "adir");
    r = start_with((dir / "adir").string());
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("is not a regular file"), std::string::npos) << r.err;
    // A good one (0640 for a group of operators is fine), with spaces around it.
    std::ofstream(token) << "  0123456789abcdef0123456789abcdef \r\n";
    ::chmod(token.c_str(), 0640);
    {
        DaemonProcess d(TILTBENCHD, dir.string(), {"--virtual-time"});
        httplib::Client c("127.0.0.1", d.port);
        const auto res = c.Post("/api/v1/sweeps/1/pause", {{"Authorization", "Bearer 0123456789abcdef0123456789abcdef"}}, "",
                                "application/json");
        ASSERT_TRUE(res);
        EXPECT_EQ(res->status, 409) << res->body;  // past the token: no such run in progress
    }
}

// Regression: the restart warning named sweep ids while resume takes a run id.
TEST_F(Daemon, TheRestartWarningNamesTheRunAndTheCommandThatContinuesIt) {
    const auto fast = fast_config();
    start({"--config", fast});
    auto [st, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202);
    const auto id = std::to_string(body["id"].get<std::int64_t>());
    for (int i = 0; i < 400 && get("/api/v1/sweeps/" + id)["sweeps"][0]["points"].get<int>() < 2; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(25));
    ASSERT_EQ(d_->terminate(), 0);
    start({"--config", fast});
    const auto err = read_file((dir_ / "daemon.err").string());
    EXPECT_NE(err.find("run " + id + " was interrupted by the last stop at point "), std::string::npos) << err;
    EXPECT_NE(err.find("`tiltbench sweep resume " + id + "` (POST /api/v1/sweeps/" + id + "/resume) continues it"),
              std::string::npos)
        << err;
    EXPECT_EQ(err.find("sweep 1 was interrupted"), std::string::npos) << err;
}

TEST_F(Daemon, QueryStringsAndSerialsThatWouldMisleadAreRefusedOrKeptExactly) {
    start();
    // Paging: 64-bit offsets are kept (they used to wrap), beyond 2^53 refused.
    auto lots = get("/api/v1/lots?offset=4294967296");
    EXPECT_EQ(lots["offset"], 4294967296LL);
    EXPECT_TRUE(lots["lots"].empty());
    auto r = get("/api/v1/lots?offset=999999999999999999", 400);
    EXPECT_NE(r.value("detail", "").find("offset must be a whole number from 0 to 9007199254740992"), std::string::npos) << r;
    r = get("/api/v1/lots/L1?from=yesterday", 400);
    EXPECT_NE(r.value("detail", "").find("from must be a UTC time"), std::string::npos) << r;
    // A serial that reads backwards on screen (U+202E), or hides a character.
    for (const auto& [serial, said] : std::vector<std::pair<std::string, std::string>>{
             {"MA\u202E6", "a bidirectional control (U+202E)"}, {"MA\u200B6", "an invisible format character (U+200B)"},
             {"MA\xC2\x85" "6", "a control character (U+0085)"}, {"MA\xC0\xB6", "not valid UTF-8"}}) {
        if (serial == "MA\xC0\xB6") {
            // Raw bytes that are not UTF-8: the JSON parser refuses them itself.
            const auto [st, body] = post("/api/v1/sweeps", "{\"devices\": [\"MA\xC0\xB6\"], \"lot\": \"L\", \"part_number\": \"MA-100\"}");
            EXPECT_EQ(st, 400) << body.dump();
            continue;
        }
        const auto [st, body] = post("/api/v1/sweeps", json{{"devices", {serial}}, {"lot", "L"}, {"part_number", "MA-100"}}.dump());
        EXPECT_EQ(st, 400) << serial << ": " << body.dump();
        EXPECT_NE(body.value("detail", "").find(said), std::string::npos) << body.dump();
    }
    EXPECT_EQ(get("/api/v1/lots")["lots"].size(), 0u);  // nothing was stored on the way
}

// A client that starts a run and only then subscribes misses nothing: it asks
// from the event id it read before (?after= or Last-Event-ID).
TEST_F(Daemon, EventsAreNumberedAndReplayedFromTheIdAClientSawLast) {
    start();
    const auto before = get("/api/v1/health")["last_event_id"].get<std::int64_t>();
    auto [st, body] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202);
    wait_state(body["id"].get<std::int64_t>(), "completed");
    for (const bool header : {false, true}) {
        std::string stream;
        httplib::Client c("127.0.0.1", d_->port);
        c.set_read_timeout(10, 0);
        const std::string path = header ? "/api/v1/events" : "/api/v1/events?after=" + std::to_string(before);
        httplib::Headers h;
        if (header) h.emplace("Last-Event-ID", std::to_string(before));
        c.Get(path.c_str(), h, [&](const char* data, std::size_t n) {
            stream.append(data, n);
            return stream.find("\"state\":\"completed\"") == std::string::npos;
        });
        // The whole run, from its first event, numbered in order.
        EXPECT_EQ(stream.rfind("id: " + std::to_string(before + 1) + "\nevent: progress\n", 0), 0u) << stream.substr(0, 300);
        EXPECT_NE(stream.find("\"state\":\"preflight\""), std::string::npos);
        EXPECT_NE(stream.find("\"state\":\"completed\""), std::string::npos);
    }
    httplib::Client c("127.0.0.1", d_->port);
    const auto bad = c.Get("/api/v1/events?after=-3");
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 400);
}

TEST(DaemonCheckConfig, DuplicateKeysPresetPathsAndAnOpenApiOnTheNetworkAreReported) {
    const tiltbench::testing_support::TempDir tmp("tiltbench-check");
    const fs::path& dir = tmp.path();
    std::string text = tiltbench::config::default_station_json();
    // "station" twice at the top, "type" twice in the fixture.
    text.replace(text.find("\"fixture_name\""), 0, "\"station\": \"other\", ");
    text.replace(text.find("\"type\": \"sim\", \"slew_deg_per_s\""), 0, "\"type\": \"prompt\", ");
    std::ofstream(dir / "dup.json") << text;
    auto r = shell(std::string(TILTBENCHD) + " --check-config " + (dir / "dup.json").string(), dir);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("(top level): key 'station' appears twice"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("drivers.fixture: key 'type' appears twice"), std::string::npos) << r.err;
    // Starting on it is refused the same way, with command-line overrides too.
    r = shell(std::string(TILTBENCHD) + " --config " + (dir / "dup.json").string() + " --port 0 --database " +
                  (dir / "t.db").string(), dir);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("drivers.fixture: key 'type' appears twice"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir / "t.db"));  // nothing opened

    auto j = json::parse(tiltbench::config::default_station_json());
    j["drivers"]["inclinometer"] = {{"type", "modbus_tcp"}, {"host", "127.0.0.1"}, {"port", 1502},
                                    {"preset", "../../../../etc/passwd"}};
    j["api"]["listen"] = "0.0.0.0";
    std::ofstream(dir / "bad.json") << j.dump();
    r = shell(std::string(TILTBENCHD) + " --check-config " + (dir / "bad.json").string(), dir);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("drivers.inclinometer.preset: '../../../../etc/passwd' is not a preset name"), std::string::npos) << r.err;
    j["drivers"]["inclinometer"] = json::parse(tiltbench::config::default_station_json())["drivers"]["inclinometer"];
    std::ofstream(dir / "open.json") << j.dump();
    r = shell(std::string(TILTBENCHD) + " --check-config " + (dir / "open.json").string(), dir);
    EXPECT_EQ(r.code, 0) << r.err;  // accepted, with a warning
    EXPECT_NE(r.err.find("warning: " + (dir / "open.json").string() + ": api: listening on 0.0.0.0 with open_reads"),
              std::string::npos)
        << r.err;
}

// One text rule for every name (issue 29). The invisible list missed these, and NFC/NFD forms and spaces at the ends
// made three devices of one lot that printed the same. Now each is refused naming the character and its byte, or
// normalised (trimmed, composed) into the one name it looks like; a '/' is refused in a name, fine in free text; a
// calibration override with ESC, NUL or a newline is refused (it reached the terminal and the certificate).
TEST_F(Daemon, EveryNameKeepsOneTextRuleAndLooksLikeWhatItIs) {
    start();
    const auto sweep = [&](const json& extra) {
        json b = {{"devices", {"MA6"}}, {"lot", "L"}, {"part_number", "MA-100"}, {"profile", "quick"}};
        for (const auto& [k, v] : extra.items()) b[k] = v;
        return post("/api/v1/sweeps", b.dump());
    };
    for (const auto& [serial, said] : std::vector<std::pair<std::string, std::string>>{
             {"MA6\u2064", "an invisible format character (U+2064) at byte 3"},
             {"MA\u00AD6", "an invisible format character (U+00AD)"},
             {"MA\u034F6", "a character that prints as nothing (U+034F)"},
             {"MA\u180E6", "an invisible format character (U+180E)"},
             {"MA\u31646", "a character that prints as nothing (U+3164)"},
             {"MA6\uFE0F", "a character that prints as nothing (U+FE0F)"},
             {"MA6\U000E0041", "an invisible format character (U+E0041)"},
             {"MA\uE0006", "a private-use character (U+E000)"},
             {"MA\u00A06", "a space other than U+0020 (U+00A0)"},
             {"MA/6", "a '/'"},
             {"MA\t6", "a control character (U+0009)"}}) {
        const auto [st, body] = sweep({{"devices", {serial}}});
        EXPECT_EQ(st, 400) << serial << ": " << body.dump();
        EXPECT_NE(body.value("detail", "").find("devices[0]: contains " + said), std::string::npos) << body.dump();
    }
    for (const auto& [field, value] : std::vector<std::pair<std::string, std::string>>{
             {"calibration_override", "ok\x1b[31m"}, {"calibration_override", "line\nbreak"}, {"operator", "al\u202Eice"},
             {"lot", "   "}, {"lot", "L/1"}}) {
        const auto [st, body] = sweep({{field, value}});
        EXPECT_EQ(st, 400) << field << ": " << body.dump();
        EXPECT_NE(body.value("detail", "").find(field + ": "), std::string::npos) << body.dump();
    }
    EXPECT_EQ(get("/api/v1/lots")["lots"].size(), 0u);  // nothing was stored on the way
    // "MA6 " and " MA6" are MA6; a decomposed É (E + U+0301) is the composed one.
    for (const char* serial : {"MA6", "MA6 ", " MA6", "\u00C9X", "E\u0301X"}) {
        const auto [st, body] = sweep({{"devices", {serial}}, {"operator", "a/b ok"}});
        ASSERT_EQ(st, 202) << serial << ": " << body.dump();
        wait_state(body["id"].get<std::int64_t>(), "completed");
    }
    const auto devices = get("/api/v1/lots/L");
    EXPECT_EQ(devices["devices"].get<int>(), 2) << devices.dump() << ": MA6 and \u00C9X, each once";
    EXPECT_EQ(get("/api/v1/devices/%C3%89X/history")["sweeps"].size(), 2u);
}

// Issue 29, on the real daemon and a real full disk (a tmpfs of the test's
// own; the daemon's log and token stay on a disk with room). An abort while
// the disk is full answers 200 and the run says `aborting (storage full: ...)`
// (the API and `tiltbench sweep show`) with the disk's free bytes; its audit
// entry is kept, not dropped. Once there is room both are written by
// themselves, the entry with the time it was asked, and a restart finds the
// run aborted, not interrupted. A start on the full disk says "disk full"
// with the bytes free and exits 1, not "damaged".
TEST(DaemonFullDisk, AnAbortAndItsAuditEntryWaitForRoomAndAStartOnAFullDiskSaysSo) {
    tiltbench::testing_support::SmallDisk disk(8 << 20);
    if (!disk) GTEST_SKIP() << disk.why_not();
    const tiltbench::testing_support::TempDir home("tiltbench-full-home");
    const std::string db = (disk / "t.db").string();
    auto d = std::make_unique<DaemonProcess>(TILTBENCHD, home.str(), std::vector<std::string>{}, db);
    httplib::Client c("127.0.0.1", d->port);
    c.set_read_timeout(10, 0);
    const httplib::Headers auth = {{"Authorization", "Bearer " + d->token}};
    auto run_json = [&] {
        const auto r = c.Get("/api/v1/sweeps/1");
        return r ? json::parse(r->body, nullptr, false) : json();
    };
    auto wait_for = [&](const std::string& state, double timeout_s) {
        json j;
        for (const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
             std::chrono::steady_clock::now() < until; std::this_thread::sleep_for(std::chrono::milliseconds(50)))
            if ((j = run_json()).value("state", "") == state) break;
        return j;
    };
    auto audit_actions = [&] {
        std::string all;
        const auto r = c.Get("/api/v1/audit?run=1");
        EXPECT_TRUE(r && r->status == 200) << (r ? r->body : "no answer");
        const auto page = r && r->status == 200 ? json::parse(r->body) : json::object();
        if (page.contains("entries"))
            for (const auto& e : page["entries"]) all += e["action"].get<std::string>() + "@" + e["time_utc"].get<std::string>() + "\n";
        return all;
    };
    const std::string body = json{{"devices", {"MA6", "MA7", "MA8"}}, {"lot", "L2015-06"}, {"part_number", "MA-100"},
                                  {"profile", "quick"}, {"operator", "alice"}}
                                 .dump();
    const auto started = c.Post("/api/v1/sweeps", auth, body, "application/json");
    ASSERT_TRUE(started);
    ASSERT_EQ(started->status, 202) << started->body;
    for (int i = 0; i < 400 && run_json()["sweeps"][0].value("points", 0) < 3; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    disk.fill();
    const std::string asked_utc = tiltbench::db::utc_now();
    const auto aborted = c.Post("/api/v1/sweeps/1/abort", auth, "", "application/json");
    ASSERT_TRUE(aborted);
    EXPECT_EQ(aborted->status, 200) << aborted->body;
    auto j = wait_for("aborting", 30);
    ASSERT_EQ(j.value("state", ""), "aborting") << j.dump().substr(0, 800);
    const std::string reason = j["progress"]["reason"];
    EXPECT_EQ(reason.rfind("storage full: the abort is kept", 0), 0u) << reason;
    EXPECT_NE(reason.find("disk full: "), std::string::npos) << reason;
    const auto shown = shell(std::string(TILTBENCH_CLI) + " sweep show 1 --url http://127.0.0.1:" + std::to_string(d->port), home.path());
    EXPECT_NE(shown.out.find("run 1: aborting (storage full: the abort is kept"), std::string::npos) << shown.out << shown.err;
    std::this_thread::sleep_for(std::chrono::seconds(1));  // the audit log tries again each tick: still refused
    const std::string kept = audit_actions();
    EXPECT_NE(kept.find("POST /api/v1/sweeps@"), std::string::npos) << kept;  // the start, written before the disk filled
    EXPECT_EQ(kept.find("/abort"), std::string::npos) << kept;
    EXPECT_EQ(run_json().value("state", ""), "aborting");
    const std::string freed_utc = tiltbench::db::utc_now();
    disk.free_up();
    j = wait_for("aborted", 20);
    ASSERT_EQ(j.value("state", ""), "aborted") << j.dump().substr(0, 800);
    std::string audit;
    for (int i = 0; i < 100 && (audit = audit_actions()).find("/abort") == std::string::npos; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const auto at = audit.find("POST /api/v1/sweeps/1/abort@");
    ASSERT_NE(at, std::string::npos) << audit << read_file((home / "daemon.err").string());
    const std::string when = audit.substr(at + 28, 24);
    EXPECT_GE(when, asked_utc) << audit;
    EXPECT_LT(when, freed_utc) << "the entry keeps the time it was asked: " << audit;
    ASSERT_EQ(d->terminate(), 0);
    d = std::make_unique<DaemonProcess>(TILTBENCHD, home.str(), std::vector<std::string>{}, db);
    httplib::Client again("127.0.0.1", d->port);
    const auto after = again.Get("/api/v1/sweeps/1");
    ASSERT_TRUE(after);
    EXPECT_EQ(json::parse(after->body).value("state", ""), "aborted") << after->body.substr(0, 400);
    ASSERT_EQ(d->terminate(), 0);
    d.reset();
    ASSERT_FALSE(fs::exists(db + "-wal")) << "a clean stop leaves no write-ahead log";
    disk.fill();
    const auto r = refused_start(home.path(), {"--database", db, "--token-file", (home / "token").string()});
    EXPECT_EQ(r.code, 1) << r.out << r.err;
    EXPECT_NE(r.err.find("disk full: 0 bytes free on " + disk.path().string()), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("damaged"), std::string::npos) << r.err;
    EXPECT_EQ(r.out.find("listening"), std::string::npos) << r.out;
}

// Issue 33: the fault a full disk causes is itself refused by the full disk.
// Its event is kept, not lost: once there is room it is written with the
// time the fault happened and delivered to the webhook, once.
TEST(DaemonFullDisk, AFaultEventTheFullDiskRefusedIsWrittenOnceThereIsRoomAndDelivered) {
    tiltbench::testing_support::SmallDisk disk(8 << 20);
    if (!disk) GTEST_SKIP() << disk.why_not();
    const tiltbench::testing_support::TempDir home("tiltbench-full-fault");
    const std::string secret = "fault-secret-1";
    tiltbench::testing_support::WebhookReceiver receiver(secret);
    std::ofstream(home / "mes.secret") << secret << "\n";
    auto j = json::parse(tiltbench::config::default_station_json());
    j["publish"] = {{"retry_min_s", 0.05}, {"retry_max_s", 0.2},
                    {"webhooks", {{{"name", "mes"}, {"url", "http://127.0.0.1:" + std::to_string(receiver.port()) + "/hook"},
                                   {"secret_file", (home / "mes.secret").string()}, {"events", {"fault"}}}}}};
    std::ofstream(home / "station.json") << j.dump(2);
    const std::string db = (disk / "t.db").string();
    DaemonProcess d(TILTBENCHD, home.str(), {"--config", (home / "station.json").string()}, db);
    httplib::Client c("127.0.0.1", d.port);
    c.set_read_timeout(10, 0);
    const httplib::Headers auth = {{"Authorization", "Bearer " + d.token}};
    auto run_json = [&] {
        const auto r = c.Get("/api/v1/sweeps/1");
        return r ? json::parse(r->body, nullptr, false) : json();
    };
    const auto started = c.Post("/api/v1/sweeps", auth,
                                json{{"devices", {"MA6", "MA7"}}, {"lot", "L-FULL"}, {"part_number", "MA-100"},
                                     {"profile", "quick"}, {"operator", "alice"}}.dump(),
                                "application/json");
    ASSERT_TRUE(started);
    ASSERT_EQ(started->status, 202) << started->body;
    for (int i = 0; i < 400 && run_json()["sweeps"][0].value("points", 0) < 3; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const std::string filled_utc = tiltbench::db::utc_now();
    disk.fill();
    json run;
    for (int i = 0; i < 600 && (run = run_json()).value("state", "") != "paused"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    ASSERT_EQ(run.value("state", ""), "paused") << run.dump().substr(0, 600);
    const std::string reason = run["progress"]["reason"];
    EXPECT_NE(reason.find("full"), std::string::npos) << reason;
    std::this_thread::sleep_for(std::chrono::seconds(1));  // the service's ticks try again: still refused
    const std::string log = read_file((home / "daemon.err").string());
    EXPECT_NE(log.find("the fault event of run 1 cannot be written yet"), std::string::npos) << log;
    EXPECT_EQ(receiver.accepted_count(), 0u);
    const std::string freed_utc = tiltbench::db::utc_now();
    disk.free_up();
    for (int i = 0; i < 400 && receiver.accepted_count() == 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const auto got = receiver.accepted();
    ASSERT_EQ(got.size(), 1u) << read_file((home / "daemon.err").string());
    const auto m = json::parse(got[0].body);
    EXPECT_EQ(m["event"], "fault");
    EXPECT_EQ(m["data"]["run_id"], 1);
    EXPECT_EQ(m["data"]["state"], "paused");
    EXPECT_EQ(m["data"]["reason"], reason);
    const std::string at = m["occurred_utc"];
    EXPECT_GE(at, filled_utc) << "the event keeps the time of the fault";
    EXPECT_LT(at, freed_utc) << "the event keeps the time of the fault, not of its late write";
    EXPECT_TRUE(got[0].signature_ok);
    EXPECT_EQ(c.Post("/api/v1/sweeps/1/abort", auth, "", "application/json")->status, 200);
    for (int i = 0; i < 400 && run_json().value("state", "") != "aborted"; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    EXPECT_EQ(d.terminate(), 0);
}
