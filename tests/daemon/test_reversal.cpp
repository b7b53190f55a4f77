// Reversal on the simulated bench, in virtual time, against the truth the
// simulator is given (docs/metrology.md): each DUT's misalignment vector
// (E_x, E_y), the inclinometer mounted δ off the plate (fixture offset −δ),
// and the orientation each run mounts the devices at.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "engine_fixture.hpp"
#include "files.hpp"
#include "mounted_station.hpp"
#include "tiltbench/estimators/model.hpp"
#include "tiltbench/estimators/reversal.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;
using nlohmann::json;

namespace {

const auto& kDuts = kMountedDuts;

daemon::SweepRequest at(int orientation_deg, std::optional<std::int64_t> partner = std::nullopt,
                        std::vector<std::string> devices = {"MA6-001", "MA7-001", "MA8-001"}) {
    daemon::SweepRequest rq{std::move(devices), "L-REV", "MA-100", "quick", "alice", orientation_deg, partner, true, ""};
    return rq;
}

struct Pair {
    // per device: reversal E, u, the device's own fixture offset, u; the second run's own sine_fit E, u; its verdict's estimator
    std::vector<double> e_deg, u_deg, f_deg, fu_deg, sine_deg, sine_u_deg;
    std::vector<std::string> verdict_by, flags;
    db::FixtureOffset offset;  // the pair's one
    double shared_u_deg = 0;   // the part of its u the devices share (the angle readings')
};

std::int64_t run_to_end(daemon::Engine& engine, const daemon::SweepRequest& rq) {
    const auto id = engine.start(rq);
    if (!engine.wait_idle(600.0) || engine.progress().state != daemon::State::completed)
        throw std::runtime_error("run " + std::to_string(id) + " ended " + daemon::to_string(engine.progress().state) + ": " +
                                 engine.progress().reason);
    return id;
}

// What the store holds of the pair whose second run is `second`.
Pair read_pair(db::Store& store, std::int64_t second) {
    Pair p;
    for (const auto& s : store.sweeps_of_run(second)) {
        for (const auto& e : store.estimates(s.id)) {
            if (e.estimator == "sine_fit") {
                p.sine_deg.push_back(*e.misalignment_deg);
                p.sine_u_deg.push_back(*e.uncertainty_deg);
            }
            if (e.estimator != "reversal") continue;
            const auto j = json::parse(e.result_json);
            p.e_deg.push_back(*e.misalignment_deg);
            p.u_deg.push_back(*e.uncertainty_deg);
            p.f_deg.push_back(j["device_fixture_offset_deg"]);
            p.fu_deg.push_back(j["device_fixture_uncertainty_deg"]);
            if (j.contains("pair")) p.shared_u_deg = j["pair"].value("shared_u_deg", 0.0);
            p.flags.push_back(e.flags);
        }
        const auto v = store.verdict(s.id);
        p.verdict_by.push_back(v ? v->estimator : "");
    }
    const auto fixture = store.find_fixture("sim-station", "sim-plate");
    if (!fixture) throw std::runtime_error("no fixture sim-plate");
    for (const auto& o : store.fixture_offsets(*fixture))
        if (o.run_id == second) p.offset = o;
    return p;
}

Pair pair(OwnEngine& own, int first_deg) {
    const auto first = run_to_end(*own.engine, at(first_deg));
    return read_pair(own.store, run_to_end(*own.engine, at(first_deg + 180, first)));
}

}  // namespace

TEST(MountingGeometry, EachOrientationExposesItsComponentWithItsSign) {
    EXPECT_EQ(est::exposed_misalignment_deg(0.4, 0.3, 0), 0.4);
    EXPECT_EQ(est::exposed_misalignment_deg(0.4, 0.3, 90), 0.3);
    EXPECT_EQ(est::exposed_misalignment_deg(0.4, 0.3, 180), -0.4);
    EXPECT_EQ(est::exposed_misalignment_deg(0.4, 0.3, 270), -0.3);
    EXPECT_EQ(est::exposed_misalignment_deg(0.4, 0.3, -90), -0.3);
    EXPECT_NEAR(est::exposed_misalignment_deg(0.4, 0.3, 45), 0.7 / std::sqrt(2.0), 1e-12);
}

