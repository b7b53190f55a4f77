// A verdict belongs to a device's determination, and it is right (issue 27):
// the real tiltbenchd over HTTP in virtual time, on a simulated bench of eight
// DUTs of known misalignment with the inclinometer mounted 0.15 deg off the
// plate (a fixture offset f = -0.15 deg). Each case is one that certified a
// reject as PASS, or hid what a person must know, before determinations.
#include <gtest/gtest.h>
#include <httplib.h>

#include <sys/wait.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "daemon_fixture.hpp"
#include "tiltbench/config/config.hpp"

using nlohmann::json;
using tiltbench::testing_support::Daemon;

namespace {

constexpr double kMountDeg = 0.15;  // the inclinometer's zero: every sweep sees E + f, f = -0.15 deg

// Truth per slot A..H: E_x and E_y (deg). Slot G holds a 2.0 deg reject.
struct Truth {
    double ex, ey;
};
const Truth kTruth[8] = {{0.30, 0.10}, {-0.20, 0.05}, {0.45, -0.30}, {0.10, 0.20},
                         {-0.35, 0.00}, {0.25, -0.10}, {2.00, 0.10}, {0.05, 0.40}};

// The embedded default bench with eight DUTs (slot k on channel k); `edit` changes the JSON before it is written.
json eight_slot_config(unsigned seed, const std::function<void(json&)>& edit = {}) {
    auto j = json::parse(tiltbench::config::default_station_json());
    j["drivers"]["inclinometer"]["zero_offset_deg"] = kMountDeg;
    j["drivers"]["inclinometer"]["seed"] = seed;
    j["drivers"]["accelerometer"]["seed"] = seed + 1000;
    json duts = json::array(), slots = json::array();
    for (int k = 0; k < 8; ++k) {
        duts.push_back({{"name", "D" + std::to_string(k)}, {"offset_v", 2.0 + 0.05 * k}, {"sensitivity_v_per_g", 0.1},
                        {"misalignment_deg", kTruth[k].ex}, {"misalignment_y_deg", kTruth[k].ey}, {"noise_v", 0.002}});
        slots.push_back({{"slot", std::string(1, static_cast<char>('A' + k))}, {"channel", k}});
    }
    j["drivers"]["accelerometer"]["duts"] = duts;
    j["duts"] = slots;
    j["limits"] = json::array({{{"part_number", "MA-100"}, {"max_abs_misalignment_deg", 1.0}},
                               {{"part_number", "MA-REV"}, {"max_abs_misalignment_deg", 1.0}, {"plan", "reversal"}},
                               {{"part_number", "MA-MAG"}, {"max_abs_misalignment_deg", 1.0}, {"quantity", "magnitude"}}});
    if (edit) edit(j);
    return j;
}

class Determinations : public Daemon {
protected:
    // (Re)start the daemon on this config (the database and token stay).
    void start_with(const json& config) {
        d_.reset();
        const auto path = (dir_ / "station.json").string();
        std::ofstream(path) << config.dump();
        start({"--config", path, "--virtual-time"});
    }
    json sweep(const json& devices, const std::string& lot, const std::string& part, int orientation = 0,
               std::optional<long long> partner = std::nullopt) {
        json body = {{"devices", devices}, {"lot", lot}, {"part_number", part}, {"profile", "quick"}, {"orientation", orientation}};
        if (partner) body["partner"] = *partner;
        const auto [status, j] = post("/api/v1/sweeps", body.dump());
        EXPECT_EQ(status, 202) << j.dump();
        if (status != 202) return {};
        return wait_state(j["id"].get<long long>(), "completed", 120);
    }
    // The determination the run made for `serial`.
    static json made_for(const json& run, const std::string& serial) {
        for (const auto& d : run["determinations"])
            if (d["serial"] == serial) return d;
        ADD_FAILURE() << "run " << run.value("id", 0) << " made no determination for " << serial << ": " << run["determinations"].dump();
        return {};
    }
    static json member(const json& lot_devices, const std::string& serial) {
        for (const auto& d : lot_devices["devices"])
            if (d["serial"] == serial) return d;
        ADD_FAILURE() << serial << " is not in the lot: " << lot_devices.dump();
        return {};
    }
    // The tiltbench CLI against this daemon: exit code, stdout and stderr.
    struct Out {
        int code = -1;
        std::string out, err;
    };
    Out tiltbench(const std::string& args) {
        const auto o = (dir_ / "cli.out").string(), e = (dir_ / "cli.err").string();
        const std::string cmd = std::string(TILTBENCH_CLI) + " " + args + " --url http://127.0.0.1:" + std::to_string(d_->port) +
                                " --token-file " + (dir_ / "token").string() + " >" + o + " 2>" + e + " </dev/null";
        const int st = std::system(cmd.c_str());
        const auto slurp = [](const std::string& path) {
            std::ifstream in(path);
            return std::string(std::istreambuf_iterator<char>(in), {});
        };
        return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, slurp(o), slurp(e)};
    }
    std::string text(const std::string& path) {
        auto r = cli_->Get(path.c_str());
        EXPECT_TRUE(r) << path;
        if (!r) return "";
        EXPECT_EQ(r->status, 200) << path << ": " << r->body;
        return r->body;
    }
};

}  // namespace

