// The lot's outlier rule judged against a known truth (Monte Carlo): a value
// is an outlier of the process when it stands beyond 3.5 of
// sqrt(s^2 + u_i^2) from the lot's median (s = MAD / 0.6745, u_i its own
// standard uncertainty). Lots of 25 devices from one process, N(0.2, 0.1)
// deg; each measured with u = 0.05 deg, or one in ten with a noisy sweep,
// u = 0.5 deg (the case: a good device flagged because its value
// was uncertain, with the lot's MAD the size of u).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "tiltbench/db/lot_statistics.hpp"

using namespace tiltbench::db;

namespace {

struct Lot {
    LotMembers members;
    std::vector<bool> noisy;  // per member: measured with u = 0.5
};

// One lot: each device's true E from the process, its measured value x = E + N(0, u); `excursion`: the last
// device is off the process by that much (a real outlier), measured with the small u.
Lot draw(std::mt19937_64& rng, int n, double excursion, bool with_u) {
    std::normal_distribution<double> process(0.2, 0.1), unit(0.0, 1.0);
    std::bernoulli_distribution noisy(0.1);
    Lot lot;
    for (int i = 0; i < n; ++i) {
        const bool is_noisy = i < n - 1 && noisy(rng);
        const double u = is_noisy ? 0.5 : 0.05;
        const double truth = process(rng) + (i == n - 1 ? excursion : 0.0);
        LotMember m;
        m.serial = "D" + std::to_string(i);
        m.sweep_id = i + 1;
        m.estimates.push_back({"sine_fit", true, truth + u * unit(rng), with_u ? u : 0.0, "{}", 2.0, 0.1});
        lot.members.members.push_back(std::move(m));
        lot.noisy.push_back(is_noisy);
    }
    return lot;
}

struct Rates {
    long noisy = 0, noisy_flagged = 0, clean = 0, clean_flagged = 0, excursions = 0, excursions_flagged = 0;
};

Rates simulate(int lots, double excursion, bool with_u, unsigned seed) {
    std::mt19937_64 rng(seed);
    Rates r;
    for (int k = 0; k < lots; ++k) {
        const auto lot = draw(rng, 25, excursion, with_u);
        const auto st = lot_statistics_of("L", lot.members, {"sine_fit"});
        std::vector<bool> flagged(25, false);
        for (const auto& o : st.estimators[0].outliers) flagged[static_cast<std::size_t>(o.sweep_id - 1)] = true;
        for (std::size_t i = 0; i < 25; ++i) {
            const bool last = i == 24 && excursion != 0;
            if (last) {
                ++r.excursions;
                r.excursions_flagged += flagged[i];
            } else if (lot.noisy[i]) {
                ++r.noisy;
                r.noisy_flagged += flagged[i];
            } else {
                ++r.clean;
                r.clean_flagged += flagged[i];
            }
        }
    }
    return r;
}

}  // namespace

// No device is off the process. With its own u, a noisy value stands about
// N(0, 1) from the median in units of sqrt(s^2 + u^2): P(|z| > 3.5) ~ 5e-4 a
// device. Over ~5000 noisy devices (2000 lots) a true rate of 1e-3 gives 5
// flags (sd 2.2): more than 25 has a probability below 1e-6 under it, so
// "at most 25" tolerates a rate twice the expected without passing a rule
// that flags 0.5 % or more. The clean devices the same, bound 1e-3 of ~45000
// (45 expected at 1e-3; at most 90). And the rule without u (the modified
// z-score) flags the noisy devices by the hundreds: the test can fail.
TEST(LotOutliers, ANoisyValueOfAGoodDeviceIsNotAnOutlierOfTheProcess) {
    const auto with = simulate(2000, 0.0, true, 20261224);
    ASSERT_GT(with.noisy, 4000);
    EXPECT_LE(with.noisy_flagged, 25) << "of " << with.noisy << " noisy devices";
    EXPECT_LE(with.clean_flagged, with.clean / 1000 * 2) << "of " << with.clean << " clean devices";
    const auto without = simulate(2000, 0.0, false, 20261224);
    EXPECT_GT(without.noisy_flagged, without.noisy / 5) << "the rule without u flags a noisy good device often";
    std::printf("with u: %ld of %ld noisy, %ld of %ld clean flagged; without u: %ld of %ld noisy, %ld of %ld clean\n",
                with.noisy_flagged, with.noisy, with.clean_flagged, with.clean, without.noisy_flagged, without.noisy,
                without.clean_flagged, without.clean);
}

// A device 1 deg off the process, measured well (u = 0.05): z ~ 1 / sqrt(s^2 +
// 0.05^2) ~ 7. Flagged in nearly every lot: in at least 1970 of 2000 (a true
// rate of 0.995 makes fewer than 1970 a 1e-6 event; the expected rate is
// above 0.999). Its z is in the result with its u.
TEST(LotOutliers, ADeviceOffTheProcessIsStillAnOutlier) {
    const auto r = simulate(2000, 1.0, true, 7);
    EXPECT_EQ(r.excursions, 2000);
    EXPECT_GE(r.excursions_flagged, 1970);
    EXPECT_LE(r.noisy_flagged, 25);
    std::mt19937_64 rng(11);
    const auto lot = draw(rng, 25, 1.0, true);
    const auto st = lot_statistics_of("L", lot.members, {"sine_fit"});
    ASSERT_FALSE(st.estimators[0].outliers.empty());
    const auto& o = st.estimators[0].outliers.back();
    EXPECT_EQ(o.serial, "D24");
    EXPECT_EQ(o.u_deg, 0.05);
    const double s = *st.estimators[0].mad_deg / 0.6745;
    EXPECT_NEAR(o.z, (o.misalignment_deg - *st.estimators[0].median_deg) / std::sqrt(s * s + 0.05 * 0.05), 1e-12);
}

// The single-sweep estimators compare a lot's values at one orientation: a
// member judged by a reversal pair has its sine_fit on the 180 deg sweep,
// which reads another quantity (-E plus the offset). It is left out, and
// counted, not mixed in.
TEST(LotOutliers, SweepsAtAnotherOrientationAreLeftOutNotMixedIn) {
    std::mt19937_64 rng(3);
    auto lot = draw(rng, 8, 0.0, true);
    lot.members.members[2].orientation_deg = 180;
    lot.members.members[2].estimates[0].misalignment_deg = -3.0;  // what a 180 deg sweep reads
    lot.members.members[2].estimates.push_back({"reversal", true, 0.25, 0.03, "{}", std::nullopt, std::nullopt});
    const auto st = lot_statistics_of("L", lot.members, {"sine_fit", "reversal"});
    EXPECT_EQ(st.estimators[0].devices, 7);
    EXPECT_EQ(st.estimators[0].left_out, 1);
    EXPECT_EQ(*st.estimators[0].orientation_deg, 0);
    EXPECT_GT(*st.estimators[0].min_deg, -1.0) << "the 180 deg sweep's value is not in the 0 deg statistics";
    EXPECT_EQ(st.estimators[1].devices, 1);  // the reversal is orientation-free per axis: 180 % 180 = 0
    EXPECT_EQ(st.estimators[1].left_out, 0);
}