// A 0°/180° pair: each sweep sees ±E_x plus the fixture offset; the
// reversal gives E_x, and every device the same offset −δ. A 90°/270° pair
// gives E_y.
TEST(Reversal, APairRecoversEachDeviceAndTheFixtureOffsetAgainstTheTruth) {
    TempDir dir("tiltbench-reversal");
    const auto station = mounted_station(11);
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "r.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    const auto x = pair(own, 0);
    ASSERT_EQ(x.e_deg.size(), 3u);
    for (int i = 0; i < 3; ++i) {
        EXPECT_NEAR(x.sine_deg[i], -kDuts[i].ex_deg + kFixtureOffsetDeg, 3 * x.sine_u_deg[i]) << kDuts[i].serial << " at 180 deg";
        EXPECT_NEAR(x.e_deg[i], kDuts[i].ex_deg, 3 * x.u_deg[i]) << kDuts[i].serial;
        EXPECT_NEAR(x.f_deg[i], kFixtureOffsetDeg, 3 * x.fu_deg[i]) << kDuts[i].serial;
        EXPECT_EQ(x.verdict_by[i], "reversal") << kDuts[i].serial;  // not the 180 deg sweep's own sine_fit
        EXPECT_EQ(x.flags[i], "") << kDuts[i].serial;
    }
    // One offset for the pair: the weighted mean of the three, tested, the fixture's now.
    EXPECT_EQ(x.offset.devices, 3);
    EXPECT_EQ(x.offset.dof, std::optional<int>(2));
    EXPECT_EQ(x.offset.consistent, std::optional<bool>(true));
    EXPECT_NEAR(x.offset.offset_deg, kFixtureOffsetDeg, 3 * x.offset.uncertainty_deg);
    EXPECT_LT(x.offset.uncertainty_deg, *std::min_element(x.fu_deg.begin(), x.fu_deg.end()));
    EXPECT_EQ(own.store.current_fixture_offset(x.offset.fixture_id)->id, x.offset.id);
    const auto y = pair(own, 90);
    ASSERT_EQ(y.e_deg.size(), 3u);
    for (int i = 0; i < 3; ++i) {
        EXPECT_NEAR(y.sine_deg[i], -kDuts[i].ey_deg + kFixtureOffsetDeg, 3 * y.sine_u_deg[i]) << kDuts[i].serial << " at 270 deg";
        EXPECT_NEAR(y.e_deg[i], kDuts[i].ey_deg, 3 * y.u_deg[i]) << kDuts[i].serial;
        EXPECT_NEAR(y.f_deg[i], kFixtureOffsetDeg, 3 * y.fu_deg[i]) << kDuts[i].serial;
    }
}

// A partner holds the same devices, completed, 180° away; anything else is
// refused before a run begins, with the reason.
TEST(Reversal, APartnerMustHoldTheSameDevicesCompletedAndTurned180Degrees) {
    TempDir dir("tiltbench-reversal");
    const auto station = mounted_station(12);
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "r.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    const auto first = run_to_end(*own.engine, at(0));
    const auto refused = [&](const daemon::SweepRequest& rq) {
        try {
            own.engine->start(rq);
        } catch (const daemon::EngineError& e) {
            EXPECT_EQ(e.code(), daemon::EngineError::Code::bad_request);
            return std::string(e.what());
        }
        ADD_FAILURE() << "started";
        own.engine->wait_idle(600.0);
        return std::string();
    };
    const std::string p = "run " + std::to_string(first) + " cannot be this run's reversal partner: ";
    EXPECT_EQ(refused(at(0, first)), p + "it was swept at 0 deg, this run is at 0 deg: a reversal pair is 180 deg apart (0 and 180, or 90 and 270)");
    EXPECT_EQ(refused(at(90, first)), p + "it was swept at 0 deg, this run is at 90 deg: a reversal pair is 180 deg apart (0 and 180, or 90 and 270)");
    EXPECT_EQ(refused(at(180, first, {"MA6-001", "MA7-001", "MA9-001"})),
              p + "it holds MA6-001 MA7-001 MA8-001, and a pair holds the same devices turned 180 deg; not in it: MA9-001; "
                  "not in this run: MA8-001");
    EXPECT_EQ(refused(at(180, first, {"MA6-001"})),
              p + "it holds MA6-001 MA7-001 MA8-001, and a pair holds the same devices turned 180 deg; not in this run: "
                  "MA7-001, MA8-001");
    // An aborted run is no partner.
    const auto aborted = own.engine->start(at(180));
    own.engine->abort("remounted wrong");
    ASSERT_TRUE(own.engine->wait_idle(600.0));
    EXPECT_NE(refused(at(0, aborted)).find("is aborted: complete it first"), std::string::npos);
    // Nothing refused left a run behind; the right partner is taken.
    EXPECT_EQ(own.store.sweeps_of_run(run_to_end(*own.engine, at(180, first)))[0].partner_sweep_id,
              own.store.sweeps_of_run(first)[0].id);
}

