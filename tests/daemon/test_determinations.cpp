// Determinations (issue 27): the decision rules as pure functions, and
// Monte Carlo runs of the engine in virtual time against the simulator's
// truth (each DUT's E_x, E_y; the inclinometer 0.15 deg off the plate): a
// reject never passes, and value ± u covers the truth as often as a 1-sigma
// interval should.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "engine_fixture.hpp"
#include "files.hpp"
#include "mounted_station.hpp"
#include "tiltbench/daemon/determination.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;
using db::DeterminationState;
using nlohmann::json;
namespace det = tiltbench::daemon::determination;

namespace {

daemon::SweepRequest request(int orientation_deg, std::vector<std::string> devices, std::optional<std::int64_t> partner = std::nullopt,
                             const std::string& lot = "L-MC", const std::string& part = "MA-100") {
    return {std::move(devices), lot, part, "quick", "mc", orientation_deg, partner, true, ""};
}

std::int64_t run_to_end(daemon::Engine& engine, const daemon::SweepRequest& rq) {
    const auto id = engine.start(rq);
    if (!engine.wait_idle(600.0) || engine.progress().state != daemon::State::completed)
        throw std::runtime_error("run " + std::to_string(id) + " ended " + daemon::to_string(engine.progress().state));
    return id;
}

// The run's determination of each device, by serial.
std::map<std::string, db::Determination> made(db::Store& store, std::int64_t run) {
    std::map<std::string, db::Determination> out;
    for (const auto& d : store.run_determinations(run)) out[d.serial] = d;
    return out;
}

// Eight DUTs of E_x `ex`, one perhaps remounted (mounted_station.hpp), and a guard-banded part MA-GB.
config::Station eight(unsigned seed, const std::vector<double>& ex, int shimmed = -1, double shim_deg = 0.0) {
    return eight_dut_station(seed, ex, shimmed, shim_deg, [](json& j) {
        j["limits"].push_back({{"part_number", "MA-GB"}, {"max_abs_misalignment_deg", 1.0}, {"verdict_rule", "guard_band"}});
    });
}

}  // namespace

// ---- the rules, as pure functions ------------------------------------------------------------

TEST(DecisionRule, SimpleJudgesTheValueAndGuardBandHasItsThirdOutcome) {
    EXPECT_EQ(det::decide(0.99, 0.05, 0.1, 1.0, "simple").state, DeterminationState::pass);
    EXPECT_EQ(det::decide(-1.01, 0.05, 0.1, 1.0, "simple").state, DeterminationState::fail);
    // Guard band: pass only when |v| + U ≤ L, fail only when |v| − U > L, no verdict between.
    EXPECT_EQ(det::decide(0.89, 0.05, 0.1, 1.0, "guard_band").state, DeterminationState::pass);
    EXPECT_EQ(det::decide(-0.95, 0.05, 0.1, 1.0, "guard_band").state, DeterminationState::no_verdict);
    EXPECT_EQ(det::decide(1.05, 0.05, 0.1, 1.0, "guard_band").state, DeterminationState::no_verdict);
    EXPECT_EQ(det::decide(-1.11, 0.05, 0.1, 1.0, "guard_band").state, DeterminationState::fail);
    const auto within = det::decide(1.05, 0.05, 0.1, 1.0, "guard_band");
    EXPECT_NE(within.reason.find("within U = 0.100 deg of the limit 1.000 deg"), std::string::npos) << within.reason;
    // The false-accept probability of a pass: P(|X| > L), X ~ N(v, u²).
    const auto p = det::decide(0.9, 0.05, 0.1, 1.0, "simple");
    ASSERT_TRUE(p.false_accept_probability);
    EXPECT_NEAR(*p.false_accept_probability, 0.5 * std::erfc(2.0 / std::sqrt(2.0)) + 0.5 * std::erfc(38.0 / std::sqrt(2.0)), 1e-12);
    EXPECT_NEAR(det::probability_outside(1.0, 0.1, 1.0), 0.5, 1e-12);
    EXPECT_NEAR(det::probability_outside(0.0, 0.5, 1.0), std::erfc(2.0 / std::sqrt(2.0)), 1e-12);  // both tails
    EXPECT_NEAR(det::probability_outside(0.0, 0.5, 1.0, true), 0.5 * std::erfc(2.0 / std::sqrt(2.0)), 1e-12);
    EXPECT_FALSE(det::decide(1.2, 0.05, 0.1, 1.0, "simple").false_accept_probability);
}

