// The operator prompt flow of `tiltbench sweep start` on a real
// pseudo-terminal against the real tiltbenchd with a manual (prompt) fixture
// on the simulated bench: the prompt and the live reading appear, a point is
// taken when the reading settles and on Enter, `a` aborts the run, Ctrl-C
// asks and detaches.
#include <gtest/gtest.h>
#include <httplib.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <thread>

#include "daemon_process.hpp"
#include "tiltbench/daemon/csv.hpp"
#include "files.hpp"
#include "pty_process.hpp"

using nlohmann::json;
namespace fs = std::filesystem;
using tiltbench::testing_support::DaemonProcess;
using tiltbench::testing_support::PtyProcess;

namespace {

// The shipped manual-fixture example with five points, a short hold and the
// simulated operator ending `operator_error_deg` off target (beyond the
// 0.5 deg tolerance: the reading never settles and only Enter takes a point).
class Prompt : public ::testing::Test {
protected:
    void start(double operator_error_deg) {
        char tmpl[] = "/tmp/tiltbench-cli-prompt-XXXXXX";
        ASSERT_NE(mkdtemp(tmpl), nullptr);
        dir_ = tmpl;
        auto j = json::parse(tiltbench::testing_support::read_file(std::string(TILTBENCH_SOURCE_DIR) +
                                                                   "/config/examples/station-prompt-sim.json"));
        j["drivers"]["fixture"]["settle_s"] = 0.3;
        j["drivers"]["fixture"]["simulated_operator"] = {{"slew_deg_per_s", 1000}, {"error_deg", operator_error_deg}};
        j["profiles"][0]["ranges"] = json::array({{{"from_deg", -110}, {"to_deg", 90}, {"step_deg", 50}}});
        j["profiles"][0].erase("dense");
        std::ofstream((dir_ / "station.json").string()) << j.dump(2);
        d_ = std::make_unique<DaemonProcess>(TILTBENCHD, dir_.string(), std::vector<std::string>{"--config", (dir_ / "station.json").string()});
        url_ = "http://127.0.0.1:" + std::to_string(d_->port);
    }
    void TearDown() override {
        d_.reset();
        fs::remove_all(dir_);
    }
    std::unique_ptr<PtyProcess> cli() {
        return std::make_unique<PtyProcess>(std::vector<std::string>{
            TILTBENCH_CLI, "sweep", "start", "--device", "H1", "--device", "H2", "--device", "H3", "--lot", "LP", "--part",
            "MA-100", "--url", url_, "--token-file", (dir_ / "token").string()});
    }
    json run_state(int id) {
        httplib::Client c("127.0.0.1", d_->port);
        auto r = c.Get(("/api/v1/sweeps/" + std::to_string(id)).c_str());
        return r ? json::parse(r->body) : json();
    }
    fs::path dir_;
    std::unique_ptr<DaemonProcess> d_;
    std::string url_;
};

}  // namespace

TEST_F(Prompt, PointsAreTakenWhenTheReadingSettlesWithTheProgressBar) {
    start(0.2);
    auto p = cli();
    ASSERT_TRUE(p->wait_for("prompt 1: Tilt to -110.0 deg and hold")) << p->screen();
    ASSERT_TRUE(p->wait_for("prompt 1: settled")) << p->screen();
    // The live reading as the operator held it (-109.8, give or take the 0.1° resolution), within tolerance.
    EXPECT_TRUE(std::regex_search(p->screen(), std::regex("Tilt to -110\\.0° — now -109\\.[789]0°, hold…"))) << p->screen();
    ASSERT_TRUE(p->wait_for("] 1/5")) << p->screen();  // the progress bar, redrawn in place
    EXPECT_EQ(p->wait_exit(60), 0) << p->screen();
    for (int k = 1; k <= 5; ++k) EXPECT_NE(p->screen().find("prompt " + std::to_string(k) + ": settled"), std::string::npos) << k;
    // The bar is drawn over itself (\r, erase line), not scrolled: point k of n, now → target, state, time.
    EXPECT_TRUE(std::regex_search(p->screen(), std::regex("\r\x1b\\[K\\[#+-*\\] [1-5]/5 [-+][0-9.]+° → [-+][0-9.]+° "
                                                          "(moving|settling|sampling|analysing) [0-9]{2}:[0-9]{2}")))
        << p->screen();
    EXPECT_NE(p->screen().find("H3: 5 points, completed"), std::string::npos) << p->screen();
    EXPECT_EQ(run_state(1)["state"], "completed");
    // Each prompt once: the one waiting when following began is not shown again when the stream replays it.
    for (int k = 1; k <= 5; ++k) {
        const std::string line = "prompt " + std::to_string(k) + ": Tilt to";
        const auto first = p->screen().find(line);
        EXPECT_EQ(p->screen().find(line, first + 1), std::string::npos) << k << "\n" << p->screen();
    }
}