// 200 pairs (400 runs, 600 device results) in virtual time: reversal E
// within 3u of its truth and each pair's fixture offset within 3u of −δ
// (beyond 3u at most 1 % of results: a normal error puts 0.27 % there, a u
// 30 % too small 2 %), and the stated u covers the error 68 % of the time
// (±3 % for E; the 200 pair offsets ±7 %, 2 binomial sigmas). The chi-squared
// test flags a correctly mounted pair at its false-alarm rate, 1 %: at most 7
// of 200 (binomial P(> 7) = 0.1 %).
TEST(ReversalMonteCarlo, Over200PairsTheErrorsAreWithinTheirStatedUncertainty) {
    TempDir dir("tiltbench-reversal");
    const auto station = mounted_station(21);
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "mc.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    constexpr int kPairs = 200;
    int within_1u = 0, f_within_1u = 0, beyond_3u = 0, f_beyond_3u = 0, n = 0, flagged = 0;
    double worst_z = 0, worst_fz = 0;
    for (int k = 0; k < kPairs; ++k) {
        const auto p = pair(own, 0);
        ASSERT_EQ(p.e_deg.size(), 3u) << "pair " << k;
        for (int i = 0; i < 3; ++i, ++n) {
            const double z = std::fabs(p.e_deg[i] - kDuts[i].ex_deg) / p.u_deg[i];
            within_1u += z <= 1.0;
            beyond_3u += z > 3.0;
            worst_z = std::max(worst_z, z);
        }
        const double fz = std::fabs(p.offset.offset_deg - kFixtureOffsetDeg) / p.offset.uncertainty_deg;
        f_within_1u += fz <= 1.0;
        f_beyond_3u += fz > 3.0;
        worst_fz = std::max(worst_fz, fz);
        flagged += p.offset.consistent == std::optional<bool>(false);
    }
    const double coverage = 100.0 * within_1u / n, f_coverage = 100.0 * f_within_1u / kPairs;
    std::printf("reversal over %d device results: 1-sigma coverage E %.1f %%, over %d pair offsets %.1f %%; worst |error|/u "
                "%.2f, %.2f; %d of %d pairs flagged inconsistent\n",
                n, coverage, kPairs, f_coverage, worst_z, worst_fz, flagged, kPairs);
    EXPECT_LE(beyond_3u, n / 100);
    EXPECT_LE(f_beyond_3u, kPairs / 100 + 1);
    EXPECT_NEAR(coverage, 68.3, 3.0);
    EXPECT_NEAR(f_coverage, 68.3, 7.0);
    EXPECT_LE(flagged, 7);
}

