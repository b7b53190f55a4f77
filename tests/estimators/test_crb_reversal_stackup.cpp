#include <gtest/gtest.h>

#include <random>

#include <cmath>

#include "synth.hpp"
#include "tiltbench/estimators/crb.hpp"
#include "tiltbench/estimators/reversal.hpp"
#include "tiltbench/estimators/sweep.hpp"
#include "tiltbench/estimators/stackup.hpp"

using namespace tiltbench;
using namespace tiltbench::synth;

TEST(CramerRao, FullCircleMatchesTheClosedForm) {
    // N points evenly round 360 deg: F = diag(N, N/2, B^2 N/2)/σ², so
    // crb(E) = σ / (B sqrt(N/2)) rad, the same with B known.
    const int n = 360;
    auto s = prepared(synth_channel(paper_sensor(0.3), -180, 179, 1));
    ASSERT_EQ(s.size(), static_cast<std::size_t>(n));
    const double sigma = 0.002, b = 0.1;
    auto c = est::cramer_rao(s, {b, 0.3, sigma});
    const double expected_deg = sigma / (b * std::sqrt(n / 2.0)) * est::kDegPerRad;
    EXPECT_NEAR(c.crb_deg, expected_deg, 1e-9);
    EXPECT_NEAR(c.crb_known_b_deg, expected_deg, 1e-9);
}

TEST(CramerRao, PartialArcIsWorseAndKnownSensitivityHelps) {
    auto full = prepared(synth_channel(paper_sensor(), -180, 179, 1));
    auto paper = prepared(synth_channel(paper_sensor()));
    auto a = est::cramer_rao(full, {0.1, 0.42, 0.002});
    auto b = est::cramer_rao(paper, {0.1, 0.42, 0.002});
    EXPECT_GT(b.crb_deg, a.crb_deg * std::sqrt(360.0 / 201.0));  // more than fewer points explain
    EXPECT_LT(b.crb_known_b_deg, b.crb_deg);
    // The figure of issue 2's example output for the paper's sweep.
    EXPECT_NEAR(b.crb_deg, 0.218, 0.01);
}

TEST(CramerRao, ScalesWithNoiseAndZeroNoiseIsZero) {
    auto s = prepared(synth_channel(paper_sensor()));
    auto one = est::cramer_rao(s, {0.1, 0.42, 0.001});
    auto two = est::cramer_rao(s, {0.1, 0.42, 0.002});
    EXPECT_NEAR(two.crb_deg, 2 * one.crb_deg, 1e-12);
    EXPECT_EQ(est::cramer_rao(s, {0.1, 0.42, 0.0}).crb_deg, 0.0);
}

TEST(Reversal, SeparatesDeviceFromFixture) {
    // device +0.42, fixture/inclinometer zero +0.15: the sweeps read 0.57 and -0.27.
    auto r = est::combine_reversal(0.57, 0.2, -0.27, 0.2);
    EXPECT_NEAR(r.device_misalignment_deg, 0.42, 1e-12);
    EXPECT_NEAR(r.fixture_offset_deg, 0.15, 1e-12);
    EXPECT_NEAR(r.device_uncertainty_deg, std::hypot(0.2, 0.2) / 2, 1e-12);
    EXPECT_NEAR(r.fixture_uncertainty_deg, r.device_uncertainty_deg, 1e-15);
}