// The suspects of an inconsistent pair: its standardised residuals, the worst
// taken out while the rest disagree; when no few explain it, none keeps a verdict.
TEST(PairStanding, TheMisMountedDeviceIsTheSuspectAndTheRestAgreeWithoutIt) {
    std::vector<est::Reversal> pair;
    for (int i = 0; i < 8; ++i) pair.push_back({0.1 * i, 0.1, -0.15 + 0.01 * (i % 3 - 1), 0.1, 0.0});
    auto s = det::pair_standing(pair);
    EXPECT_TRUE(s.rest_consistent);
    for (bool b : s.suspect) EXPECT_FALSE(b);
    pair[5].fixture_offset_deg = -0.15 + 0.75;  // remounted 1.5 deg off for its second run
    s = det::pair_standing(pair);
    EXPECT_TRUE(s.rest_consistent);
    for (int i = 0; i < 8; ++i) EXPECT_EQ(s.suspect[i], i == 5) << i;
    EXPECT_GT(s.z[5], 5.0);
    ASSERT_TRUE(s.rest);
    EXPECT_TRUE(s.rest->consistent);
    // Two of eight off: both named, the six agree.
    pair[2].fixture_offset_deg = -0.15 - 0.9;
    s = det::pair_standing(pair);
    EXPECT_TRUE(s.rest_consistent);
    EXPECT_TRUE(s.suspect[2] && s.suspect[5]);
    // Scattered everywhere (half of them far): no few explain it; none is judged, the furthest named.
    for (int i = 0; i < 8; ++i) pair[i].fixture_offset_deg = (i % 2 ? 1.0 : -1.0) * (0.5 + 0.1 * i);
    s = det::pair_standing(pair);
    EXPECT_FALSE(s.rest_consistent);
    EXPECT_EQ(std::count(s.suspect.begin(), s.suspect.end(), true), 1);
    // A two-device pair that disagrees cannot say which moved.
    s = det::pair_standing({{0.1, 0.05, -0.15, 0.05, 0.0}, {0.2, 0.05, 0.6, 0.05, 0.0}});
    EXPECT_FALSE(s.rest_consistent);
}

// A two-axis magnitude part: E_x 2.0 fails however E_y lies; a max_component part fails on either component.
TEST(Determine, ATwoAxisPartFailsOnItsQuantityAndAnUnfinishedPlanIsPending) {
    config::SpecLimit mag{"MAG", 1.0, "sine_fit", "simple"};
    mag.quantity = config::Quantity::magnitude;
    mag.plan = config::Plan::two_axis;
    det::Evidence x, y;
    x.sweep_id = 2;
    x.sweeps = {1, 2};
    x.orientation_deg = 0;
    x.estimator = "reversal";
    x.value_deg = 2.0;
    x.u_deg = 0.05;
    x.expanded_u_deg = 0.1;
    y = x;
    y.sweep_id = 4;
    y.sweeps = {3, 4};
    y.orientation_deg = 90;
    y.value_deg = -0.1;
    det::Inputs in;
    in.limit = &mag;
    in.pair = y;
    in.other_pair = x;
    auto d = det::determine(in);
    EXPECT_EQ(d.kind, db::DeterminationKind::two_axis);
    EXPECT_EQ(d.quantity, db::Quantity::magnitude);
    EXPECT_EQ(d.state, DeterminationState::fail);
    EXPECT_NEAR(*d.value_deg, std::hypot(2.0, 0.1), 1e-12);
    EXPECT_EQ(d.sweep_ids, (std::vector<std::int64_t>{1, 2, 3, 4}));
    auto maxc = mag;
    maxc.quantity = config::Quantity::max_component;
    in.limit = &maxc;
    x.value_deg = 0.3;
    y.value_deg = -1.4;
    in.other_pair = x;
    in.pair = y;
    d = det::determine(in);
    EXPECT_EQ(d.state, DeterminationState::fail) << d.reason;
    EXPECT_NEAR(*d.value_deg, -1.4, 1e-12);
    // One axis only: waiting for the other pair.
    in.other_pair.reset();
    d = det::determine(in);
    EXPECT_EQ(d.state, DeterminationState::pending);
    EXPECT_NE(d.reason.find("waiting for a 0/180 reversal pair"), std::string::npos) << d.reason;
    // A campaign still going: pending whatever its data.
    in.other_pair = x;
    in.waiting_deg = {270};
    in.campaign_id = 4;
    d = det::determine(in);
    EXPECT_EQ(d.state, DeterminationState::pending);
    EXPECT_EQ(d.reason, "campaign 4: waiting for 270 deg");
}

// ---- Monte Carlo against the truth ------------------------------------------------------------