// Quiet devices (0.2 mV) on a noisy inclinometer (0.1 deg per reading): the
// angle readings' errors, shared by the three devices of a sweep, are a large
// part of each offset's error. The pair's offset takes that shared part as
// common (est::pair_fixture_offset): over 200 pairs its u covers 68 % ± 7 %,
// the rms of error/u is 1 within 0.12 (its standard error at 200 is 0.05), and
// u is above the shared part. Taken as independent (c = 0), the same 200
// pairs gave an rms of 1.14 and a coverage of 64 %: u 13 % too small.
TEST(ReversalMonteCarlo, DevicesSharingTheInclinometersErrorsDoNotAverageItAway) {
    TempDir dir("tiltbench-reversal");
    const auto station = mounted_station(31, [](json& j) {
        quick_on_the_papers_arc(j);
        j["drivers"]["inclinometer"]["noise_deg"] = 0.1;
        j["drivers"]["inclinometer"]["resolution_deg"] = 0.001;
        for (auto& d : j["drivers"]["accelerometer"]["duts"]) d["noise_v"] = 0.0002;
        for (auto& p : j["profiles"]) {
            p["settle"]["max_deviation_deg"] = 0.6;  // 6 sigma of a reading
            p["settle"]["max_drift_deg_per_s"] = 2.0;
        }
    });
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "shared.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    constexpr int kPairs = 200;
    int within_1u = 0, beyond_3u = 0, above_shared = 0;
    double sum_z2 = 0;
    for (int k = 0; k < kPairs; ++k) {
        const auto p = pair(own, 0);
        ASSERT_EQ(p.f_deg.size(), 3u) << "pair " << k;
        const double z = (p.offset.offset_deg - kFixtureOffsetDeg) / p.offset.uncertainty_deg;
        within_1u += std::fabs(z) <= 1.0;
        beyond_3u += std::fabs(z) > 3.0;
        sum_z2 += z * z;
        above_shared += p.offset.uncertainty_deg > p.shared_u_deg && p.shared_u_deg > 0.0;
    }
    const double coverage = 100.0 * within_1u / kPairs;
    std::printf("quiet devices, noisy inclinometer: pair offsets' 1-sigma coverage %.1f %% over %d pairs, rms error/u %.3f\n",
                coverage, kPairs, std::sqrt(sum_z2 / kPairs));
    EXPECT_NEAR(coverage, 68.3, 7.0);
    EXPECT_NEAR(std::sqrt(sum_z2 / kPairs), 1.0, 0.12);
    EXPECT_LE(beyond_3u, kPairs / 100 + 1);
    EXPECT_EQ(above_shared, kPairs);
}

namespace {

// Eight DUTs (slots A..H), each E_x = 0.1 k deg; `shim` mounts device
// `shimmed` tilted that much more in the tilt plane (the exposed component
// gains it) — a device knocked or seated on a burr when it was remounted.
// E_x 0.1 k in slot k (at 180 deg the exposed component is −E_x: E_x − shim exposes −E_x + shim).
config::Station eight_dut_station(unsigned seed, int shimmed = -1, double shim_deg = 0.0) {
    return testing_support::eight_dut_station(seed, {0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7}, shimmed, shim_deg);
}

const std::vector<std::string> kEight = {"S0", "S1", "S2", "S3", "S4", "S5", "S6", "S7"};

}  // namespace

// 100 pairs (200 runs) of eight devices, each with one device remounted
// 1.5 deg off for its 180 deg run: its offset then sits 0.75 deg (7 u) from
// the others', chi-squared is non-central with lambda = (0.75/0.104)^2 7/8 =
// 45 on 7 dof, and the test at p < 0.01 (chi2 > 18.5) has the power 0.99: it
// must flag at least 95 of them. (At 1 deg off the power is about 0.8, and 82 of
// 100 were flagged: the test is as sharp as the noise allows, no sharper.) A flagged pair
// is recorded in the fixture's history, flagged, but does not become its
// offset; its devices' reversal results carry the flag and judge no verdict.
TEST(ReversalMonteCarlo, AnEightDevicePairWithOneDeviceMisMountedIsFlagged) {
    TempDir dir("tiltbench-reversal8");
    const std::string path = (dir.path() / "mc8.db").string();
    drv::VirtualClock clock;
    constexpr int kPairs = 100;
    int flagged = 0;
    std::optional<std::int64_t> good_offset;
    for (int k = 0; k < kPairs; ++k) {
        std::int64_t first = 0, second = 0;
        {
            const auto station = eight_dut_station(100 + 2 * k);
            OwnEngine own(station, clock, path);
            first = run_to_end(*own.engine, at(0, std::nullopt, kEight));
            if (k == 0) {  // one correctly mounted pair first: the fixture's offset
                second = run_to_end(*own.engine, at(180, first, kEight));
                const auto p = read_pair(own.store, second);
                ASSERT_EQ(p.offset.consistent, std::optional<bool>(true)) << "p = " << p.offset.p_value.value_or(-1);
                good_offset = p.offset.id;
                first = run_to_end(*own.engine, at(0, std::nullopt, kEight));
            }
        }
        const auto station = eight_dut_station(101 + 2 * k, k % 8, 1.5);
        OwnEngine own(station, clock, path);
        second = run_to_end(*own.engine, at(180, first, kEight));
        const auto p = read_pair(own.store, second);
        ASSERT_EQ(p.e_deg.size(), 8u);
        EXPECT_EQ(p.offset.devices, 8);
        EXPECT_EQ(p.offset.dof, std::optional<int>(7));
        if (p.offset.consistent != std::optional<bool>(false)) {  // missed: it is the fixture's offset now
            good_offset = p.offset.id;
            continue;
        }
        ++flagged;
        for (std::size_t i = 0; i < 8; ++i) EXPECT_EQ(p.flags[i], "pair_inconsistent") << "pair " << k << " device " << i;
        for (const auto& s : own.store.sweeps_of_run(second)) {
            const auto v = own.store.verdict(s.id);
            ASSERT_TRUE(v);
            EXPECT_EQ(v->estimator, "reversal");
            EXPECT_FALSE(v->pass);
            EXPECT_FALSE(v->misalignment_deg);
            EXPECT_NE(v->reason.find("inconsistent"), std::string::npos) << v->reason;
        }
        EXPECT_EQ(own.store.current_fixture_offset(p.offset.fixture_id)->id, *good_offset) << "pair " << k;
    }
    std::printf("%d of %d eight-device pairs with one device 1.5 deg off flagged inconsistent\n", flagged, kPairs);
    EXPECT_GE(flagged, 95);
}