// Three devices agreeing about the fixture (within their u): one offset,
// the weighted mean; one of them 10u away (mis-mounted): p far below 0.01.
TEST(Reversal, APairsDevicesAgreeAboutTheFixtureOrThePairIsInconsistent) {
    const std::vector<est::Reversal> agree = {{0.4, 0.1, -0.16, 0.1}, {0.7, 0.1, -0.14, 0.1}, {0.5, 0.2, -0.15, 0.2}};
    const auto p = est::pair_fixture_offset(agree);
    // weights 100, 100, 25: (-16 - 14 - 3.75)/225
    EXPECT_NEAR(p.fixture_offset_deg, (-0.16 * 100 - 0.14 * 100 - 0.15 * 25) / 225, 1e-12);
    EXPECT_NEAR(p.fixture_uncertainty_deg, 1 / std::sqrt(225.0), 1e-12);
    EXPECT_EQ(p.dof, 2);
    EXPECT_NEAR(p.p_value, std::exp(-p.chi2 / 2), 1e-12);  // χ² on 2 dof: p = e^(−χ²/2)
    EXPECT_TRUE(p.consistent);
    auto moved = agree;
    moved[1].fixture_offset_deg = -0.15 + 1.0;  // 10u off
    const auto q = est::pair_fixture_offset(moved);
    EXPECT_LT(q.p_value, 1e-6);
    EXPECT_FALSE(q.consistent);
    const auto one = est::pair_fixture_offset({agree[0]});
    EXPECT_EQ(one.dof, 0);
    EXPECT_EQ(one.p_value, 1.0);
    EXPECT_TRUE(one.consistent);
    EXPECT_NEAR(est::chi2_upper_p(3.841458820694124, 1), 0.05, 1e-9);  // the tabled 95 % point of χ²₁
}

// Devices swept with the same angle readings share a part c of their
// offsets' errors. n devices alike (u, c): the generalised mean's variance is
// c² + (u² − c²)/n, which no number of devices brings below c²; the shared
// part shifts every offset alike, so the chi-squared does not see it; the
// combined reversal takes c = √(a₁² + a₂²)/2 from the two sweeps' angle parts.
TEST(Reversal, ASharedAngleErrorIsNotAveragedAwayOverThePairsDevices) {
    const double u = 0.1, c = 0.06;
    std::vector<est::Reversal> alike;
    for (double f : {-0.16, -0.14, -0.15, -0.13}) alike.push_back({0.4, u, f, u, c});
    const auto p = est::pair_fixture_offset(alike);
    EXPECT_NEAR(p.fixture_offset_deg, -0.145, 1e-12);  // alike: the plain mean
    EXPECT_NEAR(p.fixture_uncertainty_deg, std::sqrt(c * c + (u * u - c * c) / 4), 1e-12);
    EXPECT_NEAR(p.shared_u_deg, c, 1e-15);
    // χ² over the differences alone: Σ (fᵢ − f̄)² / (u² − c²).
    EXPECT_NEAR(p.chi2, (0.015 * 0.015 * 2 + 0.005 * 0.005 * 2) / (u * u - c * c), 1e-12);
    auto shifted = alike;
    for (auto& d : shifted) d.fixture_offset_deg += 0.3;
    EXPECT_NEAR(est::pair_fixture_offset(shifted).chi2, p.chi2, 1e-12);
    EXPECT_NEAR(est::pair_fixture_offset(shifted).fixture_offset_deg, p.fixture_offset_deg + 0.3, 1e-12);
    std::vector<est::Reversal> many(100, {0.4, u, -0.15, u, c});
    EXPECT_GT(est::pair_fixture_offset(many).fixture_uncertainty_deg, c);
    // Unequal devices: against Σ⁻¹ written out for two, Σ = [[u₁², c₁c₂], [c₁c₂, u₂²]].
    const std::vector<est::Reversal> two = {{0.4, 0.1, -0.10, 0.1, 0.05}, {0.7, 0.2, -0.20, 0.2, 0.08}};
    const double s11 = 0.01, s22 = 0.04, s12 = 0.05 * 0.08, det = s11 * s22 - s12 * s12;
    const double i11 = s22 / det, i22 = s11 / det, i12 = -s12 / det;
    const double one = i11 + i22 + 2 * i12;
    const double mean = ((i11 + i12) * -0.10 + (i22 + i12) * -0.20) / one;
    const auto q = est::pair_fixture_offset(two);
    EXPECT_NEAR(q.fixture_offset_deg, mean, 1e-12);
    EXPECT_NEAR(q.fixture_uncertainty_deg, 1 / std::sqrt(one), 1e-12);
    const double r1 = -0.10 - mean, r2 = -0.20 - mean;
    EXPECT_NEAR(q.chi2, i11 * r1 * r1 + i22 * r2 * r2 + 2 * i12 * r1 * r2, 1e-9);
    const auto r = est::combine_reversal(0.57, 0.2, -0.27, 0.2, 0.03, 0.04);
    EXPECT_NEAR(r.fixture_shared_u_deg, 0.025, 1e-15);
}