// 100 pairs (200 runs) of eight devices, two of them rejects (|E_x| 1.2 and
// 1.6 on a 1.0 guard-banded part), and in every fourth pair one device
// remounted 2 deg off for the half turn (its offset 1 deg, about 10 u, from
// the others': the χ² test's power is 1 to many places). A reject never
// passes (a guard band passes only |E| + U ≤ L; under the simple rule a reject
// 2u beyond the limit passes about 2 % of the time, as its false-accept
// probability says: the first run of this test saw one), the remounted device
// is named and gets no verdict, and the others' value ± u covers E_x 68.3 % of
// the time: over about 790 results (n ≥ 700) the binomial sd is 1.7 %, and the
// devices of a pair share the angle readings' error, so ±4 % (2.3 sd).
TEST(DeterminationMonteCarlo, PairsNeverPassARejectAndValuePlusMinusUCoversTheTruth) {
    TempDir dir("tiltbench-det-pairs");
    const std::string path = (dir.path() / "pairs.db").string();
    const std::vector<double> ex = {0.10, -0.30, 1.20, 0.45, -1.60, 0.00, 0.70, -0.85};
    const std::vector<std::string> serials = {"P0", "P1", "P2", "P3", "P4", "P5", "P6", "P7"};
    drv::VirtualClock clock;
    constexpr int kPairs = 100;
    int results = 0, covered = 0, false_passes = 0, big_rejects = 0, rejects_judged = 0, shims = 0, shim_named = 0;
    for (int k = 0; k < kPairs; ++k) {
        const std::string lot = "L-P" + std::to_string(k);
        std::int64_t first = 0;
        {
            const auto station = eight(300 + 2 * k, ex);  // the engine keeps a reference: it outlives it
            OwnEngine own(station, clock, path);
            first = run_to_end(*own.engine, request(0, serials, std::nullopt, lot, "MA-GB"));
        }
        const int shimmed = k % 4 == 0 ? (k / 4) % 8 : -1;
        const auto station = eight(301 + 2 * k, ex, shimmed, 2.0);
        OwnEngine own(station, clock, path);
        const auto second = run_to_end(*own.engine, request(180, serials, first, lot, "MA-GB"));
        for (const auto& [serial, d] : made(own.store, second)) {
            const int i = serial[1] - '0';
            EXPECT_EQ(d.kind, db::DeterminationKind::reversal);
            if (d.state == DeterminationState::pass && std::fabs(ex[i]) > 1.0) {
                ++false_passes;
                ADD_FAILURE() << "pair " << k << ": reject " << serial << " (E_x " << ex[i] << ") passed: " << *d.value_deg << " +- "
                              << *d.u_deg << ", shimmed " << shimmed << ": " << d.detail_json;
            }
            if (i == shimmed) {
                ++shims;
                shim_named += d.state == DeterminationState::no_verdict &&
                              d.reason.find("mis-mounted or moved between the runs") != std::string::npos;
                continue;
            }
            if (std::fabs(ex[i]) > 1.5) {
                ++big_rejects;
                rejects_judged += d.state == DeterminationState::fail;
            }
            if (!d.value_deg) continue;
            ++results;
            covered += std::fabs(*d.value_deg - ex[i]) <= *d.u_deg;
        }
    }
    const double coverage = 100.0 * covered / results;
    std::printf("pairs: %d results, value +- u covers E_x %.1f %%; %d of %d remounted devices named; %d rejects failed; "
                "%d false passes\n",
                results, coverage, shim_named, shims, rejects_judged, false_passes);
    EXPECT_EQ(false_passes, 0);
    EXPECT_EQ(shim_named, shims);
    EXPECT_GE(results, 700);
    EXPECT_NEAR(coverage, 68.3, 4.0);
    // |E_x| 1.6 against U ≈ 0.2: failed, not merely unjudged (1.2 is within about 1 U of |E| − U = L: fail or no verdict).
    EXPECT_GE(rejects_judged, big_rejects * 9 / 10) << "of " << big_rejects;
}