// With "fixture_offset": {"apply": true}, a single-orientation sweep subtracts
// the fixture's current offset (from the latest consistent pair) from every
// estimate and adds its u in quadrature; each estimate records which offset it
// applied, and keeps the value before. Without a measured offset, or with one
// older than max_age_days, nothing is applied and the estimate says why.
TEST(FixtureOffset, ALaterSingleOrientationSweepAppliesTheCurrentOffset) {
    TempDir dir("tiltbench-apply");
    const std::string path = (dir.path() / "a.db").string();
    drv::VirtualClock clock;
    auto applying = [](unsigned seed, double max_age_days) {
        auto st = mounted_station(seed);
        st.fixture_offset.apply = true;
        st.fixture_offset.max_age_days = max_age_days;
        return st;
    };
    const auto sine_of = [](db::Store& store, std::int64_t sweep) {
        for (const auto& e : store.estimates(sweep))
            if (e.estimator == "sine_fit") return e;
        throw std::runtime_error("no sine_fit");
    };
    {
        // No offset measured yet: not applied, and the estimate says why.
        const auto station = applying(31, 90);
        OwnEngine own(station, clock, path);
        const auto run = run_to_end(*own.engine, at(0));
        const auto e = sine_of(own.store, own.store.sweeps_of_run(run)[0].id);
        EXPECT_FALSE(e.fixture_offset_id);
        EXPECT_NE(e.result_json.find("has no offset measured by a consistent reversal pair"), std::string::npos) << e.result_json;
        // The pair measures it (a pair itself applies nothing: it measures f).
        const auto p = read_pair(own.store, run_to_end(*own.engine, at(180, run)));
        ASSERT_EQ(p.offset.consistent, std::optional<bool>(true));
    }
    const auto station = applying(32, 90);
    OwnEngine own(station, clock, path);
    const auto f = own.store.current_fixture_offset(*own.store.find_fixture("sim-station", "sim-plate"));
    ASSERT_TRUE(f);
    const auto run = run_to_end(*own.engine, at(0));
    for (const auto& s : own.store.sweeps_of_run(run)) {
        const auto e = sine_of(own.store, s.id);
        ASSERT_TRUE(e.fixture_offset_id) << s.serial;
        EXPECT_EQ(*e.fixture_offset_id, f->id);
        EXPECT_DOUBLE_EQ(*e.fixture_offset_deg, f->offset_deg);
        const auto j = json::parse(e.result_json);
        const double raw = j["unapplied_misalignment_deg"], raw_u = j["unapplied_uncertainty_deg"];
        EXPECT_DOUBLE_EQ(*e.misalignment_deg, raw - f->offset_deg);
        EXPECT_DOUBLE_EQ(*e.uncertainty_deg, std::hypot(raw_u, f->uncertainty_deg));
        // Raw: E_x + f; applied: E_x, within 3u of the truth.
        const auto* truth = std::find_if(std::begin(kDuts), std::end(kDuts), [&](const MountedTruth& t) { return s.serial == t.serial; });
        EXPECT_NEAR(*e.misalignment_deg, truth->ex_deg, 3 * *e.uncertainty_deg) << s.serial;
        // The verdict judges the corrected value.
        EXPECT_DOUBLE_EQ(*own.store.verdict(s.id)->misalignment_deg, *e.misalignment_deg);
    }
    // An offset older than allowed is not applied.
    auto strict = applying(33, 0.0);
    OwnEngine own2(strict, clock, path);
    const auto late = run_to_end(*own2.engine, at(0));
    const auto e = sine_of(own2.store, own2.store.sweeps_of_run(late)[0].id);
    EXPECT_FALSE(e.fixture_offset_id);
    EXPECT_NE(e.result_json.find("days allowed (fixture_offset.max_age_days)"), std::string::npos) << e.result_json;
}