// The vector's propagated uncertainties against 200 000 draws of (E_x, E_y).
TEST(Reversal, FourOrientationsGiveTheVectorWithItsCovariance) {
    const double ex = 0.42, ux = 0.05, ey = -0.30, uy = 0.08;
    const auto v = est::misalignment_vector(ex, ux, ey, uy);
    EXPECT_NEAR(v.magnitude_deg, std::hypot(0.42, 0.30), 1e-12);
    EXPECT_NEAR(v.direction_deg, std::atan2(-0.30, 0.42) * 180 / M_PI, 1e-12);
    EXPECT_TRUE(v.resolved);
    std::mt19937_64 rng(5);
    std::normal_distribution<double> z(0, 1);
    const int n = 200000;
    double sm = 0, sm2 = 0, sa = 0, sa2 = 0, sma = 0;
    for (int i = 0; i < n; ++i) {
        const double x = ex + ux * z(rng), y = ey + uy * z(rng);
        const double m = std::hypot(x, y), a = std::atan2(y, x) * 180 / M_PI;
        sm += m, sm2 += m * m, sa += a, sa2 += a * a, sma += m * a;
    }
    const double mm = sm / n, ma = sa / n;
    const double sd_m = std::sqrt(sm2 / n - mm * mm), sd_a = std::sqrt(sa2 / n - ma * ma), cov = sma / n - mm * ma;
    EXPECT_NEAR(v.magnitude_u_deg / sd_m, 1.0, 0.03);
    EXPECT_NEAR(v.direction_u_deg / sd_a, 1.0, 0.05);
    EXPECT_NEAR(v.cov_magnitude_direction_deg2 / cov, 1.0, 0.1);
    // Near zero the direction is not resolved.
    EXPECT_FALSE(est::misalignment_vector(0.01, 0.05, 0.0, 0.05).resolved);
}

TEST(Stackup, ReproducesThePapersTable2) {
    const std::vector<est::StackupLayer> layers = {
        {"Evaluation Board", 50200, 1575, 1725}, {"Socket", 40132, 5400, 5600},
        {"Package base", 40132, 940, 1092},      {"Epoxy", 40000, 45, 55},
        {"Glass substrate", 8400, 699, 701},     {"Silicon", 8400, 11, 12}};
    auto s = est::stackup(layers);
    const double table2[] = {0.1712, 0.2855, 0.2170, 0.0143, 0.0136, 0.0068};
    ASSERT_EQ(s.rows.size(), 6u);
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(s.rows[i].tilt_deg, table2[i], 0.5e-4) << s.rows[i].name;
    EXPECT_NEAR(s.rows[1].thickness_difference_um, 200.0, 1e-12);
    EXPECT_NEAR(s.worst_case_deg, 0.7085, 0.5e-4);
    EXPECT_NEAR(s.largest_reversed_deg, 0.1374, 1e-4);  // "reduces to 0.1374"
    EXPECT_EQ(s.largest_layer, "Socket");
    EXPECT_EQ(s.smallest_layer, "Silicon");
    EXPECT_NEAR(s.most_likely_deg, 0.4161, 1e-4);        // "This in our case is 0.4161"
    double sum_sq = 0;
    for (double t : table2) sum_sq += t * t;
    EXPECT_NEAR(s.rss_deg, std::sqrt(sum_sq), 1e-4);
}