TEST_F(Prompt, EnterTakesThePointWhenTheReadingCannotSettle) {
    start(3.0);  // the operator stops 3 deg off: never within tolerance
    auto p = cli();
    for (int k = 1; k <= 5; ++k) {
        const std::string id = std::to_string(k);
        ASSERT_TRUE(p->wait_for("prompt " + id + ": Tilt to")) << p->screen();
        const auto at = p->screen().size();
        // The reading where the operator came to rest, 3 deg past the target, is shown as not within tolerance (no
        // "hold"). On the way there the operator passes through the target, and a reading taken in that moment is
        // rightly shown as within: so only the readings at rest are judged.
        const double rest_deg = -110.0 + 50.0 * (k - 1) + 3.0;
        const std::regex reading("now ([-+][0-9]+\\.[0-9]+)°(, hold…)?");
        int at_rest = 0, held = 0;
        const auto count = [&](const std::string& s) {
            at_rest = held = 0;
            for (std::sregex_iterator it(s.begin() + static_cast<std::ptrdiff_t>(at), s.end(), reading), end; it != end; ++it) {
                if (std::fabs(std::stod((*it)[1].str()) - rest_deg) > 0.3) continue;
                ++at_rest;
                if ((*it)[2].matched) ++held;
            }
            return at_rest >= 1;
        };
        ASSERT_TRUE(p->wait_until(count, 30)) << p->screen().substr(at);
        EXPECT_EQ(held, 0) << p->screen().substr(at);
        p->type("\r");
        ASSERT_TRUE(p->wait_for("prompt " + id + ": confirmed")) << p->screen();
    }
    EXPECT_EQ(p->wait_exit(60), 0) << p->screen();
    const auto run = run_state(1);
    ASSERT_EQ(run["state"], "completed") << run.dump();
    for (const auto& s : run["sweeps"]) EXPECT_EQ(s["points"], 5);
    // The points are where the operator really was: 3 deg past each target.
    httplib::Client c("127.0.0.1", d_->port);
    const auto csv = c.Get("/api/v1/sweeps/1/points.csv");
    ASSERT_TRUE(csv);
    const auto table = tiltbench::daemon::parse_csv(csv->body, "points.csv");
    ASSERT_TRUE(table.table) << table.error;
    ASSERT_GT(table.table->row_count(), 0u);
    EXPECT_EQ(table.table->cell(0, static_cast<std::size_t>(table.table->column("target_deg"))), "-110");
    EXPECT_NEAR(std::stod(std::string(table.table->cell(0, static_cast<std::size_t>(table.table->column("angle_deg"))))), -107.0, 0.05)
        << csv->body.substr(0, 400);
}

TEST_F(Prompt, AAbortsTheRunAndKeepsItsPoints) {
    start(3.0);
    auto p = cli();
    ASSERT_TRUE(p->wait_for("prompt 1: Tilt to")) << p->screen();
    p->type("\r");
    ASSERT_TRUE(p->wait_for("prompt 2: Tilt to")) << p->screen();
    p->type("a");
    ASSERT_TRUE(p->wait_for("aborting run 1")) << p->screen();
    EXPECT_EQ(p->wait_exit(30), 7) << p->screen();  // the run ended other than completed
    EXPECT_NE(p->screen().find("run 1: aborted"), std::string::npos) << p->screen();
    const auto run = run_state(1);
    EXPECT_EQ(run["state"], "aborted");
    for (const auto& s : run["sweeps"]) EXPECT_EQ(s["points"], 1);  // the point taken stays
}

TEST_F(Prompt, CtrlCAsksThenDetachesAndTheRunGoesOn) {
    start(3.0);
    auto p = cli();
    ASSERT_TRUE(p->wait_for("prompt 1: Tilt to")) << p->screen();
    EXPECT_FALSE(p->cooked());  // keys one at a time while following
    p->type("\x03");
    ASSERT_TRUE(p->wait_for("abort the run (a), detach and leave it running (d), or go on following (Enter)?")) << p->screen();
    p->type("\r");  // go on following: the run is untouched
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    EXPECT_EQ(p->screen().find("prompt 1: confirmed"), std::string::npos);
    p->type("\r");  // and Enter answers the prompt again
    ASSERT_TRUE(p->wait_for("prompt 1: confirmed")) << p->screen();
    ASSERT_TRUE(p->wait_for("prompt 2: Tilt to")) << p->screen();
    p->type("\x03");
    ASSERT_TRUE(p->wait_for("go on following (Enter)?", 30, p->screen().rfind("prompt 2: Tilt to"))) << p->screen();
    p->type("d");
    EXPECT_EQ(p->wait_exit(30), 8) << p->screen();
    EXPECT_NE(p->screen().find("detached: run 1 goes on; `tiltbench sweep follow 1` shows it again"), std::string::npos);
    EXPECT_TRUE(p->cooked());
    // The run still waits at its prompt.
    const auto run = run_state(1);
    EXPECT_NE(run["state"], "aborted");
    EXPECT_NE(run["state"], "completed");
    httplib::Client c("127.0.0.1", d_->port);
    const auto cur = c.Get("/api/v1/prompts/current");
    ASSERT_TRUE(cur);
    EXPECT_EQ(cur->status, 200);
    EXPECT_EQ(json::parse(cur->body)["id"], 2);
}