// An uninformative estimate never judges a verdict: a part judged by
// reciprocal_differential (whose u under these conditions is a guess's over
// its zone) gets verdicts with no value that say why, and the estimate is
// stored flagged.
TEST(MethodQuality, AnUninformativeEstimateJudgesNoVerdict) {
    TempDir dir("tiltbench-uninformative");
    auto station = mounted_station(41);
    station.limits.push_back({"MA-RECIP", 1.0, "reciprocal_differential"});
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "u.db").string());
    auto rq = at(0);
    rq.part_number = "MA-RECIP";
    const auto run = run_to_end(*own.engine, rq);
    for (const auto& s : own.store.sweeps_of_run(run)) {
        for (const auto& e : own.store.estimates(s.id)) {
            if (e.estimator == "reciprocal_differential") {
                EXPECT_EQ(e.informative, std::optional<bool>(false)) << s.serial << ": u " << e.uncertainty_deg.value_or(-1);
                EXPECT_TRUE(e.has_flag("uninformative"));
            }
            if (e.estimator == "sine_fit") {
                EXPECT_EQ(e.informative, std::optional<bool>(true)) << s.serial;
            }
        }
        const auto v = own.store.verdict(s.id);
        ASSERT_TRUE(v);
        EXPECT_EQ(v->estimator, "reciprocal_differential");
        EXPECT_FALSE(v->pass);
        EXPECT_FALSE(v->misalignment_deg);
        EXPECT_NE(v->reason.find("uninformative"), std::string::npos) << v->reason;
    }
}

// Four orientations, 60 campaigns (240 runs in virtual time, 180 device
// results per axis): the 0/180 pair recovers E_x and the 90/270 pair E_y
// within 3u with 1-sigma coverage 68 % (±7 %, 2 binomial sigmas at n = 180),
// and the vector's magnitude, from the device's stored reversals, within 3u
// of the truth's.
TEST(ReversalMonteCarlo, FourOrientationsRecoverTheMisalignmentVector) {
    TempDir dir("tiltbench-vector");
    const auto station = mounted_station(51);
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "v.db").string());
    ASSERT_TRUE(own.engine->preflight().empty());
    constexpr int kCampaigns = 60;
    int n = 0, x_in = 0, y_in = 0, beyond = 0, mag_beyond = 0;
    for (int k = 0; k < kCampaigns; ++k) {
        const auto x = pair(own, 0);
        const auto y = pair(own, 90);
        ASSERT_EQ(x.e_deg.size(), 3u);
        ASSERT_EQ(y.e_deg.size(), 3u);
        for (int i = 0; i < 3; ++i, ++n) {
            const double zx = std::fabs(x.e_deg[i] - kDuts[i].ex_deg) / x.u_deg[i];
            const double zy = std::fabs(y.e_deg[i] - kDuts[i].ey_deg) / y.u_deg[i];
            x_in += zx <= 1;
            y_in += zy <= 1;
            beyond += (zx > 3) + (zy > 3);
            // What GET /devices/{serial}/vector makes of the stored results: the latest per axis.
            const auto rs = own.store.device_reversals(kDuts[i].serial);
            ASSERT_GE(rs.size(), 2u);
            ASSERT_EQ(rs[0].orientation_deg % 180, 90);  // the 90/270 pair is the latest
            ASSERT_EQ(rs[1].orientation_deg % 180, 0);
            const auto v = est::misalignment_vector(rs[1].misalignment_deg, rs[1].uncertainty_deg, rs[0].misalignment_deg,
                                                    rs[0].uncertainty_deg);
            const double truth = std::hypot(kDuts[i].ex_deg, kDuts[i].ey_deg);
            mag_beyond += std::fabs(v.magnitude_deg - truth) > 3 * v.magnitude_u_deg;
        }
    }
    const double cx = 100.0 * x_in / n, cy = 100.0 * y_in / n;
    std::printf("four orientations over %d device campaigns: 1-sigma coverage E_x %.1f %%, E_y %.1f %%; %d of %d beyond 3u; "
                "|E| beyond 3u in %d\n",
                n, cx, cy, beyond, 2 * n, mag_beyond);
    EXPECT_NEAR(cx, 68.3, 7.0);
    EXPECT_NEAR(cy, 68.3, 7.0);
    EXPECT_LE(beyond, 2 * n / 100 + 1);
    EXPECT_LE(mag_beyond, n / 100 + 1);
}