// Before: the web form and the REST array dropped empty slots, so a serial
// typed only in slot G was swept as slot A, read slot A's DUT (E +0.43) and
// passed; the DUT in slot G is a 2.0 deg reject.
TEST_F(Determinations, ASerialInSlotGIsSweptOnSlotGsChannelAndItsRejectFails) {
    start_with(eight_slot_config(7));
    auto run = sweep({{"G", "SN7"}}, "L-SLOT", "MA-100");
    ASSERT_EQ(run["sweeps"].size(), 1u);
    EXPECT_EQ(run["sweeps"][0]["channel"], "G");
    const auto d = made_for(run, "SN7");
    EXPECT_EQ(d["state"], "fail") << d.dump();
    EXPECT_EQ(d["kind"], "single");
    EXPECT_EQ(d["quantity"], "E");
    // E + f = 2.00 - 0.15, no offset measured yet: within its u (the unmeasured offset's bound in it) of the truth.
    EXPECT_NEAR(d["value_deg"].get<double>(), 2.0, 3 * d["u_deg"].get<double>());
    EXPECT_GT(d["u_deg"].get<double>(), 0.2 / std::sqrt(3.0));

    // The array form fills slots in order, null leaving one empty.
    run = sweep(json::array({"SA", nullptr, "SC"}), "L-SLOT", "MA-100");
    ASSERT_EQ(run["sweeps"].size(), 2u);
    EXPECT_EQ(run["sweeps"][0]["device"], "SA");
    EXPECT_EQ(run["sweeps"][0]["channel"], "A");
    EXPECT_EQ(run["sweeps"][1]["device"], "SC");
    EXPECT_EQ(run["sweeps"][1]["channel"], "C");
    EXPECT_EQ(made_for(run, "SC")["state"], "pass");

    // Unknown slots are refused with their names and the station's; nothing is started.
    auto [status, j] = post("/api/v1/sweeps", json{{"devices", {{"Z", "X1"}, {"Q", "X2"}, {"A", "X3"}}}, {"lot", "L-SLOT"},
                                                   {"part_number", "MA-100"}}
                                                  .dump());
    EXPECT_EQ(status, 400);
    EXPECT_EQ(j["detail"], "devices: no DUT slot 'Q', 'Z' on this station (its slots: A, B, C, D, E, F, G, H)") << j.dump();
    std::tie(status, j) = post("/api/v1/sweeps", R"({"devices": {"G": 7}, "lot": "L", "part_number": "MA-100"})");
    EXPECT_EQ(status, 400);
    EXPECT_NE(j["detail"].get<std::string>().find("devices.G: must be a serial"), std::string::npos) << j.dump();
    EXPECT_EQ(get("/api/v1/sweeps")["runs"].size(), 2u);
}

