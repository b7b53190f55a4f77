// The real tiltbench CLI against the real tiltbenchd: sweep start --follow,
// results, history, lot statistics, --json parsed, and every error path with
// its exit code.
#include <gtest/gtest.h>
#include <httplib.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>
#include <tuple>

#include "daemon_process.hpp"
#include "raw_db.hpp"
#include "tiltbench/core/format.hpp"

using nlohmann::json;
namespace fs = std::filesystem;

namespace {

std::string slurp(const fs::path& p) {
    std::ifstream in(p);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

struct Out {
    int code;
    std::string out, err;
};

class Cli : public ::testing::Test {
protected:
    void SetUp() override {
        char tmpl[] = "/tmp/tiltbench-cli-remote-XXXXXX";
        ASSERT_NE(mkdtemp(tmpl), nullptr);
        dir_ = tmpl;
        d_ = std::make_unique<tiltbench::testing_support::DaemonProcess>(TILTBENCHD, dir_.string(),
                                                                          std::vector<std::string>{"--virtual-time"});
        url_ = "http://127.0.0.1:" + std::to_string(d_->port);
    }
    void TearDown() override {
        d_.reset();
        fs::remove_all(dir_);
    }
    Out run(const std::string& args, bool token = true) {
        const std::string cmd = std::string(TILTBENCH_CLI) + " " + args + " --url " + url_ +
                                (token ? " --token-file " + (dir_ / "token").string() : " --token-file /nonexistent") + " >" +
                                (dir_ / "o").string() + " 2>" + (dir_ / "e").string() + " </dev/null";
        const int st = std::system(cmd.c_str());
        return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, slurp(dir_ / "o"), slurp(dir_ / "e")};
    }
    fs::path dir_;
    std::unique_ptr<tiltbench::testing_support::DaemonProcess> d_;
    std::string url_;
};

const char* kStart = "sweep start --device MA6 --device MA7 --device MA8 --lot L2015-06 --part MA-100 --profile quick";

}  // namespace

