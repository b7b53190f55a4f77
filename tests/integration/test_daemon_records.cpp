// Records over the real daemon and HTTP (issue 12): each run's record and
// traceability, parts without a spec limit, an overdue calibration, the
// audit trail, the lists with their filters and cursors, the exports, and a
// points.csv whose columns are serials that the offline analysis reads back.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "daemon_fixture.hpp"
#include "raw_db.hpp"
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/csv.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench::testing_support;
using nlohmann::json;

namespace {

class Records : public Daemon {
protected:
    // The embedded default with the instruments named, calibration due on `due`.
    void start_with_instruments(const std::string& due) {
        auto j = json::parse(tiltbench::config::default_station_json());
        j["instruments"] = {{"inclinometer", {{"model", "WitMotion WT901C-485"}, {"serial", "WT-42"}, {"calibration_due", due}}},
                            {"fixture", {{"model", "sim plate"}, {"serial", "PL-1"}}}};
        const auto path = (dir_ / "station.json").string();
        std::ofstream(path) << j.dump();
        start({"--virtual-time", "--config", path});
    }
    std::int64_t start_run(const json& body) {
        const auto [st, j] = post("/api/v1/sweeps", body.dump());
        EXPECT_EQ(st, 202) << j.dump();
        return j.value("id", std::int64_t{0});
    }
    std::string text(const std::string& path) {
        auto r = cli_->Get(path.c_str());
        EXPECT_TRUE(r) << path;
        if (!r) return "";
        EXPECT_EQ(r->status, 200) << path << ": " << r->body;
        return r->body;
    }
    static json body(const std::vector<std::string>& devices, const std::string& lot, const std::string& part = "MA-100") {
        return {{"devices", devices}, {"lot", lot}, {"part_number", part}, {"profile", "quick"}, {"operator", "alice"}};
    }
};

}  // namespace