// Before: an unpaired 180 deg sweep was judged on its raw phase, -E + f: a
// +0.42 device read -0.76 deg. Now a part judged by E gets the E it measures,
// the orientation's sign undone; a part judged by a reversal pair waits for
// the partner (pending), and the pair, when it comes, supersedes the wait.
TEST_F(Determinations, AnUnpairedHalfTurnIsJudgedOnItsEOrWaitsForItsPartner) {
    start_with(eight_slot_config(11));
    auto run = sweep({{"C", "U-C"}}, "L-180", "MA-100", 180);
    auto d = made_for(run, "U-C");
    EXPECT_EQ(d["state"], "pass") << d.dump();
    // E_x = +0.45: at 180 deg the sweep sees -0.45 - 0.15; undone, +0.60 (the offset still in, within its bound).
    EXPECT_NEAR(d["value_deg"].get<double>(), kTruth[2].ex, 3 * d["u_deg"].get<double>()) << d.dump();
    EXPECT_GT(d["value_deg"].get<double>(), 0.0);
    double raw = 0;
    for (const auto& e : run["sweeps"][0]["estimates"])
        if (e["estimator"] == "sine_fit") raw = e["misalignment_deg"];
    EXPECT_NEAR(d["value_deg"].get<double>(), -raw, 1e-12);

    // A reversal part: the half turn alone is pending, naming the partner it needs.
    run = sweep({{"G", "U-G"}}, "L-180R", "MA-REV", 0);
    d = made_for(run, "U-G");
    EXPECT_EQ(d["state"], "pending") << d.dump();
    EXPECT_NE(d["reason"].get<std::string>().find("waiting for this sweep's reversal partner at 180 deg"), std::string::npos);
    const auto first = run["id"].get<long long>();
    run = sweep({{"G", "U-G"}}, "L-180R", "MA-REV", 180, first);
    d = made_for(run, "U-G");
    EXPECT_EQ(d["kind"], "reversal");
    EXPECT_EQ(d["state"], "fail") << d.dump();  // E_x 2.0 on a 1.0 part
    EXPECT_NEAR(d["value_deg"].get<double>(), 2.0, 3 * d["u_deg"].get<double>());
    EXPECT_EQ(d["sweeps"].size(), 2u);
    const auto pending = get("/api/v1/devices/U-G/determinations")["determinations"];
    ASSERT_EQ(pending.size(), 2u);
    EXPECT_EQ(pending[0]["supersedes"], pending[1]["id"]);
    EXPECT_EQ(get("/api/v1/determinations/" + std::to_string(pending[1]["id"].get<long long>()))["superseded_by"], pending[0]["id"]);
    // The lot's member is the pair's; the pending half is no retest.
    const auto lot = get("/api/v1/lots/L-180R");
    EXPECT_EQ(lot["devices"], 1);
    EXPECT_EQ(lot["spec"]["judged"], 1);
    EXPECT_EQ(lot["spec"]["passed"], 0);
    EXPECT_TRUE(lot["retests"].empty()) << lot["retests"].dump();
}

// Before: a pair with one device remounted between its runs was shown FAIL
// for all eight (yield 0 %), the mis-mounted one not named. Now the pair's
// suspect is named and has no verdict; the others, consistent without it, keep theirs.
TEST_F(Determinations, AnInconsistentPairNamesTheMisMountedDeviceAndTheOthersKeepTheirs) {
    const json serials = {{"A", "P-A"}, {"B", "P-B"}, {"C", "P-C"}, {"D", "P-D"},
                          {"E", "P-E"}, {"F", "P-F"}, {"G", "P-G"}, {"H", "P-H"}};
    start_with(eight_slot_config(21));
    const auto first = sweep(serials, "L-PAIR", "MA-100", 0);
    // Slot D's device remounted 1.5 deg off for the half turn: its offset sits 0.75 deg from the others'.
    start_with(eight_slot_config(22, [](json& j) { j["drivers"]["accelerometer"]["duts"][3]["misalignment_deg"] = 0.10 - 1.5; }));
    const auto second = sweep(serials, "L-PAIR", "MA-100", 180, first["id"].get<long long>());
    const auto suspect = made_for(second, "P-D");
    EXPECT_EQ(suspect["state"], "no_verdict") << suspect.dump();
    EXPECT_NE(suspect["reason"].get<std::string>().find("mis-mounted or moved between the runs"), std::string::npos)
        << suspect["reason"];
    for (const auto& [slot, serial] : serials.items()) {
        if (serial == "P-D") continue;
        const auto d = made_for(second, serial);
        const int k = slot[0] - 'A';
        EXPECT_EQ(d["kind"], "reversal");
        EXPECT_EQ(d["state"], std::fabs(kTruth[k].ex) <= 1.0 ? "pass" : "fail") << serial << ": " << d.dump();
        EXPECT_NEAR(d["value_deg"].get<double>(), kTruth[k].ex, 4 * d["u_deg"].get<double>()) << serial;
    }
    // The lot: the suspect is unjudged, never a failure; the G reject fails; yield 6 of 7.
    const auto lot = get("/api/v1/lots/L-PAIR");
    EXPECT_EQ(lot["spec"]["judged"], 7);
    EXPECT_EQ(lot["spec"]["passed"], 6);
    ASSERT_EQ(lot["spec"]["undecided"].size(), 1u);
    EXPECT_EQ(lot["spec"]["undecided"][0]["serial"], "P-D");
    EXPECT_EQ(lot["spec"]["undecided"][0]["state"], "no_verdict");
    ASSERT_EQ(lot["spec"]["failures"].size(), 1u);
    EXPECT_EQ(lot["spec"]["failures"][0]["serial"], "P-G");
}