// 100 two-axis campaigns (400 runs: 0, 90, 180, 270 deg) of four devices, one
// with E_x 1.98 (a reject on the 1.0 E part whose E_y is small), as the
// campaign runner starts them: each device's determination is pending until
// the last run, then two_axis, judging E = E_x. The reject never passes (it
// did, on its 270 deg sweep's E_y, before determinations), and value ± u
// covers E_x 68.3 % of the time (400 results: binomial sd 2.3 %; ±4 %, 1.7 sd,
// as the issue states it).
TEST(DeterminationMonteCarlo, TwoAxisCampaignsJudgeEWholeAndNeverPassTheReject) {
    TempDir dir("tiltbench-det-campaigns");
    const auto station = mounted_station(51, [](json& j) {
        quick_on_the_papers_arc(j);
        j["drivers"]["accelerometer"]["duts"].push_back(
            {{"name", "MA9"}, {"offset_v", 2.3}, {"sensitivity_v_per_g", 0.1}, {"misalignment_deg", 1.98}, {"misalignment_y_deg", 0.06},
             {"noise_v", 0.002}});
        j["duts"].push_back({{"slot", "D"}, {"channel", 3}});
    });
    const std::vector<std::pair<std::string, double>> truth = {
        {"MA6-001", kMountedDuts[0].ex_deg}, {"MA7-001", kMountedDuts[1].ex_deg}, {"MA8-001", kMountedDuts[2].ex_deg}, {"MA9-001", 1.98}};
    std::vector<std::string> serials;
    for (const auto& [s, e] : truth) serials.push_back(s);
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "campaigns.db").string());
    constexpr int kCampaigns = 100;
    const std::vector<int> order = {0, 90, 180, 270};
    int results = 0, covered = 0, false_passes = 0, reject_failed = 0;
    for (int c = 0; c < kCampaigns; ++c) {
        const std::string lot = "L-C" + std::to_string(c);
        std::vector<std::int64_t> runs;
        for (int step = 0; step < 4; ++step) {
            auto rq = request(order[step], serials, std::nullopt, lot);
            for (int j = 0; j < step; ++j)
                if (order[j] == (order[step] + 180) % 360) rq.partner_run = runs[j];
            rq.campaign = daemon::SweepRequest::CampaignStep{std::nullopt, order, step, runs};
            runs.push_back(run_to_end(*own.engine, rq));
            for (const auto& [serial, d] : made(own.store, runs.back())) {
                if (step < 3) {
                    EXPECT_EQ(d.state, DeterminationState::pending) << "campaign " << c << " step " << step << " " << serial;
                    continue;
                }
                EXPECT_EQ(d.kind, db::DeterminationKind::two_axis);
                EXPECT_EQ(d.sweep_ids.size(), 4u);
                const std::string who = serial;  // a structured binding is not captured by clang 14
                const double e = std::find_if(truth.begin(), truth.end(), [&](const auto& t) { return t.first == who; })->second;
                if (d.state == DeterminationState::pass && std::fabs(e) > 1.0) ++false_passes;
                if (std::fabs(e) > 1.0) reject_failed += d.state == DeterminationState::fail;
                if (!d.value_deg) continue;  // every result with a value: a filter on the state would select on the error
                ++results;
                covered += std::fabs(*d.value_deg - e) <= *d.u_deg;
            }
        }
        // The lot: one member each, the reject failed, no retests (the steps are one plan).
        const auto st = own.store.lot_statistics(lot, {"sine_fit"});
        EXPECT_EQ(st.devices, 4);
        EXPECT_TRUE(st.retests.empty());
        EXPECT_TRUE(std::any_of(st.failures.begin(), st.failures.end(), [](const auto& f) { return f.serial == "MA9-001"; })) << lot;
        EXPECT_EQ(st.judged + static_cast<int>(st.undecided.size()), 4) << lot;
    }
    const double coverage = 100.0 * covered / results;
    std::printf("campaigns: %d results, value +- u covers E_x %.1f %%; the 1.98 deg reject failed %d of %d; %d false passes\n",
                results, coverage, reject_failed, kCampaigns, false_passes);
    EXPECT_EQ(false_passes, 0);
    EXPECT_EQ(reject_failed, kCampaigns);
    EXPECT_GE(results, 380);
    EXPECT_NEAR(coverage, 68.3, 4.0);
}