TEST_F(Records, EachRunKeepsItsRecordAndEveryRequestIsAudited) {
    start_with_instruments("2099-12-31");
    const auto a = start_run(body({"MA6", "MA7", "MA8"}, "L-A"));
    wait_state(a, "completed");
    // A part with no spec limit: refused and audited; swept without a verdict when asked.
    EXPECT_EQ(post("/api/v1/sweeps", body({"N1"}, "L-N", "NEW-PART").dump()).first, 400);
    auto nb = body({"N1"}, "L-N", "NEW-PART");
    nb["verdict"] = false;
    const auto n = start_run(nb);
    const auto done = wait_state(n, "completed");
    EXPECT_TRUE(done["sweeps"][0]["verdict"].is_null());
    EXPECT_FALSE(done["judged"].get<bool>());
    EXPECT_EQ(done["sweeps"][0]["estimates"].size(), 5u);

    // The run's record: who, what, with which instruments and software.
    const auto run = get("/api/v1/sweeps/" + std::to_string(a));
    EXPECT_EQ(run["lot"], "L-A");
    EXPECT_EQ(run["part_number"], "MA-100");
    EXPECT_EQ(run["operator"], "alice");
    EXPECT_EQ(run["station"], "sim-station");
    EXPECT_TRUE(run["judged"].get<bool>());
    EXPECT_EQ(run["inclinometer"]["serial"], "WT-42");
    EXPECT_EQ(run["inclinometer"]["model"], "WitMotion WT901C-485");
    EXPECT_EQ(run["inclinometer"]["calibration_due"], "2099-12-31");
    EXPECT_EQ(run["fixture_instrument"]["serial"], "PL-1");
    EXPECT_EQ(run["software_version"], "0.1.0");
    EXPECT_GE(run["git_commit"].get<std::string>().size(), 7u);
    const auto config = text("/api/v1/sweeps/" + std::to_string(a) + "/config");
    EXPECT_EQ(run["config_hash"], tiltbench::db::text_hash(config));  // the hash is of what is stored
    EXPECT_EQ(json::parse(config)["instruments"]["inclinometer"]["serial"], "WT-42");
    // Estimates in the paper's order, with A and B.
    const auto& est = run["sweeps"][0]["estimates"];
    EXPECT_EQ(est[0]["estimator"], "sine_fit");
    EXPECT_EQ(est[4]["estimator"], "reciprocal_differential");
    EXPECT_NEAR(est[0]["offset_v"].get<double>(), 2.09, 0.01);
    EXPECT_NEAR(est[0]["sensitivity_v_per_g"].get<double>(), 0.1, 0.002);

    // The audit trail, newest first: what was asked, by whom, and what came of it.
    const auto audit = get("/api/v1/audit")["entries"];
    ASSERT_EQ(audit.size(), 3u) << audit.dump(1);
    EXPECT_EQ(audit[0]["action"], "POST /api/v1/sweeps");
    EXPECT_EQ(audit[0]["outcome"], "ok");
    EXPECT_EQ(audit[0]["status"], 202);
    EXPECT_EQ(audit[0]["run_id"], n);
    EXPECT_NE(audit[0]["reason"].get<std::string>().find("without a verdict"), std::string::npos);
    EXPECT_EQ(audit[0]["detail"]["part_number"], "NEW-PART");
    EXPECT_EQ(audit[1]["outcome"], "refused");
    EXPECT_EQ(audit[1]["status"], 400);
    EXPECT_NE(audit[1]["reason"].get<std::string>().find("has no spec limit"), std::string::npos);
    EXPECT_TRUE(audit[1]["run_id"].is_null());
    EXPECT_EQ(audit[2]["run_id"], a);
    EXPECT_EQ(audit[2]["client"].get<std::string>().rfind("127.0.0.1:", 0), 0u) << audit[2].dump();
    // A refused control request is in it too; reads are not.
    EXPECT_EQ(post("/api/v1/sweeps/" + std::to_string(a) + "/pause", "").first, 409);
    const auto after = get("/api/v1/audit?limit=1");
    EXPECT_EQ(after["entries"][0]["action"], "POST /api/v1/sweeps/" + std::to_string(a) + "/pause");
    EXPECT_EQ(after["entries"][0]["run_id"], a);
    EXPECT_EQ(after["entries"][0]["reason"], "run " + std::to_string(a) + " is not in progress");
    EXPECT_TRUE(after["next_before"].is_number());
    EXPECT_EQ(get("/api/v1/audit?run=" + std::to_string(a))["entries"].size(), 2u);
    EXPECT_EQ(get("/api/v1/audit?since=2999")["entries"].size(), 0u);
    EXPECT_EQ(get("/api/v1/audit?run=x", 400)["error"], "bad_request");
}

TEST_F(Records, AnOverdueCalibrationIsRefusedUnlessOverriddenWithAReason) {
    start_with_instruments("2020-01-31");
    const auto [st, j] = post("/api/v1/sweeps", body({"MA6"}, "L-C").dump());
    EXPECT_EQ(st, 400);
    EXPECT_NE(j["detail"].get<std::string>().find("the inclinometer WitMotion WT901C-485 (serial WT-42) was due for "
                                                  "calibration on 2020-01-31"),
              std::string::npos)
        << j.dump();
    EXPECT_NE(j["detail"].get<std::string>().find("calibration_override"), std::string::npos);
    EXPECT_TRUE(get("/api/v1/sweeps")["runs"].empty());
    auto b = body({"MA6"}, "L-C");
    b["calibration_override"] = "checked against the reference level on 2026-12-15";
    const auto id = start_run(b);
    const auto run = wait_state(id, "completed");
    EXPECT_EQ(run["calibration_override"], "checked against the reference level on 2026-12-15");
    const auto audit = get("/api/v1/audit")["entries"];
    ASSERT_EQ(audit.size(), 2u);
    EXPECT_EQ(audit[0]["reason"], "calibration overdue, overridden: checked against the reference level on 2026-12-15");
    EXPECT_EQ(audit[1]["outcome"], "refused");
}