// Without a terminal: `prompt show` / `prompt done` answer from another shell,
// and `sweep follow` picks the run up again, in plain lines.
TEST_F(Prompt, PromptCommandsAndFollowWithoutATerminal) {
    start(3.0);
    auto sh = [&](const std::string& args, const std::string& out) {
        const int st = std::system((std::string(TILTBENCH_CLI) + " " + args + " --url " + url_ + " --token-file " +
                                    (dir_ / "token").string() + " > " + (dir_ / out).string() + " 2>&1 < /dev/null")
                                       .c_str());
        return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    };
    auto text = [&](const std::string& out) { return tiltbench::testing_support::read_file((dir_ / out).string()); };
    ASSERT_EQ(sh("sweep start --device H1 --lot LP --part MA-100 --no-follow", "start"), 0) << text("start");
    for (int i = 0; i < 100 && sh("prompt show", "show") != 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    EXPECT_NE(text("show").find("prompt 1: Tilt to -110.0 deg and hold (now "), std::string::npos) << text("show");
    ASSERT_EQ(sh("prompt done", "done"), 0) << text("done");
    EXPECT_EQ(text("done"), "prompt 1: point taken\n");
    EXPECT_EQ(sh("prompt done 1", "again"), 1);  // answered already
    EXPECT_NE(text("again").find("prompt 1 is not the one waiting"), std::string::npos) << text("again");
    // Follow in the background; answer the other four prompts from here.
    const std::string follow = "(" + std::string(TILTBENCH_CLI) + " sweep follow 1 --url " + url_ + " > " + (dir_ / "follow").string() +
                               " 2>&1 < /dev/null; echo $? > " + (dir_ / "follow.rc").string() + ") &";
    ASSERT_EQ(std::system(follow.c_str()), 0);
    for (int k = 2; k <= 5; ++k) {
        int rc = 1;
        for (int i = 0; i < 200 && (rc = sh("prompt done " + std::to_string(k), "d")) != 0; ++i)
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        ASSERT_EQ(rc, 0) << k << ": " << text("d");
    }
    for (int i = 0; i < 200 && text("follow.rc").empty(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    EXPECT_EQ(text("follow.rc"), "0\n") << text("follow");
    const auto f = text("follow");
    EXPECT_NE(f.find("prompt 3: Tilt to -10.0 deg and hold (`tiltbench prompt done 3` takes the point now)"), std::string::npos) << f;
    EXPECT_NE(f.find("prompt 3: confirmed"), std::string::npos) << f;
    EXPECT_NE(f.find("point 5 of 5: target +90.00 deg"), std::string::npos) << f;
    EXPECT_EQ(f.find("\x1b["), std::string::npos);  // no terminal escapes in plain output
    EXPECT_NE(f.find("H1: 5 points, completed"), std::string::npos) << f;
    // Every answer is in the audit trail, the refused one too, each with its run.
    ASSERT_EQ(sh("audit --json", "audit"), 0) << text("audit");
    const auto audit = json::parse(text("audit"))["entries"];
    int answered = 0, refused = 0;
    for (const auto& e : audit) {
        if (e["action"].get<std::string>().rfind("POST /api/v1/prompts/", 0) != 0) continue;
        EXPECT_EQ(e["run_id"], 1) << e.dump();
        EXPECT_EQ(e["detail"]["action"], "done");
        (e["outcome"] == "ok" ? answered : refused) += 1;
        if (e["outcome"] != "ok") {
            EXPECT_NE(e["reason"].get<std::string>().find("is not the one waiting"), std::string::npos) << e.dump();
        }
    }
    EXPECT_EQ(answered, 5) << audit.dump(1);
    EXPECT_GE(refused, 1);
}

// The daemon going away while a run is followed: the follower says so and
// exits 3 (unreachable) at its next check of the run, and does not hang.
TEST_F(Prompt, FollowEndsWhenTheDaemonGoes) {
    start(3.0);  // waits at its first prompt
    auto p = std::make_unique<PtyProcess>(std::vector<std::string>{
        TILTBENCH_CLI, "sweep", "start", "--device", "H1", "--lot", "LP", "--part", "MA-100", "--url", url_, "--token-file",
        (dir_ / "token").string()});
    ASSERT_TRUE(p->wait_for("prompt 1: Tilt to")) << p->screen();
    EXPECT_EQ(d_->terminate(), 0);
    EXPECT_EQ(p->wait_exit(20), 3) << p->screen();  // -1 would be a hang
    EXPECT_NE(p->screen().find("cannot reach tiltbenchd at " + url_), std::string::npos) << p->screen();
    EXPECT_TRUE(p->cooked());
}