// The 0.15 deg bench's single sweeps. Before any pair the offset is
// unmeasured: its bound (0.2 deg, rectangular) is in every budget, so
// value ± U covers the truth in at least 95 % of 150 results (binomial sd
// 1.8 %) though each is 0.15 deg off. Once a consistent pair has measured it,
// it is subtracted and value ± u covers E_x 68 ± 5 % (100 pairs, each followed
// by two single runs: about 590 results, sd 1.9 %; a fresh pair each time, so
// the offset's own error is sampled, not one draw of it).
//
// Before: the budget's U covers the truth as often as it predicts for an error
// N(b, σ²), b = −0.15 inside the 0.2 bound, σ the random part of u (the count
// within 3 binomial sd of the prediction). A rectangular bound's u = 0.2/√3
// is a standard uncertainty, not a cover: an offset at 0.75 of its bound
// brings ±U down to about 93 %, which is why the offset should be measured.
TEST(DeterminationMonteCarlo, TheFixtureOffsetsBoundCoversTheTruthAndOnceMeasuredSingleSweepsCoverIt) {
    TempDir dir("tiltbench-det-offset");
    drv::VirtualClock clock;
    int before = 0, before_covered = 0, after = 0, after_covered = 0, fit_only_covered = 0, inconsistent = 0;
    double bias = 0, predicted = 0, predicted_var = 0;
    {
        const auto station = mounted_station(61);
        OwnEngine own(station, clock, (dir.path() / "before.db").string());
        for (int r = 0; r < 50; ++r) {
            const auto run = run_to_end(*own.engine, request(0, {"MA6-001", "MA7-001", "MA8-001"}, std::nullopt, "L-B" + std::to_string(r)));
            for (const auto& [serial, d] : made(own.store, run)) {
                const double e = kMountedDuts[serial[2] - '6'].ex_deg;
                ASSERT_TRUE(d.value_deg && d.expanded_u_deg);
                ++before;
                before_covered += std::fabs(*d.value_deg - e) <= *d.expanded_u_deg;
                bias += *d.value_deg - e;
                // What the budget predicts for an offset of -0.15 inside its 0.2 bound: the error is N(b, σ²),
                // b = -0.15, σ the random part of u (u² less the bound's (0.2/√3)²); P(|error| ≤ U).
                const double ub = 0.2 / std::sqrt(3.0), sigma = std::sqrt(*d.u_deg * *d.u_deg - ub * ub), U = *d.expanded_u_deg;
                const auto phi = [](double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); };
                const double p = phi((U + kInclinometerMountDeg) / sigma) - phi((-U + kInclinometerMountDeg) / sigma);
                predicted += p;
                predicted_var += p * (1 - p);
            }
        }
    }
    for (int k = 0; k < 100; ++k) {
        const auto station = mounted_station(70 + k);
        OwnEngine own(station, clock, (dir.path() / ("after" + std::to_string(k) + ".db")).string());
        const std::vector<std::string> serials = {"MA6-001", "MA7-001", "MA8-001"};
        const auto first = run_to_end(*own.engine, request(0, serials, std::nullopt, "L-PAIR"));
        run_to_end(*own.engine, request(180, serials, first, "L-PAIR"));
        // A pair the chi-squared test finds inconsistent (1 % of correct ones) measures no offset: nothing is applied.
        if (!own.store.current_fixture_offset(*own.store.find_fixture(station.name, station.fixture_name))) {
            ++inconsistent;
            continue;
        }
        for (int r = 0; r < 2; ++r) {
            const auto run = run_to_end(*own.engine, request(0, serials, std::nullopt, "L-A" + std::to_string(r)));
            for (const auto& [serial, d] : made(own.store, run)) {
                const double e = kMountedDuts[serial[2] - '6'].ex_deg;
                ASSERT_TRUE(d.value_deg && d.u_deg);
                ++after;
                after_covered += std::fabs(*d.value_deg - e) <= *d.u_deg;
                // The same with the fit's u alone (the offset's u left out), to show what u(f) adds.
                for (const auto& s : own.store.sweeps_of_run(run))
                    for (const auto& x : own.store.estimates(s.id))
                        if (s.serial == serial && x.estimator == "sine_fit")
                            fit_only_covered += std::fabs(*d.value_deg - e) <= json::parse(x.result_json)["unapplied_uncertainty_deg"].get<double>();
            }
            for (const auto& s : own.store.sweeps_of_run(run))
                for (const auto& e : own.store.estimates(s.id))
                    if (e.estimator == "sine_fit") {
                        EXPECT_TRUE(e.fixture_offset_id) << "the pair's offset is applied";
                        EXPECT_EQ(e.result_json.find("fixture offset (unmeasured)"), std::string::npos);
                    }
        }
    }
    const double c_before = 100.0 * before_covered / before, c_after = 100.0 * after_covered / after;
    std::printf("fixture offset: unmeasured, mean error %+.3f deg, value +- U covers %.1f %% of %d (the budget predicts %.1f %%); "
                "measured (%d of 100 pairs inconsistent, skipped), value +- u covers %.1f %% of %d (the fit's u alone %.1f %%)\n",
                bias / before, c_before, before, 100.0 * predicted / before, inconsistent, c_after, after,
                100.0 * fit_only_covered / after);
    EXPECT_NEAR(bias / before, -kInclinometerMountDeg, 0.05);  // the offset is there, unremoved
    EXPECT_LE(std::fabs(bias / before), 0.2);                 // inside the bound the budget carries
    EXPECT_NEAR(before_covered, predicted, 3 * std::sqrt(predicted_var) + 1);
    EXPECT_GE(c_before, 85.0);
    EXPECT_NEAR(c_after, 68.3, 5.0);
}

// A device with a 2nd-order nonlinearity on the station (issue 28): the sim's per-DUT k2_per_g. On the paper's arc
// the part's sine_fit gives way to harmonic_fit: the verdict, the determination and the stored estimate say so, and
// harmonic_fit's budget has no nonlinearity row (it fits the harmonic). On the symmetric quick arc sine_fit judges,
// and its budget carries the nonlinearity term. A 1.0 deg limit and E 0.74 with K2 = 0.02: sine_fit alone on the
// paper's arc reads about 0.74 - 52 * 0.02 = -0.30 deg.
TEST(Nonlinearity, OnThePapersArcAK2DeviceIsJudgedByHarmonicFitAndOnASymmetricOneBySineFit) {
    TempDir dir("tiltbench-k2");
    const auto station = mounted_station(77, [](json& j) {
        for (auto& d : j["drivers"]["accelerometer"]["duts"]) d["k2_per_g"] = 0.02;
    });
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "k2.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    const std::vector<std::string> serials = {"MA6-001", "MA7-001", "MA8-001"};
    auto paper = request(0, serials, std::nullopt, "L-K2P");
    paper.profile = "paper";
    const auto on_paper = run_to_end(*own.engine, paper);
    for (const auto& s : own.store.sweeps_of_run(on_paper)) {
        const auto v = own.store.verdict(s.id);
        ASSERT_TRUE(v) << s.serial;
        EXPECT_EQ(v->estimator, "harmonic_fit") << s.serial;
        const auto d = made(own.store, on_paper).at(s.serial);
        EXPECT_EQ(d.estimator, "harmonic_fit") << s.serial;
        for (const auto& e : own.store.estimates(s.id)) {
            const auto j = json::parse(e.result_json);
            if (e.estimator == "harmonic_fit") {
                ASSERT_TRUE(j.contains("judged_in_place_of")) << e.result_json;
                EXPECT_EQ(j["judged_in_place_of"]["estimator"], "sine_fit");
                EXPECT_NE(j["judged_in_place_of"]["why"].get<std::string>().find("a full_circle or symmetric profile"), std::string::npos);
                for (const auto& t : j["budget"]["terms"]) EXPECT_NE(t["name"], "nonlinearity (2nd harmonic)");
                EXPECT_NEAR(*e.misalignment_deg, *v->misalignment_deg + 0.0, 1e-12);
            }
            if (e.estimator == "sine_fit") {
                EXPECT_FALSE(j.contains("budget"));  // it did not judge
                EXPECT_LT(j["nonlinearity"]["bias_deg"].get<double>(), -0.5) << s.serial;  // about -52 * 0.02
            }
        }
    }
    const auto on_symmetric = run_to_end(*own.engine, request(0, serials, std::nullopt, "L-K2S"));
    for (const auto& s : own.store.sweeps_of_run(on_symmetric)) {
        const auto v = own.store.verdict(s.id);
        ASSERT_TRUE(v) << s.serial;
        EXPECT_EQ(v->estimator, "sine_fit") << s.serial;
        for (const auto& e : own.store.estimates(s.id))
            if (e.estimator == "sine_fit") {
                const auto j = json::parse(e.result_json);
                ASSERT_TRUE(j.contains("budget"));
                bool has_term = false;
                for (const auto& t : j["budget"]["terms"])
                    if (t["name"] == "nonlinearity (2nd harmonic)") {
                        has_term = true;
                        EXPECT_DOUBLE_EQ(t["u_deg"].get<double>(), j["nonlinearity"]["term_deg"].get<double>());
                        EXPECT_LT(t["u_deg"].get<double>(), 0.5 * *e.uncertainty_deg);
                    }
                EXPECT_TRUE(has_term);
                EXPECT_NEAR(*e.misalignment_deg, *v->misalignment_deg, 1e-12);
            }
    }
}