TEST_F(Records, ListsFilterAndPageAndExportsReadBack) {
    start_with_instruments("");
    const auto a = start_run(body({"MA6", "MA7", "MA8"}, "L-A"));
    wait_state(a, "completed");
    const auto b = start_run(body({"MA7"}, "L-B"));  // a retest under another lot
    wait_state(b, "completed");
    const auto c = start_run(body({"MA9", "MA7"}, "L-A"));  // a retest in the same lot
    wait_state(c, "completed");

    auto runs = get("/api/v1/sweeps")["runs"];
    ASSERT_EQ(runs.size(), 3u);
    EXPECT_EQ(runs[0]["id"], c);  // newest first
    EXPECT_EQ(runs[0]["state"], "completed");
    EXPECT_EQ(runs[0]["sweeps"][1]["device"], "MA7");
    EXPECT_TRUE(runs[0]["sweeps"][1]["verdict"]["pass"].get<bool>());
    EXPECT_EQ(get("/api/v1/sweeps?lot=L-A")["runs"].size(), 2u);
    EXPECT_EQ(get("/api/v1/sweeps?device=MA7")["runs"].size(), 3u);
    EXPECT_EQ(get("/api/v1/sweeps?device=MA6")["runs"].size(), 1u);
    EXPECT_EQ(get("/api/v1/sweeps?part=MA-100&station=sim-station&state=completed")["runs"].size(), 3u);
    EXPECT_EQ(get("/api/v1/sweeps?state=aborted")["runs"].size(), 0u);
    EXPECT_EQ(get("/api/v1/sweeps?since=2999-01-01")["runs"].size(), 0u);
    auto page = get("/api/v1/sweeps?limit=2");
    ASSERT_EQ(page["runs"].size(), 2u);
    const auto next = page["next_before"].get<std::int64_t>();
    page = get("/api/v1/sweeps?limit=2&before=" + std::to_string(next));
    ASSERT_EQ(page["runs"].size(), 1u);
    EXPECT_EQ(page["runs"][0]["id"], a);
    EXPECT_EQ(get("/api/v1/sweeps?state=sideways", 400)["error"], "bad_request");
    EXPECT_EQ(get("/api/v1/sweeps?limit=0", 400)["error"], "bad_request");

    const auto devs = get("/api/v1/devices?prefix=MA")["devices"];
    ASSERT_EQ(devs.size(), 4u);
    EXPECT_EQ(devs[1]["serial"], "MA7");
    EXPECT_EQ(devs[1]["sweeps"], 3);
    EXPECT_EQ(devs[1]["last_lot"], "L-A");
    EXPECT_EQ(get("/api/v1/devices?prefix=MA&after=MA7")["devices"].size(), 2u);
    EXPECT_EQ(get("/api/v1/devices?prefix=ZZ")["devices"].size(), 0u);

    // Lots: L-A has 4 devices (MA7's latest sweep there counts, its first is a retest); L-B 1.
    const auto lots = get("/api/v1/lots?part=MA-100")["lots"];
    ASSERT_EQ(lots.size(), 2u);
    EXPECT_EQ(lots[0]["lot"], "L-A");
    EXPECT_EQ(lots[0]["devices"], 4);
    EXPECT_EQ(lots[0]["sweeps"], 5);
    EXPECT_EQ(lots[0]["yield"], 1.0);
    const auto la = get("/api/v1/lots/L-A");
    EXPECT_EQ(la["devices"], 4);
    EXPECT_EQ(la["spec"]["judged"], 4);
    ASSERT_EQ(la["retests"].size(), 1u);
    EXPECT_EQ(la["retests"][0]["serial"], "MA7");
    EXPECT_TRUE(la["spec"]["cpk"].is_number());
    EXPECT_EQ(la["outlier_rule"]["threshold"], 3.5);
    // reversal is a result name like the methods' (no pair in this lot: no device has one).
    EXPECT_EQ(get("/api/v1/lots/L-A?estimator=reversal")["estimators"]["reversal"]["devices"], 0);
    EXPECT_EQ(get("/api/v1/lots/L-A?estimator=median", 400)["error"], "bad_request");

    // Exports: the lot as CSV (parsed as the offline tools parse it) and JSON, a device's history as CSV.
    const auto csv = tiltbench::daemon::parse_csv(text("/api/v1/lots/L-A/devices.csv"), "L-A.csv");
    ASSERT_TRUE(csv.table) << csv.error;
    ASSERT_EQ(csv.table->row_count(), 4u);
    const auto col = [&](const char* name) { return static_cast<std::size_t>(csv.table->column(name)); };
    EXPECT_EQ(csv.table->cell(1, col("serial")), "MA7");
    EXPECT_EQ(csv.table->cell(1, col("sweep_id")), std::to_string(runs[0]["sweeps"][1]["sweep_id"].get<std::int64_t>()));
    EXPECT_EQ(csv.table->cell(1, col("state")), "PASS");
    EXPECT_EQ(csv.table->cell(1, col("plan")), "single");
    EXPECT_EQ(csv.table->cell(1, col("orientations_deg")), "0");
    EXPECT_EQ(csv.table->cell(1, col("rule")), "simple");
    const double u = std::stod(std::string(csv.table->cell(1, col("u_1sigma_deg")))), k = std::stod(std::string(csv.table->cell(1, col("k"))));
    EXPECT_NEAR(std::stod(std::string(csv.table->cell(1, col("U_deg")))), k * u, 1e-6);
    EXPECT_EQ(csv.table->header_line, 1u) << "the header is the file's first line";
    EXPECT_NEAR(std::stod(std::string(csv.table->cell(1, col("offset_v")))), 2.15, 0.01);
    EXPECT_EQ(csv.table->cell(1, col("operator")), "alice");
    const auto js = get("/api/v1/lots/L-A/devices.json")["devices"];
    ASSERT_EQ(js.size(), 4u);
    EXPECT_NEAR(js[1]["misalignment_deg"].get<double>(), std::stod(std::string(csv.table->cell(1, col("misalignment_deg")))), 1e-6);
    const auto hist = tiltbench::daemon::parse_csv(text("/api/v1/devices/MA7/history.csv"), "MA7.csv");
    ASSERT_TRUE(hist.table) << hist.error;
    ASSERT_EQ(hist.table->row_count(), 3u);
    EXPECT_EQ(hist.table->cell(1, static_cast<std::size_t>(hist.table->column("lot"))), "L-B");
    EXPECT_EQ(hist.table->cell(0, static_cast<std::size_t>(hist.table->column("lot"))), "L-A");

    const auto trend = get("/api/v1/parts/MA-100/lots");
    EXPECT_EQ(trend["limit_deg"], 1.0);
    ASSERT_EQ(trend["lots"].size(), 2u);
    EXPECT_EQ(trend["lots"][0]["lot"], "L-A");  // first swept first
    EXPECT_EQ(trend["lots"][1]["devices"], 1);
    EXPECT_EQ(get("/api/v1/parts/NONE/lots")["lots"].size(), 0u);
}