// The GUM budget of each judged result: the fit's type-A u with its degrees
// of freedom, the inclinometer's certificate (U/k) and resolution (/√12),
// the part's mounting stack-up (RSS/√3); combined by root sum square, ν_eff
// by Welch–Satterthwaite, U = t(0.975; ν_eff) u_c. A guard-band part passes
// only when |E| + U is inside the limit, and says so when that alone fails it.
TEST(Budget, EachResultCarriesItsGumBudgetAndAGuardBandUsesIt) {
    TempDir dir("tiltbench-budget");
    auto j = json::parse(config::default_station_json());
    j["instruments"] = {{"inclinometer", {{"model", "WT901C"}, {"calibration_u_deg", 0.02}, {"calibration_k", 2}, {"resolution_deg", 0.01}}}};
    j["limits"].push_back({{"part_number", "MA-GB"}, {"max_abs_misalignment_deg", 0.8}, {"verdict_rule", "guard_band"}});
    const auto layers = json::parse(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/stackup-paper.json"));
    j["limits"].push_back({{"part_number", "MA-ST"}, {"max_abs_misalignment_deg", 2.0}, {"stackup", layers}});
    auto loaded = config::load_station(j.dump(), "budget");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    const auto& station = *loaded.station;
    ASSERT_TRUE(station.limit("MA-ST")->stackup_rss_deg);
    // The effective config keeps the layers, and loads again to the same.
    const auto again = config::load_station(station.effective.dump(), "effective");
    ASSERT_TRUE(again.station) << again.errors.front();
    EXPECT_EQ(again.station->limit("MA-ST")->stackup_rss_deg, station.limit("MA-ST")->stackup_rss_deg);
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "b.db").string());
    auto rq = at(0);
    rq.part_number = "MA-GB";
    int guard_band_failures = 0;
    for (const auto& s : own.store.sweeps_of_run(run_to_end(*own.engine, rq))) {
        db::EstimateRow e;
        for (const auto& x : own.store.estimates(s.id))
            if (x.estimator == "sine_fit") e = x;
        const auto b = json::parse(e.result_json)["budget"];
        ASSERT_EQ(b["terms"].size(), 5u) << b.dump();
        EXPECT_EQ(b["terms"][0]["type"], "A");
        EXPECT_DOUBLE_EQ(b["terms"][0]["u_deg"].get<double>(), *e.uncertainty_deg);
        EXPECT_DOUBLE_EQ(b["terms"][1]["u_deg"].get<double>(), 0.01);                  // U/k
        EXPECT_DOUBLE_EQ(b["terms"][2]["u_deg"].get<double>(), 0.01 / std::sqrt(12.0));  // resolution
        // No fixture offset measured yet: the bound it may hold (fixture_offset.bound_deg 0.2), rectangular.
        EXPECT_EQ(b["terms"][3]["name"], "fixture offset (unmeasured)");
        EXPECT_DOUBLE_EQ(b["terms"][3]["u_deg"].get<double>(), 0.2 / std::sqrt(3.0));
        // The nonlinearity term (issue 28): the bias the harmonic fit's K2 gives sine_fit on this arc, by hand from
        // the K2, its u and the arc's sensitivity stored with the estimate. The symmetric quick profile makes it small.
        const auto nl = json::parse(e.result_json)["nonlinearity"];
        ASSERT_TRUE(nl.is_object()) << e.result_json;
        EXPECT_EQ(b["terms"][4]["name"], "nonlinearity (2nd harmonic)");
        EXPECT_EQ(b["terms"][4]["type"], "B");
        const double bias_u = std::fabs(nl["sensitivity_deg_per_k2"].get<double>()) * nl["k2_u_per_g"].get<double>();
        EXPECT_NEAR(nl["bias_u_deg"].get<double>(), bias_u, 1e-12);
        const double nl_u = std::hypot(nl["bias_deg"].get<double>(), bias_u);
        EXPECT_NEAR(b["terms"][4]["u_deg"].get<double>(), nl_u, 1e-12);
        EXPECT_LT(nl_u, 0.2 * *e.uncertainty_deg) << "an arc symmetric about -90 deg";
        const double uc = std::sqrt(std::pow(*e.uncertainty_deg, 2) + 1e-4 + 1e-4 / 12 + 0.04 / 3 + nl_u * nl_u);
        EXPECT_NEAR(b["combined_u_deg"].get<double>(), uc, 1e-12);
        // ν_eff = u_c⁴ / (u_A⁴ / ν_A): the type-B terms are exact.
        const double nu_a = json::parse(e.result_json)["residual_dof"];
        EXPECT_NEAR(b["effective_dof"].get<double>(), std::pow(uc, 4) / (std::pow(*e.uncertainty_deg, 4) / nu_a), 1e-6);
        EXPECT_GT(b["coverage_factor"].get<double>(), 1.96);
        EXPECT_LT(b["coverage_factor"].get<double>(), 2.0);
        const double U = b["expanded_u_deg"];
        EXPECT_NEAR(U, b["coverage_factor"].get<double>() * uc, 1e-12);
        const auto v = own.store.verdict(s.id);
        ASSERT_TRUE(v);
        EXPECT_EQ(v->rule, "guard_band");
        EXPECT_DOUBLE_EQ(*v->expanded_uncertainty_deg, U);
        const double E = std::fabs(*e.misalignment_deg);
        EXPECT_EQ(v->pass, E + U <= 0.8) << s.serial << ": |E| " << E << ", U " << U;
        if (E <= 0.8 && E + U > 0.8) {
            ++guard_band_failures;
            EXPECT_NE(v->reason.find("|E| is inside the limit, |E| + U"), std::string::npos) << v->reason;
        }
    }
    EXPECT_GE(guard_band_failures, 1);  // MA7 (E 0.74): inside 0.8, not by U
    // The determinations have the guard band's third outcome: inside the limit by less than U is no verdict, never a
    // pass; fail only beyond the limit by more than U. A pass states its false-accept probability.
    int undecided = 0;
    for (const auto& s : own.store.sweeps_of_run(1)) {
        const auto ds = own.store.device_determinations(s.serial);
        ASSERT_EQ(ds.size(), 1u) << s.serial;
        const auto& d = ds[0];
        EXPECT_EQ(d.rule, "guard_band");
        ASSERT_TRUE(d.value_deg && d.expanded_u_deg && d.u_deg);
        const double a = std::fabs(*d.value_deg), U = *d.expanded_u_deg;
        const auto want = a + U <= 0.8 ? db::DeterminationState::pass
                          : a - U > 0.8 ? db::DeterminationState::fail
                                        : db::DeterminationState::no_verdict;
        EXPECT_EQ(d.state, want) << s.serial << ": |E| " << a << ", U " << U << ": " << d.reason;
        if (d.state == db::DeterminationState::no_verdict) {
            ++undecided;
            EXPECT_NE(d.reason.find("within U"), std::string::npos) << d.reason;
        }
        EXPECT_EQ(d.false_accept_probability.has_value(), d.state == db::DeterminationState::pass);
        if (d.false_accept_probability) {
            EXPECT_LT(*d.false_accept_probability, 0.05);  // |E| + U <= L: a few % at most
        }
    }
    EXPECT_EQ(undecided, guard_band_failures);
    // A part with a stack-up: its term, u = RSS/√3.
    rq.part_number = "MA-ST";
    rq.lot = "L-ST";
    const auto run = run_to_end(*own.engine, rq);
    for (const auto& x : own.store.estimates(own.store.sweeps_of_run(run)[0].id))
        if (x.estimator == "sine_fit") {
            const auto terms = json::parse(x.result_json)["budget"]["terms"];
            ASSERT_EQ(terms.size(), 6u);
            EXPECT_EQ(terms[4]["name"], "nonlinearity (2nd harmonic)");
            EXPECT_EQ(terms[5]["name"], "mounting stack-up");
            EXPECT_NEAR(terms[5]["u_deg"].get<double>(), *station.limit("MA-ST")->stackup_rss_deg / std::sqrt(3.0), 1e-12);
        }
}