// A glitch on the bench (issue 28): the sim DUT MA6 reads +20 mV (about 28 of its point's sigma) for the 8 samples of
// its first point at -90 deg. After the last point the engine finds it an outlier of its sweep, takes -90 again once,
// settled afresh, for every device; both readings stay in the record, the analysis uses the second and says so, and
// /metrics counts it. A clean run takes nothing again.
TEST(Outliers, AGlitchedPointIsTakenAgainOnceAndBothReadingsAreKept) {
    TempDir dir("tiltbench-glitch");
    const auto station = mounted_station(91, [](json& j) {
        j["drivers"]["accelerometer"]["duts"][0]["glitch"] = {{"at_deg", -90}, {"v", 0.02}, {"samples", 8}};
    });
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "g.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    const std::size_t planned = station.profile("quick")->angles_deg.size();
    const auto run = run_to_end(*own.engine, request(0, {"MA6-001", "MA7-001", "MA8-001"}, std::nullopt, "L-G"));
    EXPECT_EQ(own.engine->metrics().points_retaken_outlier, 1u);
    const auto sweeps = own.store.sweeps_of_run(run);
    ASSERT_EQ(sweeps.size(), 3u);
    for (const auto& s : sweeps) {
        const auto pts = own.store.points(s.id);
        ASSERT_EQ(pts.size(), planned + 1) << s.serial << ": every device is sampled at the point taken again";
        EXPECT_EQ(pts.back().target_deg, -90.0);
        EXPECT_EQ(pts.back().seq, static_cast<int>(planned));
        for (const auto& e : own.store.estimates(s.id)) {
            const auto j = json::parse(e.result_json);
            ASSERT_TRUE(j.contains("retaken")) << s.serial << " " << e.estimator;
            ASSERT_EQ(j["retaken"].size(), 1u);
            const auto& r = j["retaken"][0];
            EXPECT_EQ(r["target_deg"], -90.0);
            EXPECT_EQ(r["second"]["seq"], static_cast<int>(planned));
            const double jump = r["first"]["output_v"].get<double>() - r["second"]["output_v"].get<double>();
            if (s.serial == "MA6-001") EXPECT_NEAR(jump, 0.02, 0.003) << "the glitch is in the first reading";
            else EXPECT_NEAR(jump, 0.0, 0.003) << s.serial << ": a clean device's two readings agree";
            EXPECT_FALSE(j.contains("outliers")) << "the second reading is no outlier";
            if (e.estimator == "sine_fit") {
                EXPECT_EQ(j["points_used"], static_cast<int>(planned));
                bool noted = false;
                for (const auto& n : j["notes"]) noted = noted || n.get<std::string>().find("was taken again") != std::string::npos;
                EXPECT_TRUE(noted) << e.result_json;
            }
        }
    }
    for (const auto& e : own.store.estimates(sweeps[0].id))
        if (e.estimator == "sine_fit") {
            EXPECT_NEAR(*e.misalignment_deg, kMountedDuts[0].ex_deg + kFixtureOffsetDeg, 4 * *e.uncertainty_deg);
        }
    // A clean run: nothing taken again.
    const auto clean = run_to_end(*own.engine, request(0, {"MA6-001", "MA7-001", "MA8-001"}, std::nullopt, "L-G2"));
    EXPECT_EQ(own.engine->metrics().points_retaken_outlier, 1u);
    for (const auto& s : own.store.sweeps_of_run(clean)) EXPECT_EQ(own.store.points(s.id).size(), planned);
}