// Serials name the columns, even serials with a comma or a quote (quoted as
// RFC 4180 has it), and the offline analysis reads the file back to the
// numbers the daemon stored.
TEST_F(Records, PointsCsvNamesItsColumnsBySerialAndAnalyzeReadsItBack) {
    start();
    const auto id = start_run(body({"SN,1", "SN\"2", "MA8"}, "L-Q"));
    const auto run = wait_state(id, "completed");
    const auto text_csv = text("/api/v1/sweeps/" + std::to_string(id) + "/points.csv");
    EXPECT_EQ(text_csv.rfind("seq,time_utc,target_deg,angle_deg,angle_deg_std,temperature_c,humidity_pct,\"SN,1_v\",\"SN,1_v_std\","
                             "\"SN,1_v_n\",\"SN\"\"2_v\",", 0), 0u)
        << text_csv.substr(0, 900);
    // What describes it: the sidecar, or # lines before the header when asked; a BOM when asked.
    const auto meta = get("/api/v1/sweeps/" + std::to_string(id) + "/points.csv-metadata.json");
    EXPECT_EQ(meta["url"], "/api/v1/sweeps/" + std::to_string(id) + "/points.csv");
    EXPECT_EQ(meta["tiltbench:about"]["lot"], "L-Q");
    EXPECT_EQ(meta["tableSchema"]["columns"][7]["name"], "SN,1_v");
    EXPECT_EQ(meta["tableSchema"]["columns"][7]["dc:description"].get<std::string>().rfind("the output of device SN,1, slot A, sweep ", 0), 0u)
        << meta["tableSchema"]["columns"][7].dump();
    const auto commented = text("/api/v1/sweeps/" + std::to_string(id) + "/points.csv?metadata=comments");
    EXPECT_EQ(commented.rfind("# tiltbench points of run " + std::to_string(id) + "\n", 0), 0u) << commented.substr(0, 300);
    EXPECT_NE(commented.find("\n# column SN,1_v: the output of device SN,1, slot A"), std::string::npos) << commented.substr(0, 1500);
    EXPECT_EQ(text("/api/v1/sweeps/" + std::to_string(id) + "/points.csv?bom=1").rfind("\xEF\xBB\xBFseq,time_utc,", 0), 0u);
    auto bad = cli_->Get(("/api/v1/sweeps/" + std::to_string(id) + "/points.csv?metadata=yes").c_str());
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 400);
    EXPECT_NE(bad->body.find("metadata: 'yes' is not one of none"), std::string::npos) << bad->body;
    // Each point's time and the room's columns (no environment sensor here: empty).
    const auto table = tiltbench::daemon::parse_csv(text_csv, "points.csv");
    ASSERT_TRUE(table.table) << table.error;
    const auto tcol = static_cast<std::size_t>(table.table->column("time_utc"));
    EXPECT_EQ(table.table->cell(0, tcol).size(), std::string("2026-12-24T12:18:29.019Z").size()) << table.table->cell(0, tcol);
    EXPECT_EQ(table.table->cell(0, static_cast<std::size_t>(table.table->column("temperature_c"))), "");
    EXPECT_TRUE(commented.find(",\"SN,1_v\",") != std::string::npos);
    tiltbench::daemon::AnalyzeRequest rq;
    rq.source = "points.csv";
    rq.columns = {"all"};
    const auto out = tiltbench::daemon::analyze_csv(text_csv, rq);
    ASSERT_TRUE(out.report) << out.error;
    ASSERT_EQ(out.report->channels.size(), 3u);
    EXPECT_EQ(out.report->channels[0].column, "SN,1_v");
    EXPECT_EQ(out.report->channels[1].column, "SN\"2_v");
    for (std::size_t i = 0; i < 3; ++i) {
        double stored = NAN;
        for (const auto& e : run["sweeps"][i]["estimates"])
            if (e["estimator"] == "sine_fit") stored = e["misalignment_deg"].get<double>();
        const auto* offline = out.report->channels[i].analysis.find("sine_fit");
        ASSERT_NE(offline, nullptr);
        EXPECT_NEAR(offline->misalignment_deg, stored, 1e-5) << out.report->channels[i].column;
    }
}