// Before: a two-axis campaign's lot took each device's last sweep (the 270
// deg one, whose reversal is E_y): a device with E_x 1.98 showed PASS with
// |E| 0.064, yield 100 %. Now the campaign is one determination per device,
// judged on the part's quantity; its steps are pending and not retests.
TEST_F(Determinations, ATwoAxisCampaignIsJudgedWholeAndItsEx2DegDeviceFailsOnLotCsvAndCertificate) {
    start_with(eight_slot_config(31, [](json& j) { j["drivers"]["accelerometer"]["duts"][6]["misalignment_deg"] = 1.98; }));
    const json devices = {{"A", "C-A"}, {"G", "C-G"}, {"H", "C-H"}};
    for (const char* part : {"MA-100", "MA-MAG"}) {
        const std::string lot = std::string("L-CAMP-") + part;
        const auto [status, started] = post("/api/v1/campaigns", json{{"devices", devices}, {"lot", lot}, {"part_number", part},
                                                                      {"profile", "quick"}, {"orientations", {0, 90, 180, 270}}}
                                                                     .dump());
        ASSERT_EQ(status, 202) << started.dump();
        const auto id = started["id"].get<long long>();
        // Answer each remount prompt until the campaign completes.
        json c;
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(240);
        while (std::chrono::steady_clock::now() < until) {
            c = get("/api/v1/campaigns/" + std::to_string(id));
            if (c["state"] == "completed" || c["state"] == "failed" || c["state"] == "aborted") break;
            if (const auto r = cli_->Get("/api/v1/prompts/current"); r && r->status == 200) {  // 404: none waiting
                const auto p = json::parse(r->body, nullptr, false);
                if (p.is_object() && p.value("kind", "") == "remount")
                    post("/api/v1/prompts/" + std::to_string(p["id"].get<long long>()), R"({"action": "done"})");
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        ASSERT_EQ(c["state"], "completed") << c.dump();
        const auto hist = get("/api/v1/devices/C-G/determinations")["determinations"];
        ASSERT_GE(hist.size(), 4u);
        const auto& d = hist[0];
        EXPECT_EQ(d["kind"], "two_axis") << d.dump();
        EXPECT_EQ(d["state"], "fail") << d.dump();
        EXPECT_EQ(d["sweeps"].size(), 4u);
        EXPECT_EQ(d["quantity"], std::string(part) == "MA-MAG" ? "magnitude" : "E");
        const double want = std::string(part) == "MA-MAG" ? std::hypot(1.98, kTruth[6].ey) : 1.98;
        EXPECT_NEAR(d["value_deg"].get<double>(), want, 4 * d["u_deg"].get<double>());
        for (std::size_t k = 1; k < 4; ++k) EXPECT_EQ(hist[k]["state"], "pending") << hist[k].dump();
        // The lot, its CSV and the device's certificate say FAIL; the steps are no retests.
        const auto stats = get("/api/v1/lots/" + lot);
        EXPECT_EQ(stats["spec"]["judged"], 3);
        EXPECT_EQ(stats["spec"]["passed"], 2);
        EXPECT_TRUE(stats["retests"].empty()) << stats["retests"].dump();
        ASSERT_EQ(stats["spec"]["failures"].size(), 1u);
        EXPECT_EQ(stats["spec"]["failures"][0]["serial"], "C-G");
        const auto csv = text("/api/v1/lots/" + lot + "/devices.csv");
        const auto row = csv.substr(csv.find("\nC-G,") + 1, csv.find('\n', csv.find("\nC-G,") + 1) - csv.find("\nC-G,") - 1);
        EXPECT_NE(row.find(",FAIL,"), std::string::npos) << row;
        EXPECT_NE(row.find(",two_axis,"), std::string::npos) << row;
        EXPECT_EQ(member(get("/api/v1/lots/" + lot + "/devices.json"), "C-G")["result"], "FAIL");
        const auto cert = text("/api/v1/devices/C-G/certificate");
        EXPECT_NE(cert.find("FAIL"), std::string::npos);
        EXPECT_EQ(cert.find("PASS"), std::string::npos) << "the certificate of a failed device shows PASS";
        EXPECT_NE(cert.find("two_axis"), std::string::npos);
        // Every list of sweeps shows each step by the campaign's determination (the 0 deg sweep passes on its own:
        // E_y of C-G is small), the device list by the device's latest.
        const auto runs = get("/api/v1/sweeps?limit=4&lot=" + lot)["runs"];
        ASSERT_EQ(runs.size(), 4u);
        for (const auto& r : runs)
            for (const auto& s : r["sweeps"])
                if (s["device"] == "C-G") {
                    ASSERT_TRUE(s["determination"].is_object()) << s.dump();
                    EXPECT_EQ(s["determination"]["id"], d["id"]) << s.dump();
                    EXPECT_EQ(s["determination"]["state"], "fail") << s.dump();
                }
        const auto history = get("/api/v1/devices/C-G/history?limit=4")["sweeps"];
        ASSERT_EQ(history.size(), 4u);
        for (const auto& s : history) EXPECT_EQ(s["determination"]["state"], "fail") << s.dump();
        const auto hcsv = text("/api/v1/devices/C-G/history.csv");
        const auto line = hcsv.substr(hcsv.find('\n', hcsv.find("sweep_id,")) + 1);
        EXPECT_NE(line.substr(0, line.find('\n')).find(",FAIL,"), std::string::npos) << hcsv;
        const auto listed = get("/api/v1/devices?prefix=C-G")["devices"];
        ASSERT_EQ(listed.size(), 1u);
        EXPECT_EQ(listed[0]["last_state"], "fail");
        EXPECT_EQ(listed[0]["last_pass"], false);
        // The histogram draws what was judged: for the magnitude part, |E|.
        const auto svg = text("/api/v1/lots/" + lot + "/plots/histogram.svg");
        EXPECT_NE(svg.find(std::string(part) == "MA-MAG" ? "spec |E| (magnitude) &lt;= 1 deg: 1 outside" : "spec |E| &lt;= 1 deg: 1 outside"),
                  std::string::npos)
            << svg.substr(0, 1500);
    }
}

// Before: a retest 1.5 deg from the device's history (a mis-mount) was taken
// as its result without a word. Now it is put to review with both values,
// and an engineer's answer, audited, decides it.
TEST_F(Determinations, ARetestFarFromTheDevicesHistoryGoesToReviewAndAnEngineerDecides) {
    start_with(eight_slot_config(41));
    auto run = sweep({{"A", "R-A"}}, "L-RT", "MA-100");
    const auto before = made_for(run, "R-A");
    EXPECT_EQ(before["state"], "pass");
    start_with(eight_slot_config(42, [](json& j) { j["drivers"]["accelerometer"]["duts"][0]["misalignment_deg"] = 0.30 + 1.5; }));
    run = sweep({{"A", "R-A"}}, "L-RT", "MA-100");
    const auto d = made_for(run, "R-A");
    EXPECT_EQ(d["state"], "review") << d.dump();
    const std::string why = d["reason"];
    EXPECT_NE(why.find("differs from determination " + std::to_string(before["id"].get<long long>())), std::string::npos) << why;
    EXPECT_NE(why.find("an engineer must accept or reject it"), std::string::npos) << why;
    EXPECT_EQ(d["detail"]["review"]["rule_state"], "fail");
    // Unjudged in the lot meanwhile.
    auto lot = get("/api/v1/lots/L-RT");
    EXPECT_EQ(lot["spec"]["judged"], 0);
    EXPECT_EQ(lot["spec"]["undecided"][0]["state"], "review");
    const std::string id = std::to_string(d["id"].get<long long>());
    const auto path = "/api/v1/determinations/" + id + "/review";
    // The engineer's queue has it (review and no verdict by default); the pass it would supersede is not in review.
    const auto ids_in = [&](const std::string& query) {
        std::vector<long long> out;
        const json q = get("/api/v1/determinations" + query);
        for (const auto& x : q["determinations"]) out.push_back(x["id"].get<long long>());
        return out;
    };
    EXPECT_EQ(ids_in(""), std::vector<long long>{d["id"].get<long long>()});
    EXPECT_EQ(ids_in("?state=pass"), std::vector<long long>{}) << "superseded by the retest: not open";
    EXPECT_EQ(get("/api/v1/determinations?state=maybe", 400)["detail"],
              "state: 'maybe' is not one of pass, fail, no_verdict, pending, review");
    // The CLI shows it and says how to answer.
    auto shown = tiltbench("determination show " + id);
    EXPECT_EQ(shown.code, 0) << shown.err;
    EXPECT_NE(shown.out.find("determination " + id + " of R-A: REVIEW, single plan, E +"), std::string::npos) << shown.out;
    EXPECT_NE(shown.out.find("tiltbench determination review " + id + " --accept | --reject --note TEXT"), std::string::npos)
        << shown.out;
    auto [status, j] = post(path, R"({"decision": "reject"})");
    EXPECT_EQ(status, 400) << j.dump();  // a rejection says why
    shown = tiltbench("determination review " + id + " --reject");
    EXPECT_EQ(shown.code, 1) << shown.out;
    EXPECT_NE(shown.err.find("note: say why the result is rejected"), std::string::npos) << shown.err;
    EXPECT_EQ(tiltbench("determination review " + id).code, 2);  // neither --accept nor --reject
    EXPECT_EQ(tiltbench("determination review " + id + " --accept --reject").code, 2);
    std::tie(status, j) = post(path, R"({"decision": "accept", "note": "remounted and measured by hand: it is tilted"})", false);
    EXPECT_EQ(status, 401);
    shown = tiltbench("determination review " + id + " --accept --note 'remounted and measured by hand: it is tilted' --json");
    ASSERT_EQ(shown.code, 0) << shown.err;
    j = json::parse(shown.out, nullptr, false);
    EXPECT_EQ(j["state"], "fail");
    EXPECT_EQ(j["supersedes"], d["id"]);
    EXPECT_EQ(j["detail"]["reviewed"]["decision"], "accept");
    EXPECT_EQ(j["detail"]["reviewed"]["note"], "remounted and measured by hand: it is tilted");
    const auto answer = j["id"].get<long long>();
    EXPECT_EQ(ids_in(""), std::vector<long long>{}) << "answered: out of the queue";
    EXPECT_EQ(ids_in("?state=pass,fail&unsigned=1"), std::vector<long long>{answer}) << "decided, waiting for a signature";
    std::tie(status, j) = post(path, R"({"decision": "reject", "note": "again"})");
    EXPECT_EQ(status, 409) << j.dump();  // answered already: superseded
    shown = tiltbench("determination list R-A");
    EXPECT_EQ(shown.code, 0) << shown.err;
    const auto answer_at = shown.out.find(": FAIL, single plan"), review_at = shown.out.find(": REVIEW, single plan"),
               pass_at = shown.out.find(": PASS, single plan");
    EXPECT_TRUE(answer_at < review_at && review_at < pass_at) << shown.out;  // newest first
    EXPECT_NE(shown.out.find("supersedes " + id), std::string::npos) << shown.out;
    // The run lists both, in the order decided: the page shows a device's latest (the answer).
    const auto after = get("/api/v1/sweeps/" + std::to_string(run["id"].get<long long>()))["determinations"];
    ASSERT_EQ(after.size(), 2u);
    EXPECT_EQ(after[0]["state"], "review");
    EXPECT_EQ(after[1]["state"], "fail");
    EXPECT_GT(after[1]["id"].get<long long>(), after[0]["id"].get<long long>());
    lot = get("/api/v1/lots/L-RT");
    EXPECT_EQ(lot["spec"]["judged"], 1);
    EXPECT_EQ(lot["spec"]["passed"], 0);
    const auto audit = get("/api/v1/audit?limit=10")["entries"];
    int reviews = 0;
    for (const auto& a : audit)
        if (a["action"] == "POST " + path) ++reviews;
    EXPECT_EQ(reviews, 5);  // every answer, refused or not, the 401 at the door too (issue 31: who tried what), the CLI's too
}

// A DUT whose output is dead (stuck at 4.98 V, its rail) cannot be
// analysed: before, its sweep failed and it had no determination, so the lot
// left it out (a 100 % yield without it). Now it has no verdict, with the
// reason, and the lot lists it unjudged; the good device beside it is judged.
TEST_F(Determinations, ADeadOutputIsListedWithoutAVerdictNeverLeftOutOfTheLot) {
    start_with(eight_slot_config(51, [](json& j) { j["drivers"]["accelerometer"]["duts"][3]["stuck_v"] = 4.98; }));
    json body = {{"devices", {{"A", "DEAD-A"}, {"D", "DEAD-D"}}}, {"lot", "L-DEAD"}, {"part_number", "MA-100"}, {"profile", "quick"}};
    const auto [status, j] = post("/api/v1/sweeps", body.dump());
    ASSERT_EQ(status, 202) << j.dump();
    const auto run = wait_state(j["id"].get<long long>(), "failed", 120);
    ASSERT_EQ(run["state"], "failed") << run.dump();
    EXPECT_EQ(made_for(run, "DEAD-A")["state"], "pass");
    const auto dead = get("/api/v1/devices/DEAD-D/determinations")["determinations"];
    ASSERT_EQ(dead.size(), 1u);
    EXPECT_EQ(dead[0]["state"], "no_verdict") << dead[0].dump();
    const std::string why = dead[0]["reason"];
    EXPECT_NE(why.find("could not be analysed"), std::string::npos) << why;
    EXPECT_NE(why.find("measure it again"), std::string::npos) << why;
    const auto lot = get("/api/v1/lots/L-DEAD");
    EXPECT_EQ(lot["devices"], 2);
    EXPECT_EQ(lot["spec"]["judged"], 1);
    ASSERT_EQ(lot["spec"]["undecided"].size(), 1u) << lot.dump();
    EXPECT_EQ(lot["spec"]["undecided"][0]["serial"], "DEAD-D");
    EXPECT_EQ(member(get("/api/v1/lots/L-DEAD/devices.json"), "DEAD-D")["result"], "NO_VERDICT");
}

// A campaign aborted between its steps: before, each device's first step
// stayed pending for ever. Now each becomes no verdict, naming the campaign
// and why; the lot counts none of them as judged.
TEST_F(Determinations, AnAbortedCampaignLeavesNoDeviceWaiting) {
    start_with(eight_slot_config(61));
    const json devices = {{"A", "AB-A"}, {"B", "AB-B"}};
    const auto [status, started] = post("/api/v1/campaigns", json{{"devices", devices}, {"lot", "L-ABORT"}, {"part_number", "MA-100"},
                                                                  {"profile", "quick"}, {"orientations", {0, 180}}}
                                                                 .dump());
    ASSERT_EQ(status, 202) << started.dump();
    const auto id = std::to_string(started["id"].get<long long>());
    // Until the first step is done and the remount prompt waits.
    bool prompted = false;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (!prompted && std::chrono::steady_clock::now() < until) {
        if (const auto r = cli_->Get("/api/v1/prompts/current"); r && r->status == 200)
            prompted = json::parse(r->body, nullptr, false).value("kind", "") == "remount";
        if (!prompted) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_TRUE(prompted);
    for (const char* serial : {"AB-A", "AB-B"})
        EXPECT_EQ(get(std::string("/api/v1/devices/") + serial + "/determinations")["determinations"][0]["state"], "pending");
    const auto [aborted, answer] = post("/api/v1/campaigns/" + id + "/abort", "{}");
    ASSERT_LT(aborted, 300) << answer.dump();
    json c;
    for (int i = 0; i < 500; ++i) {
        c = get("/api/v1/campaigns/" + id);
        if (c.value("state", "") == "aborted") break;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_EQ(c["state"], "aborted") << c.dump();
    for (const char* serial : {"AB-A", "AB-B"}) {
        const auto dets = get(std::string("/api/v1/devices/") + serial + "/determinations")["determinations"];
        ASSERT_EQ(dets.size(), 2u) << serial;
        EXPECT_EQ(dets[0]["state"], "no_verdict") << dets[0].dump();
        EXPECT_EQ(dets[0]["supersedes"], dets[1]["id"]);
        const std::string why = dets[0]["reason"];
        EXPECT_NE(why.find("campaign " + id + " aborted"), std::string::npos) << why;
        EXPECT_NE(why.find("(campaign aborted by the operator)"), std::string::npos) << why;
        EXPECT_NE(why.find("plan is incomplete; start it again"), std::string::npos) << why;
    }
    const auto lot = get("/api/v1/lots/L-ABORT");
    EXPECT_EQ(lot["devices"], 2);
    EXPECT_EQ(lot["spec"]["judged"], 0);
    EXPECT_EQ(lot["spec"]["undecided"].size(), 2u);
}