// A knock on the bench (issue 28): the sim plate vibrates by 1 deg at 7 Hz for 0.2 s from the moment the DUTs are
// first sampled at -90 deg, after it settled there. The point's angle readings scatter far beyond the profile's
// vibration_limit_deg (3 x its settle deviation by default), so after the last point the engine takes -90 again once,
// settled afresh, for every device; the record keeps both readings with the cause, the analysis uses the second, and
// /metrics counts it under reason="vibration". A limit of 0 turns the check off.
TEST(Vibration, AKnockedPointIsTakenAgainOnceWithItsCause) {
    TempDir dir("tiltbench-knock");
    const auto station = mounted_station(92, [](json& j) {
        j["drivers"]["fixture"]["knock"] = {{"at_deg", -90}, {"deg", 1.0}, {"hz", 7}, {"duration_s", 0.2}};
    });
    const auto* quick = station.profile("quick");
    ASSERT_GT(quick->settle.vibration_limit_deg, 0.0);
    EXPECT_DOUBLE_EQ(quick->settle.vibration_limit_deg, 3 * quick->settle.max_deviation_deg);
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "k.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    const std::size_t planned = quick->angles_deg.size();
    const auto run = run_to_end(*own.engine, request(0, {"MA6-001", "MA7-001", "MA8-001"}, std::nullopt, "L-K"));
    EXPECT_EQ(own.engine->metrics().points_retaken_vibration, 1u);
    EXPECT_EQ(own.engine->metrics().points_retaken_outlier, 0u);
    for (const auto& s : own.store.sweeps_of_run(run)) {
        const auto pts = own.store.points(s.id);
        ASSERT_EQ(pts.size(), planned + 1) << s.serial;
        EXPECT_EQ(pts.back().target_deg, -90.0);
        EXPECT_LE(pts.back().angle_std_deg, quick->settle.vibration_limit_deg) << "the second reading is quiet";
        for (const auto& p : pts) {
            if (p.target_deg == -90.0 && p.seq < static_cast<int>(planned)) {
                EXPECT_GT(p.angle_std_deg, quick->settle.vibration_limit_deg) << "the first reading was knocked";
                if (s.serial == "MA6-001")
                    std::printf("knocked point: angle readings' deviation %.3f deg (limit %.3f); taken again: %.3f\n",
                                p.angle_std_deg, quick->settle.vibration_limit_deg, pts.back().angle_std_deg);
            }
        }
        for (const auto& e : own.store.estimates(s.id)) {
            const auto j = json::parse(e.result_json);
            ASSERT_TRUE(j.contains("retaken")) << s.serial << " " << e.estimator;
            ASSERT_EQ(j["retaken"].size(), 1u);
            EXPECT_EQ(j["retaken"][0]["cause"], "vibration");
            EXPECT_NE(j["retaken"][0]["reason"].get<std::string>().find("vibration_limit_deg"), std::string::npos);
            if (e.estimator == "sine_fit") {
                bool noted = false;
                for (const auto& n : j["notes"])
                    noted = noted || n.get<std::string>().find("taken again (vibration") != std::string::npos;
                EXPECT_TRUE(noted) << e.result_json;
            }
        }
    }
    // Off: the same knock is kept.
    const auto off_station = mounted_station(93, [](json& j) {
        j["drivers"]["fixture"]["knock"] = {{"at_deg", -90}, {"deg", 1.0}, {"hz", 7}, {"duration_s", 0.2}};
        for (auto& p : j["profiles"]) p["settle"]["vibration_limit_deg"] = 0;
    });
    drv::VirtualClock clock2;
    OwnEngine off(off_station, clock2, (dir.path() / "k0.db").string());
    ASSERT_TRUE(off.engine->preflight().empty());
    const auto kept = run_to_end(*off.engine, request(0, {"MA6-001"}, std::nullopt, "L-K0"));
    EXPECT_EQ(off.engine->metrics().points_retaken_vibration, 0u);
    for (const auto& s : off.store.sweeps_of_run(kept)) EXPECT_EQ(off.store.points(s.id).size(), planned);
}

// The two numbers `format` reads in `text` just after `head` (NaN when it is not there).
static std::pair<double, double> two_numbers_after(const std::string& text, const std::string& head, const char* format) {
    double a = std::nan(""), b = std::nan("");
    const auto at = text.find(head);
    if (at != std::string::npos && std::sscanf(text.c_str() + at + head.size(), format, &a, &b) != 2) a = b = std::nan("");
    return {a, b};
}