// Names with a "/" (issue 29): the server percent-decoded the whole path before matching, so "%2F" split a serial
// or a lot into two segments and its record could never be opened (404 "no such route"), on the web page too. Now
// routes match the path as sent and decode each capture after: "A/B" and "L/1", stored before the text rule
// refused a '/' in a name (here written past the store, as an older version did), open by their escaped names.
TEST_F(Records, ARecordWhoseNameHoldsASlashOpensByItsEscapedRoute) {
    start_with_instruments("2099-12-31");
    EXPECT_EQ(post("/api/v1/sweeps", body({"A/B"}, "L-1").dump()).first, 400) << "a new name may not hold a '/'";
    const auto id = start_run(body({"AB"}, "L1"));
    wait_state(id, "completed");
    {
        tiltbench::testing_support::RawDb raw((dir_ / "t.db").string());
        raw.bypass_triggers();
        ASSERT_EQ(raw.exec("UPDATE devices SET serial = 'A/B' WHERE serial = 'AB'"), 0);
        ASSERT_EQ(raw.exec("UPDATE lots SET name = 'L/1' WHERE name = 'L1'"), 0);
    }
    const auto history = get("/api/v1/devices/A%2FB/history");
    ASSERT_TRUE(history.contains("sweeps")) << history.dump();
    ASSERT_EQ(history["sweeps"].size(), 1u);
    EXPECT_EQ(history["serial"], "A/B");
    const auto lot = get("/api/v1/lots/L%2F1");
    EXPECT_EQ(lot["lot"], "L/1") << lot.dump();
    EXPECT_NE(text("/api/v1/lots/L%2F1/devices.csv").find("A/B"), std::string::npos);
    EXPECT_NE(text("/devices/A%2FB").find("<html"), std::string::npos);
    // Unescaped, the slash is a separator: no such route.
    auto r = cli_->Get("/api/v1/devices/A/B/history");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 404);
    // A malformed escape is still refused before any route.
    r = cli_->Get("/api/v1/devices/A%2/history");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
}