TEST_F(Cli, StartFollowResultsHistoryAndLotStatistics) {
    auto r = run(std::string(kStart) + " --follow");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("run 1 started"), std::string::npos);
    EXPECT_NE(r.out.find("point 69 of 69"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("MA8: 69 points, completed, verdict PASS"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("sine_fit"), std::string::npos);

    r = run("sweep show 1 --json");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto j = json::parse(r.out);
    EXPECT_EQ(j["state"], "completed");
    EXPECT_EQ(j["sweeps"].size(), 3u);

    r = run("device history MA7");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("device MA7, newest first"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("    1 completed   L2015-06   quick    -          sine_fit"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find(" PASS\n"), std::string::npos) << r.out;

    r = run("lot show L2015-06 --json");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(json::parse(r.out)["estimators"]["sine_fit"]["devices"], 3);
    r = run("lot list");
    EXPECT_NE(r.out.find("L2015-06       MA-100             3      3  20"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("100.0% (3/3)"), std::string::npos) << r.out;
    r = run("sweep points 1 --csv");
    EXPECT_EQ(r.code, 0);
    EXPECT_EQ(r.out.rfind("seq,time_utc,target_deg,angle_deg", 0), 0u) << r.out.substr(0, 300);
    r = run("sweep points 1 --with-metadata --bom");
    EXPECT_EQ(r.code, 0);
    EXPECT_EQ(r.out.rfind("\xEF\xBB\xBF# tiltbench points of run 1\n", 0), 0u) << r.out.substr(0, 300);
    EXPECT_NE(r.out.find("\n# lot: L2015-06\n"), std::string::npos);
    r = run("station --json");
    EXPECT_EQ(json::parse(r.out)["drivers"].size(), 3u);
}

// The lists with their filters, the lot against its spec, the exports and
// the audit trail, as a quality engineer reads them at a terminal.
TEST_F(Cli, ListsLotShowExportsAndTheAuditTrail) {
    const std::string quick = " --part MA-100 --profile quick --operator alice --no-follow";
    ASSERT_EQ(run("sweep start --device A001 --device A002 --device A003 --lot L-A" + quick).code, 0);
    ASSERT_EQ(run("sweep show 1 --json").code, 0);
    for (int i = 0; i < 200 && json::parse(run("sweep show 1 --json").out)["state"] != "completed"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_EQ(run("sweep start --device A001 --lot L-TYPO" + quick).code, 0);
    for (int i = 0; i < 200 && json::parse(run("sweep show 2 --json").out)["state"] != "completed"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    // A part with no limit: refused with the reason (exit 1), then swept without a verdict.
    auto r = run("sweep start --device X1 --lot L-X --part NEWP --profile quick --no-follow");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("part number 'NEWP' has no spec limit"), std::string::npos) << r.err;
    ASSERT_EQ(run("sweep start --device X1 --lot L-X --part NEWP --profile quick --no-verdict --no-follow").code, 0);
    for (int i = 0; i < 200 && json::parse(run("sweep show 3 --json").out)["state"] != "completed"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));

    r = run("sweep list");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("   run  started"), std::string::npos) << r.out;
    EXPECT_LT(r.out.find("\n     3  "), r.out.find("\n     1  "));  // newest first
    EXPECT_NE(r.out.find("L-A          MA-100       quick      alice        completed A001:PASS A002:PASS A003:PASS"),
              std::string::npos)
        << r.out;
    EXPECT_NE(r.out.find("X1:NO_VERDICT"), std::string::npos) << r.out;  // swept without a limit: its determination has no verdict
    r = run("sweep list --lot L-TYPO");
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 2) << r.out;
    r = run("sweep list --device A001 --limit 1");
    EXPECT_NE(r.out.find("(more: --before 2)"), std::string::npos) << r.out;
    r = run("sweep list --device A001 --before 2 --json");
    EXPECT_EQ(json::parse(r.out)["runs"].size(), 1u);
    EXPECT_EQ(run("sweep list --state sideways").code, 2);

    r = run("device list --prefix A00");
    EXPECT_NE(r.out.find("A001                 MA-100            2  "), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("L-TYPO"), std::string::npos);
    r = run("device history A001");
    EXPECT_NE(r.out.find("L-TYPO"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("L-A"), std::string::npos);  // the first run keeps its lot
    r = run("device history A001 --csv");
    EXPECT_NE(r.out.find("sweep_id,run_id,started_utc"), std::string::npos) << r.out;
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 3) << r.out;  // header, two sweeps

    r = run("lot list --part MA-100");
    EXPECT_NE(r.out.find("100.0% (3/3)"), std::string::npos) << r.out;
    EXPECT_EQ(r.out.find("L-X"), std::string::npos);
    r = run("lot show L-A");
    EXPECT_NE(r.out.find("lot L-A, part MA-100: 3 devices"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("spec: |E| <= 1.000 deg by sine_fit: 3 of 3 pass, yield 100.0%, Cpk "), std::string::npos) << r.out;
    EXPECT_LT(r.out.find("\nsine_fit"), r.out.find("\nharmonic_fit"));  // the judging one first, then the paper's order
    EXPECT_LT(r.out.find("\nanalytical_fit"), r.out.find("\ndifferential"));
    r = run("lot show L-X");
    EXPECT_NE(r.out.find("spec: no device of the lot was judged"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("not judged: X1"), std::string::npos);
    r = run("lot export L-A");
    EXPECT_EQ(r.out.rfind("serial,state,plan,quantity,value_deg,u_1sigma_deg,k,U_deg,limit_deg,rule,orientations_deg,reason,"
                          "determination_id,sweep_id,partner_sweep_id,run_id,estimator,misalignment_deg,uncertainty_1sigma_deg,",
                          0),
              0u)
        << r.out;
    EXPECT_NE(r.out.find("\nA003,PASS,single,E,"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find(",simple,0,,3,3,,1,sine_fit,"), std::string::npos) << r.out;  // rule, orientation, determination, sweep, run
    r = run("lot export L-A --with-metadata");
    EXPECT_EQ(r.out.rfind("# tiltbench lot L-A: ", 0), 0u) << r.out;
    EXPECT_NE(r.out.find("\n# column u_1sigma_deg: its standard uncertainty u, deg (1 sigma)\n"), std::string::npos) << r.out;
    r = run("lot export L-A --json");
    EXPECT_EQ(json::parse(r.out)["devices"].size(), 3u);
    r = run("part trend MA-100");
    EXPECT_NE(r.out.find("part MA-100, limit 1.000 deg"), std::string::npos) << r.out;
    EXPECT_LT(r.out.find("\nL-A "), r.out.find("\nL-TYPO "));

    r = run("audit");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("POST /api/v1/sweeps  refused 400  — part number 'NEWP' has no spec limit"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("POST /api/v1/sweeps  ok 202  run 3  — started without a verdict"), std::string::npos) << r.out;
    r = run("audit --run 1 --json");
    EXPECT_EQ(json::parse(r.out)["entries"].size(), 1u);
    r = run("sweep show 1");
    EXPECT_NE(r.out.find("run 1: completed, lot L-A, part MA-100, profile quick, operator alice"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("sine_fit (judged)"), std::string::npos);
    EXPECT_NE(r.out.find("A V     B V/g  CRB deg"), std::string::npos);
    EXPECT_NE(r.out.find("verdict PASS (sine_fit |E| "), std::string::npos);
}

TEST_F(Cli, ErrorPathsHaveTheirExitCodesAndSayWhatToDo) {
    auto r = run(kStart, false);
    EXPECT_EQ(r.code, 4);
    EXPECT_NE(r.err.find("give a token with --token-file: the service's token file, or a user's"), std::string::npos) << r.err;
    r = run("lot show nowhere");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("no lot 'nowhere'"), std::string::npos) << r.err;
    r = run("device history nobody");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("nobody"), std::string::npos) << r.err;
    r = run("sweep start --device MA6 --lot L --part P --profile sideways");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("no profile 'sideways'"), std::string::npos);
    // Another sweep running: a paused one holds the bench. (A manual fixture
    // with nobody at it: the run waits at its first prompt until answered, so
    // the pause lands whatever the machine's load; in virtual time a run
    // could end before `sweep pause` arrived.)
    d_.reset();
    auto manual = json::parse(slurp(fs::path(TILTBENCH_SOURCE_DIR) / "config/examples/station-prompt-sim.json"));
    manual["drivers"]["fixture"].erase("simulated_operator");
    std::ofstream(dir_ / "manual.json") << manual.dump();
    d_ = std::make_unique<tiltbench::testing_support::DaemonProcess>(
        TILTBENCHD, dir_.string(), std::vector<std::string>{"--config", (dir_ / "manual.json").string()});
    url_ = "http://127.0.0.1:" + std::to_string(d_->port);
    r = run("sweep start --device A1 --lot L --part MA-100 --no-follow");
    ASSERT_EQ(r.code, 0) << r.err;
    const std::string run_id = r.out.substr(4, r.out.find(' ', 4) - 4);  // "run N started"
    r = run("sweep pause " + run_id);
    EXPECT_EQ(r.code, 0);
    EXPECT_NE(r.out.find("run " + run_id + ": pause requested: it pauses after the point in progress"), std::string::npos) << r.out;
    r = run("sweep start --device B1 --lot L --part MA-100 --no-follow");
    EXPECT_EQ(r.code, 5);  // busy: run N is moving (at its prompt)
    EXPECT_NE(r.err.find("run " + run_id + " is "), std::string::npos) << r.err;
    EXPECT_EQ(run("prompt done").code, 0);  // the point is taken, then the pause holds
    for (int i = 0; i < 500 && json::parse(run("sweep show " + run_id + " --json").out).value("state", "") != "paused"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    r = run("sweep start --device B1 --lot L --part MA-100 --no-follow");
    EXPECT_EQ(r.code, 5);
    EXPECT_NE(r.err.find("is paused"), std::string::npos) << r.err;
    // Refused (1), not busy: the run in progress cannot be analysed again.
    r = run("sweep analyse " + run_id);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("run " + run_id + " is paused"), std::string::npos) << r.err;
    // The answer says what was asked, not the paused state the engine was still in.
    r = run("sweep abort " + run_id);
    EXPECT_EQ(r.code, 0);
    EXPECT_NE(r.out.find("run " + run_id + ": abort requested: the fixture stops, every point taken is kept (it was paused)"),
              std::string::npos) << r.out;
    std::string state;
    for (int i = 0; i < 500 && (state = json::parse(run("sweep show " + run_id + " --json").out).value("state", "")) != "aborted"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    EXPECT_EQ(state, "aborted");
    EXPECT_EQ(run("sweep").code, 2);  // usage
    EXPECT_EQ(run("sweep start --device A --lot L").code, 2);
    // Daemon gone.
    EXPECT_EQ(d_->terminate(), 0);
    r = run("station");
    EXPECT_EQ(r.code, 3);
    EXPECT_NE(r.err.find("cannot reach tiltbenchd at " + url_), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("systemctl start tiltbenchd"), std::string::npos);
}

// Something on the port that is not this CLI's tiltbenchd: a newer or older
// daemon, or another HTTP service. (A stand-in HTTP server: no tiltbenchd of
// another version exists to run.)
TEST(CliVersion, ADaemonOfAnotherVersionIsRefusedWithWhatToDo) {
    httplib::Server svr;
    std::string version = "0.12.0";
    svr.Get("/api/v1/health", [&](const httplib::Request&, httplib::Response& res) {
        res.set_content(version.empty() ? "{}" : json{{"status", "ok"}, {"version", version}}.dump(), "application/json");
    });
    const int port = svr.bind_to_any_port("127.0.0.1");
    std::thread t([&] { svr.listen_after_bind(); });
    auto run = [&] {
        const std::string err = "/tmp/tiltbench-cli-version.err";
        const int st = std::system((std::string(TILTBENCH_CLI) + " station --url http://127.0.0.1:" + std::to_string(port) +
                                    " > /dev/null 2> " + err)
                                       .c_str());
        std::ifstream in(err);
        std::stringstream ss;
        ss << in.rdbuf();
        std::remove(err.c_str());
        return std::pair{WIFEXITED(st) ? WEXITSTATUS(st) : -1, ss.str()};
    };
    auto [code, err] = run();
    EXPECT_EQ(code, 6);
    EXPECT_NE(err.find("tiltbenchd 0.12.0 is newer than this tiltbench 0.1.0: install matching versions"), std::string::npos) << err;
    version = "0.0.9";
    std::tie(code, err) = run();
    EXPECT_EQ(code, 6);
    EXPECT_NE(err.find("is older than this tiltbench"), std::string::npos) << err;
    version = "0.1.7";  // same major.minor: accepted (then the station answer is missing: refused, not a version error)
    std::tie(code, err) = run();
    EXPECT_NE(code, 6) << err;
    version = "";
    std::tie(code, err) = run();
    EXPECT_EQ(code, 6);
    EXPECT_NE(err.find("does not answer like tiltbenchd"), std::string::npos) << err;
    svr.stop();
    t.join();
}

// A reversal pair over the real daemon and CLI: the second run's devices are
// judged by their reversal result, `tiltbench fixture` and `GET
// /api/v1/fixture` show the pair's one offset (tested, current, its age),
// `tiltbench station` its line, and the lot statistics accept `reversal`.
TEST_F(Cli, AReversalPairIsJudgedByItsReversalAndTheFixtureShowsItsOffset) {
    auto r = run("fixture");
    ASSERT_EQ(r.code, 0) << r.err;
    // Applied by default; never measured, every single sweep's budget carries the bound.
    EXPECT_NE(r.out.find("fixture sim-plate: fixture offset: never measured by a consistent reversal pair; applied to "
                         "single-orientation sweeps; every single sweep's budget carries an unmeasured fixture offset of up "
                         "to +/-0.200 deg"),
              std::string::npos)
        << r.out;
    r = run("sweep start --device MA6 --device MA7 --lot L-P --part MA-100 --profile quick --no-follow");
    ASSERT_EQ(r.code, 0) << r.err;
    r = run("sweep follow 1");
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    r = run("sweep start --device MA6 --device MA7 --lot L-P --part MA-100 --profile quick --orientation 180 --partner 1 "
            "--follow");
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    EXPECT_NE(r.out.find("MA6: 69 points, completed, verdict PASS (reversal |E|"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("pair consistent (chi2 = "), std::string::npos) << r.out;
    // The devices' determinations: the pair's verdict, with its plan, value, u, U and rule.
    EXPECT_NE(r.out.find("determination 3 of MA6: PASS, reversal plan, E +"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("limit 1 deg by simple, false-accept probability "), std::string::npos) << r.out;

    r = run("fixture --json");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto f = json::parse(r.out);
    ASSERT_TRUE(f["current"].is_object()) << r.out;
    EXPECT_EQ(f["current"]["run_id"], 2);
    EXPECT_EQ(f["current"]["partner_run_id"], 1);
    EXPECT_EQ(f["current"]["devices"], 2);
    EXPECT_EQ(f["current"]["dof"], 1);
    EXPECT_TRUE(f["current"]["consistent"].get<bool>());
    EXPECT_FALSE(f["current"]["stale"].get<bool>());
    EXPECT_LT(f["current"]["age_days"].get<double>(), 1.0);
    ASSERT_EQ(f["history"].size(), 1u);
    r = run("fixture");
    EXPECT_NE(r.out.find("by runs 1+2; applied to single-orientation sweeps"), std::string::npos) << r.out;
    EXPECT_EQ(r.out.find("unmeasured fixture offset"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("consistent"), std::string::npos) << r.out;
    r = run("station");
    EXPECT_NE(r.out.find("  fixture offset "), std::string::npos) << r.out;

    r = run("lot show L-P --json");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto lot = json::parse(r.out);
    EXPECT_EQ(lot["spec"]["estimator"], "reversal");
    EXPECT_EQ(lot["estimators"]["reversal"]["devices"], 2);
    EXPECT_TRUE(lot["retests"].empty()) << lot["retests"].dump();  // the pair's 0 deg sweep is half the result, not a retest
    r = run("lot show L-P");
    EXPECT_NE(r.out.find("by reversal"), std::string::npos) << r.out;

    // The vector needs the other axis too; with the 90/270 pair it has it.
    r = run("device vector MA6");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("  y (90/270 deg): no consistent reversal pair"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("no vector: needs a consistent reversal pair at 90/270 deg"), std::string::npos) << r.out;
    ASSERT_EQ(run("sweep start --device MA6 --device MA7 --lot L-P --part MA-100 --profile quick --orientation 90 --follow").code, 0);
    ASSERT_EQ(run("sweep start --device MA6 --device MA7 --lot L-P --part MA-100 --profile quick --orientation 270 --partner 3 "
                  "--follow")
                  .code,
              0);
    r = run("device vector MA6 --json");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto v = json::parse(r.out);
    EXPECT_EQ(v["x"]["run_id"], 2);
    EXPECT_EQ(v["y"]["run_id"], 4);
    ASSERT_TRUE(v["vector"].is_object()) << r.out;
    EXPECT_NEAR(v["vector"]["magnitude_deg"].get<double>(),
                std::hypot(v["x"]["misalignment_deg"].get<double>(), v["y"]["misalignment_deg"].get<double>()), 1e-12);
    r = run("device vector MA6");
    EXPECT_NE(r.out.find("  |E| "), std::string::npos) << r.out;
    EXPECT_EQ(run("device vector NOPE").code, 1);
}

// tiltbench plan --station plans with the pace tiltbenchd measured on its
// latest completed sweep (the median gap between points), and says so.
TEST_F(Cli, PlanTakesTheStationsMeasuredPace) {
    auto r = run("plan --station --target-u 0.1 --noise-v 0.002 --sensitivity 0.1");
    EXPECT_EQ(r.code, 1) << r.out << r.err;
    EXPECT_NE(r.err.find("the station has no completed sweep to measure its pace from"), std::string::npos) << r.err;
    ASSERT_EQ(run("sweep start --device MA6 --lot L-T --part MA-100 --profile quick --follow").code, 0);
    r = run("station --json");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto t = json::parse(r.out)["timing"];
    ASSERT_TRUE(t.is_object()) << r.out;
    EXPECT_EQ(t["run_id"], 1);
    EXPECT_EQ(t["points"], 69);
    EXPECT_EQ(t["samples_per_point"], 8);
    // Points are stamped with the wall clock: in virtual time a run's 69 points pass in milliseconds.
    const double pace = t["seconds_per_point"].get<double>();
    EXPECT_GE(pace, 0.0);
    EXPECT_LT(pace, 1.0);
    r = run("plan --station --target-u 0.1 --noise-v 0.002 --sensitivity 0.1 --sample-s 0");
    EXPECT_EQ(r.code, 2) << r.err;  // a sample takes time
    r = run("plan --station --target-u 0.1 --noise-v 0.002 --sensitivity 0.1 --sample-s 0.00001");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find(tiltbench::strformat("timing from run 1: %.3f s a point", pace)), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("at 8 samples (median gap)"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("plan: -110..90 deg in"), std::string::npos) << r.out;
}

namespace {

// The campaign's remount prompt, once it is open (the CLI's `prompt show`).
std::string wait_for_remount(const std::function<Out()>& show) {
    for (int i = 0; i < 500; ++i) {
        const auto r = show();
        if (r.code == 0 && r.out.find("Remount") != std::string::npos) return r.out;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return "";
}

}  // namespace

// A campaign through the CLI against the real daemon: started, a sweep
// refused while it waits for the operator, the remount prompt answered with
// `prompt done`, followed to its end with each device's E_x; a bad list of
// orientations refused with its reason.
TEST_F(Cli, ACampaignRunsItsPairWithTheOperatorRemountingBetweenRuns) {
    auto r = run("campaign start --device MA6 --device MA7 --lot L-C --part MA-100 --profile quick --orientations 0,90 --no-follow");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("orientations: orientation 0 has no partner: a campaign sweeps reversal pairs, so 180 must be in it too"),
              std::string::npos)
        << r.err;
    r = run("campaign start --device MA6 --device MA7 --lot L-C --part MA-100 --profile quick --orientations 0,180 --no-follow");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(r.out, "campaign 1 started\n");
    const auto prompt = wait_for_remount([&] { return run("prompt show"); });
    ASSERT_NE(prompt, "") << run("campaign show 1").out;
    EXPECT_NE(prompt.find("Remount MA6, MA7 at 180 deg on the plate (campaign 1, step 2 of 2), then answer done"), std::string::npos)
        << prompt;
    // While it waits for the operator, the bench is the campaign's.
    r = run(std::string(kStart) + " --no-follow");
    EXPECT_EQ(r.code, 5);
    EXPECT_NE(r.err.find("campaign 1 is in progress and starts its own runs"), std::string::npos) << r.err;
    r = run("campaign show 1");
    EXPECT_NE(r.out.find("campaign 1: remount, lot L-C, part MA-100, at 0, 180 deg"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("step 1:   0 deg  run 1  completed"), std::string::npos) << r.out;
    r = run("prompt done");
    EXPECT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find(": remounted, the next run starts"), std::string::npos) << r.out;
    r = run("campaign follow 1");
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    EXPECT_NE(r.out.find("campaign 1: completed"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("step 2: 180 deg  run 2  completed"), std::string::npos) << r.out;
    const auto j = json::parse(run("campaign show 1 --json").out);
    ASSERT_EQ(j["results"].size(), 2u);
    for (const auto& d : j["results"]) {
        ASSERT_TRUE(d["x"].is_object()) << d.dump();
        EXPECT_EQ(d["x"]["run_id"], 2);
        EXPECT_TRUE(d["y"].is_null());
        EXPECT_NE(r.out.find(d["serial"].get<std::string>() + " "), std::string::npos) << r.out;
    }
    EXPECT_NE(run("campaign list").out.find("campaign 1  completed"), std::string::npos);
    // The run's own record says it is the pair's second, its partner found by the campaign.
    const auto run2 = json::parse(run("sweep show 2 --json").out);
    EXPECT_EQ(run2["sweeps"][0]["partner_sweep_id"], json::parse(run("sweep show 1 --json").out)["sweeps"][0]["id"]);
}

// A stop while the operator remounts: after the restart the campaign is
// interrupted; `campaign resume` asks for the remount again and finishes.
TEST_F(Cli, ACampaignCutOffByAStopIsResumedAfterTheRestart) {
    ASSERT_EQ(run("campaign start --device MA6 --lot L-C --part MA-100 --profile quick --orientations 90,270 --no-follow").code, 0);
    ASSERT_NE(wait_for_remount([&] { return run("prompt show"); }), "");
    ASSERT_EQ(d_->terminate(), 0);
    d_ = std::make_unique<tiltbench::testing_support::DaemonProcess>(TILTBENCHD, dir_.string(),
                                                                      std::vector<std::string>{"--virtual-time"});
    url_ = "http://127.0.0.1:" + std::to_string(d_->port);
    auto r = run("campaign show 1");
    EXPECT_NE(r.out.find("campaign 1: interrupted"), std::string::npos) << r.out;
    r = run("campaign resume 1");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto prompt = wait_for_remount([&] { return run("prompt show"); });
    EXPECT_NE(prompt.find("at 270 deg"), std::string::npos) << prompt;
    ASSERT_EQ(run("prompt done").code, 0);
    r = run("campaign follow 1");
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    EXPECT_NE(r.out.find("campaign 1: completed"), std::string::npos) << r.out;
    const auto j = json::parse(run("campaign show 1 --json").out);
    EXPECT_TRUE(j["results"][0]["y"].is_object()) << j.dump();
    // The audit trail has the campaign's requests.
    EXPECT_NE(run("audit").out.find("POST /api/v1/campaigns/1/resume"), std::string::npos);
}

// A record stored before the text rule (issue 29) may hold an ESC or a bidirectional control: `sweep show` and
// `audit` print it as a visible \uXXXX, so it can neither drive the operator's terminal nor reorder the line.
TEST_F(Cli, AnOlderRecordsControlCharactersNeverReachTheTerminal) {
    ASSERT_EQ(run("sweep start --device A001 --lot L-A --part MA-100 --profile quick --operator alice --no-follow").code, 0);
    for (int i = 0; i < 200 && json::parse(run("sweep show 1 --json").out)["state"] != "completed"; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    {
        tiltbench::testing_support::RawDb raw((dir_ / "t.db").string());
        raw.bypass_triggers();
        ASSERT_EQ(raw.exec("UPDATE runs SET calibration_override = 'due' || char(27) || '[2J', operator = 'al' || char(0x202E) || 'ice'"), 0);
        ASSERT_EQ(raw.exec("UPDATE audit SET reason = 'x' || char(27) || ']0;owned' || char(7)"), 0);
    }
    const auto show = run("sweep show 1");
    ASSERT_EQ(show.code, 0) << show.err;
    EXPECT_EQ(show.out.find('\x1b'), std::string::npos) << show.out;
    EXPECT_EQ(show.out.find("\u202E"), std::string::npos) << show.out;
    EXPECT_NE(show.out.find("overridden: due\\u001B[2J"), std::string::npos) << show.out;
    EXPECT_NE(show.out.find("al\\u202Eice"), std::string::npos) << show.out;
    const auto audit = run("audit");
    ASSERT_EQ(audit.code, 0) << audit.err;
    EXPECT_EQ(audit.out.find('\x1b'), std::string::npos) << audit.out;
    EXPECT_EQ(audit.out.find('\x07'), std::string::npos) << audit.out;
    EXPECT_NE(audit.out.find("x\\u001B]0;owned\\u0007"), std::string::npos) << audit.out;
}

// tiltbench user: add with the password on stdin (and a PIN), list, a token
// for a script printed alone on stdout, whoami with it, a 403 with its exit
// code, disable and enable; the audit trail names who asked.
TEST_F(Cli, UserCommandsManagePeopleThroughTheApi) {
    const auto with_stdin = [&](const std::string& input, const std::string& args) {
        std::ofstream(dir_ / "in") << input;
        const std::string cmd = std::string(TILTBENCH_CLI) + " " + args + " --url " + url_ + " --token-file " +
                                (dir_ / "token").string() + " >" + (dir_ / "o").string() + " 2>" + (dir_ / "e").string() +
                                " <" + (dir_ / "in").string();
        const int st = std::system(cmd.c_str());
        return Out{WIFEXITED(st) ? WEXITSTATUS(st) : -1, slurp(dir_ / "o"), slurp(dir_ / "e")};
    };
    auto r = with_stdin("olga's password\n", "user add olga --role operator --password-stdin");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("olga  operator  last sign-in never"), std::string::npos) << r.out;
    r = with_stdin("emil's password\n2468\n", "user add emil --role engineer --password-stdin --pin");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("emil  engineer  PIN"), std::string::npos) << r.out;
    r = with_stdin("short\n", "user add x --role operator --password-stdin");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("password: a password needs at least 8 bytes"), std::string::npos) << r.err;
    r = run("user add y --role operator");  // stdin is /dev/null, not a terminal
    EXPECT_EQ(r.code, 2);
    EXPECT_NE(r.err.find("give --password-stdin"), std::string::npos) << r.err;
    r = run("user list");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_LT(r.out.find("emil  engineer"), r.out.find("olga  operator")) << r.out;
    r = run("user token olga --label nightly");
    ASSERT_EQ(r.code, 0) << r.err;
    ASSERT_EQ(r.out.size(), 4u + 64u + 1u) << r.out;  // "tbu_", 64 hex digits, a newline: nothing else on stdout
    {
        std::ofstream t(dir_ / "olga.token");
        t << r.out;
    }
    fs::permissions(dir_ / "olga.token", fs::perms::owner_read | fs::perms::owner_write);
    const std::string as_olga = " --url " + url_ + " --token-file " + (dir_ / "olga.token").string();
    const auto olga = [&](const std::string& args) {
        const int st = std::system((std::string(TILTBENCH_CLI) + " " + args + as_olga + " >" + (dir_ / "o").string() + " 2>" +
                                    (dir_ / "e").string() + " </dev/null").c_str());
        return Out{WIFEXITED(st) ? WEXITSTATUS(st) : -1, slurp(dir_ / "o"), slurp(dir_ / "e")};
    };
    r = olga("user whoami");
    EXPECT_EQ(r.out, "olga, operator (acting as operator), by api_token\n") << r.err;
    r = olga("user list");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("GET /api/v1/users needs the admin privilege (role admin); olga acts as operator"), std::string::npos) << r.err;
    ASSERT_EQ(run("user disable olga").code, 0);
    r = olga("user whoami");
    EXPECT_EQ(r.code, 4);
    EXPECT_NE(r.err.find("user olga is disabled"), std::string::npos) << r.err;
    ASSERT_EQ(run("user enable olga").code, 0);
    EXPECT_EQ(olga("user whoami").code, 0);
    r = run("audit");
    EXPECT_NE(r.out.find("token-file  127.0.0.1:"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("POST /api/v1/users/olga/disable  ok 200"), std::string::npos) << r.out;
    EXPECT_EQ(r.out.find("olga's password"), std::string::npos) << r.out;
}

// --url and --token-file left out: the station config's "api" (--config FILE,
// else $TILTBENCH_CONFIG), as the README says; a config with errors is refused
// by name, never replaced by the built-in 8470 silently.
TEST_F(Cli, UrlAndTokenFileDefaultToTheStationConfigs) {
    auto config = json::parse(slurp(fs::path(TILTBENCH_SOURCE_DIR) / "config/tiltbench.json"));
    config["api"]["listen"] = "0.0.0.0";  // a wildcard listen: the CLI goes to loopback
    config["api"]["port"] = d_->port;
    config["api"]["token_file"] = (dir_ / "token").string();
    std::ofstream(dir_ / "station.json") << config.dump();
    const auto bare = [&](const std::string& args, const std::string& env = "") {
        const std::string cmd = env + " " + std::string(TILTBENCH_CLI) + " " + args + " >" + (dir_ / "o").string() + " 2>" +
                                (dir_ / "e").string() + " </dev/null";
        const int st = std::system(cmd.c_str());
        return Out{WIFEXITED(st) ? WEXITSTATUS(st) : -1, slurp(dir_ / "o"), slurp(dir_ / "e")};
    };
    // A mutating command: the token from the config's token file is accepted.
    auto r = bare("sweep start --device MA6 --lot L-CFG --part MA-100 --profile quick --no-follow --config " + (dir_ / "station.json").string());
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("run 1 started"), std::string::npos) << r.out;
    r = bare("station", "TILTBENCH_CONFIG=" + (dir_ / "station.json").string());
    EXPECT_EQ(r.code, 0) << r.err;
    // --url given, the token file still the config's.
    r = bare("sweep show 1 --json --url " + url_ + " --config " + (dir_ / "station.json").string());
    EXPECT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(json::parse(r.out).value("lot", ""), "L-CFG");
    // A config with errors: exit 2, its name and its error, nothing sent.
    config["api"]["port"] = "eighty";
    std::ofstream(dir_ / "bad.json") << config.dump();
    r = bare("station --config " + (dir_ / "bad.json").string());
    EXPECT_EQ(r.code, 2);
    EXPECT_NE(r.err.find("the station config " + (dir_ / "bad.json").string() + " has errors"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("api.port"), std::string::npos) << r.err;
    r = bare("station --config " + (dir_ / "missing.json").string());
    EXPECT_EQ(r.code, 2);
    EXPECT_NE(r.err.find("missing.json"), std::string::npos) << r.err;
    // Offline commands read no config.
    r = bare("analyze " + (fs::path(TILTBENCH_SOURCE_DIR) / "config/examples/ma6-sweep.csv").string() + " --config " + (dir_ / "bad.json").string());
    EXPECT_EQ(r.code, 0) << r.err;
}