// Gravity consistency (issue 28): the station watches its own physics. MA6-001 is swept (B = 0.1 V/g); then slot A
// holds a device of 0.09 V/g typed in as MA6-001 (the wrong device in the slot). Its B is 10 % off its
// previous determination's, far beyond 5 u and the 2 % tolerance: the run pauses before anything is stored, the
// reason giving both sensitivities, the run they come from and what to check. Resume stores the analysis as
// measured. The other two devices, and a device swept again unchanged, pass the check.
TEST(GravityCheck, ASensitivityUnlikeTheDevicesLastPausesWithTheNumbersAndResumeStoresIt) {
    TempDir dir("tiltbench-gravity");
    const auto db_path = (dir.path() / "g.db").string();
    const std::vector<std::string> serials = {"MA6-001", "MA7-001", "MA8-001"};
    std::int64_t first = 0;
    {
        const auto station = mounted_station(94);  // the engine keeps a reference to it
        drv::VirtualClock clock;
        OwnEngine own(station, clock, db_path);
        ASSERT_TRUE(own.engine->preflight().empty());
        first = run_to_end(*own.engine, request(0, serials, std::nullopt, "L-GC"));
        run_to_end(*own.engine, request(0, serials, std::nullopt, "L-GC"));  // unchanged: consistent
    }
    const auto swapped = mounted_station(95, [](json& j) { j["drivers"]["accelerometer"]["duts"][0]["sensitivity_v_per_g"] = 0.09; });
    drv::VirtualClock clock;
    OwnEngine own(swapped, clock, db_path);
    ASSERT_TRUE(own.engine->preflight().empty());
    const auto run = own.engine->start(request(0, serials, std::nullopt, "L-GC"));
    ASSERT_TRUE(own.engine->wait_idle(600.0));
    const auto p = own.engine->progress();
    ASSERT_EQ(p.state, daemon::State::paused) << p.reason;
    std::printf("paused: %s\n", p.reason.c_str());
    const auto [b, b_ref] = two_numbers_after(p.reason, "gravity consistency: MA6-001's sensitivity (sine_fit) ",
                                              "%lf +- %*f V/g differs from the %lf");
    EXPECT_NEAR(b, 0.09, 0.001);
    EXPECT_NEAR(b_ref, 0.1, 0.001);
    EXPECT_NE(p.reason.find("V/g of its previous determination (run " + std::to_string(first + 1) + ")"), std::string::npos)
        << p.reason;
    EXPECT_NE(p.reason.find("by -10"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("beyond gravity_check.sensitivity_tolerance (2.0 %) and 5 u"), std::string::npos) << p.reason;
    EXPECT_NE(p.reason.find("check that the device in its slot is MA6-001"), std::string::npos) << p.reason;
    EXPECT_EQ(p.reason.find("MA7-001"), std::string::npos) << "the others are consistent: " << p.reason;
    EXPECT_TRUE(own.store.run_determinations(run).empty()) << "nothing is stored while it waits";
    for (const auto& s : own.store.sweeps_of_run(run)) EXPECT_TRUE(own.store.estimates(s.id).empty());
    own.engine->resume();
    ASSERT_TRUE(own.engine->wait_idle(600.0));
    ASSERT_EQ(own.engine->progress().state, daemon::State::completed) << own.engine->progress().reason;
    EXPECT_EQ(own.store.run_determinations(run).size(), 3u);
}

// The inclinometer against gravity (issue 28): the DUT turns 180 deg between its +1 g and -1 g flips whatever its E.
// An inclinometer reading 0.5 % long misreads the flip points by 0.45 deg; on a full circle the scale fit finds
// s = 0.5 % within about 0.08 %, and the run pauses with the numbers. A sound inclinometer passes.
TEST(GravityCheck, AnInclinometerThatReadsLongPutsTheFlipsOffHalfATurnAndPauses) {
    for (const double scale : {0.005, 0.0}) {
        TempDir dir("tiltbench-flips");
        const auto station = mounted_station(96, [&](json& j) { j["drivers"]["inclinometer"]["scale_error"] = scale; });
        drv::VirtualClock clock;
        OwnEngine own(station, clock, (dir.path() / "f.db").string());
        ASSERT_TRUE(own.engine->preflight().empty());
        auto rq = request(0, {"MA6-001"}, std::nullopt, "L-F");
        rq.profile = "full_circle";
        own.engine->start(rq);
        ASSERT_TRUE(own.engine->wait_idle(600.0));
        const auto p = own.engine->progress();
        if (scale > 0) {
            ASSERT_EQ(p.state, daemon::State::paused) << p.reason;
            std::printf("paused: %s\n", p.reason.c_str());
            const auto [s_pct, u_pct] =
                two_numbers_after(p.reason, "gravity consistency: the inclinometer reads MA6-001's turn ", "%lf %% +- %lf");
            EXPECT_NEAR(s_pct, 0.5, 3 * u_pct);
            EXPECT_LT(u_pct, 0.15);
            EXPECT_NE(p.reason.find("at the +-90 deg flip points (+-1 g) it is 0.4"), std::string::npos) << p.reason;
            EXPECT_NE(p.reason.find("check the inclinometer against its certificate"), std::string::npos) << p.reason;
        } else {
            EXPECT_EQ(p.state, daemon::State::completed) << p.reason;
        }
    }
}