// CSV injection (issue 29): names that a spreadsheet would run as formulas come out of every export as text (a
// leading '), headers included, while the numbers stay numbers (the negative angles of points.csv).
TEST_F(Records, EveryExportWritesAFormulaAsTextAndKeepsNumbers) {
    start_with_instruments("2099-12-31");
    auto b = body({"=1+1"}, "@L");
    b["operator"] = "-2+3";
    const auto id = start_run(b);
    wait_state(id, "completed");
    const auto check = [](const std::string& csv_text, const std::string& what, bool has_negative) {
        const auto t = tiltbench::daemon::parse_csv(csv_text, what);
        ASSERT_TRUE(t.table) << t.error;
        const auto formula = [](std::string_view c) {
            if (c.empty() || std::string_view("=+-@\t\r").find(c.front()) == std::string_view::npos) return false;
            char* end = nullptr;
            const std::string s(c);
            std::strtod(s.c_str(), &end);
            return *end != '\0';  // not a number
        };
        for (const auto& h : t.table->header) EXPECT_FALSE(formula(h)) << what << " header " << h;
        int negative = 0;
        for (std::size_t r = 0; r < t.table->row_count(); ++r)
            for (std::size_t c = 0; c < t.table->header.size(); ++c) {
                EXPECT_FALSE(formula(t.table->cell(r, c))) << what << " row " << r << ": " << t.table->cell(r, c);
                negative += t.table->cell(r, c).starts_with("-");
            }
        if (has_negative) {
            EXPECT_GT(negative, 0) << what << ": a negative number is written as it is";
        }
    };
    const auto devices = text("/api/v1/lots/@L/devices.csv");
    check(devices, "devices.csv", false);
    EXPECT_NE(devices.find("'=1+1"), std::string::npos) << devices;
    EXPECT_NE(devices.find("'-2+3"), std::string::npos) << devices;
    const auto history = text("/api/v1/devices/%3D1%2B1/history.csv");
    check(history, "history.csv", false);
    EXPECT_NE(history.find("'@L"), std::string::npos) << history;
    EXPECT_NE(history.find("'-2+3"), std::string::npos) << history;
    const auto points = text("/api/v1/sweeps/" + std::to_string(id) + "/points.csv");
    check(points, "points.csv", true);  // its angles from -110 deg
    EXPECT_NE(points.find("'=1+1_v"), std::string::npos) << points.substr(0, 600);
    const auto commented = text("/api/v1/sweeps/" + std::to_string(id) + "/points.csv?metadata=comments");
    check(commented, "points.csv?metadata=comments", true);
    EXPECT_NE(commented.find("# lot: '@L"), std::string::npos) << commented.substr(0, 600);
    check(text("/api/v1/lots/@L/devices.csv?metadata=comments"), "devices.csv?metadata=comments", false);
}
