// prepare_sweep: validation names the problem; sorting and averaging.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "synth.hpp"
#include "tiltbench/estimators/sine_fit.hpp"
#include "tiltbench/estimators/suite.hpp"
#include "tiltbench/estimators/sweep.hpp"

using namespace tiltbench;
using namespace tiltbench::synth;

namespace {
est::Channel five_points() {
    est::Channel c;
    c.angle_deg = {-90, -45, 0, 45, 90};
    for (double a : c.angle_deg) c.output_v.push_back(2.0 + 0.1 * std::sin(a * est::kRadPerDeg));
    return c;
}
}  // namespace

TEST(PrepareSweep, AcceptsFivePointsAndKeepsThem) {
    auto p = est::prepare_sweep(five_points());
    ASSERT_TRUE(p.sweep) << p.error.message;
    EXPECT_EQ(p.sweep->size(), 5u);
    EXPECT_TRUE(p.sweep->notes.empty());
}

TEST(PrepareSweep, TooFewPoints) {
    auto c = five_points();
    c.angle_deg.pop_back();
    c.output_v.pop_back();
    auto p = est::prepare_sweep(c);
    ASSERT_FALSE(p.sweep);
    EXPECT_NE(p.error.message.find("at least 5"), std::string::npos) << p.error.message;
}

TEST(PrepareSweep, DuplicatesCountOnceTowardsTheMinimum) {
    auto c = five_points();
    c.angle_deg[4] = 45;  // now only 4 distinct angles
    auto p = est::prepare_sweep(c);
    ASSERT_FALSE(p.sweep);
    EXPECT_NE(p.error.message.find("4 distinct"), std::string::npos) << p.error.message;
}

TEST(PrepareSweep, NaNAndInfNameThePoint) {
    for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
        auto c = five_points();
        c.output_v[2] = bad;
        auto p = est::prepare_sweep(c);
        ASSERT_FALSE(p.sweep);
        ASSERT_TRUE(p.error.point);
        EXPECT_EQ(*p.error.point, 2u);
        EXPECT_NE(p.error.message.find("point 3: output"), std::string::npos) << p.error.message;

        c = five_points();
        c.angle_deg[1] = bad;
        p = est::prepare_sweep(c);
        ASSERT_FALSE(p.sweep);
        EXPECT_EQ(*p.error.point, 1u);
        EXPECT_NE(p.error.message.find("angle"), std::string::npos);
    }
}

TEST(PrepareSweep, LengthMismatch) {
    auto c = five_points();
    c.output_v.pop_back();
    auto p = est::prepare_sweep(c);
    ASSERT_FALSE(p.sweep);
    EXPECT_NE(p.error.message.find("different lengths"), std::string::npos);
}

TEST(PrepareSweep, FlatSignalIsAnError) {
    auto c = five_points();
    for (auto& v : c.output_v) v = 2.09;
    auto p = est::prepare_sweep(c);
    ASSERT_FALSE(p.sweep);
    EXPECT_NE(p.error.message.find("flat"), std::string::npos) << p.error.message;
}

TEST(PrepareSweep, SignalBuriedInNoiseIsNoSensitivity) {
    // Pure noise: no sine to fit. sine_fit and the suite say so, not a number.
    auto m = paper_sensor();
    m.sensitivity_v_per_g = 0.0;
    auto s = prepared(synth_channel(m, -110, 90, 1, 0.002, 7));
    auto e = est::sine_fit(s);
    EXPECT_FALSE(e.ok());
    EXPECT_EQ(e.failure, est::Failure::invalid_input);
    EXPECT_NE(e.error.find("no sensitivity"), std::string::npos) << e.error;
    EXPECT_TRUE(std::isnan(e.misalignment_deg));
    auto a = est::analyze_channel(s);
    ASSERT_TRUE(a.input_error);
    EXPECT_NE(a.input_error->message.find("no sensitivity"), std::string::npos);
}

TEST(PrepareSweep, UnsortedInputIsSorted) {
    auto c = five_points();
    std::swap(c.angle_deg[0], c.angle_deg[3]);
    std::swap(c.output_v[0], c.output_v[3]);
    auto p = est::prepare_sweep(c);
    ASSERT_TRUE(p.sweep);
    EXPECT_TRUE(std::is_sorted(p.sweep->angle_deg.begin(), p.sweep->angle_deg.end()));
    EXPECT_DOUBLE_EQ(p.sweep->output_v[0], five_points().output_v[0]);
    ASSERT_EQ(p.sweep->notes.size(), 1u);
    EXPECT_NE(p.sweep->notes[0].find("sorted"), std::string::npos);
}

TEST(PrepareSweep, DuplicateAnglesAreAveragedWithTheirDeviations) {
    auto c = five_points();
    c.angle_deg.push_back(0.0);
    c.output_v.push_back(c.output_v[2] + 0.01);
    c.output_std_v = {0.04, 0.04, 0.004, 0.04, 0.04, 0.004};  // they differ: weighted
    c.sample_count.assign(6, 16.0);
    auto p = est::prepare_sweep(c);
    ASSERT_TRUE(p.sweep);
    ASSERT_EQ(p.sweep->size(), 5u);
    EXPECT_NEAR(p.sweep->output_v[2], five_points().output_v[2] + 0.005, 1e-15);
    // each point: 0.004/sqrt(16) = 0.001; the mean of two: 0.001/sqrt(2)
    EXPECT_NEAR(p.sweep->sigma_v[2], 0.001 / std::sqrt(2.0), 1e-15);
    EXPECT_NEAR(p.sweep->sigma_v[0], 0.01, 1e-15);
    EXPECT_NE(p.sweep->notes.back().find("1 point(s) at duplicate angles averaged"), std::string::npos);
}

TEST(PrepareSweep, DeviationsOfFewSamplesAreNotWeights) {
    auto c = five_points();
    c.output_std_v.assign(5, 0.002);
    c.sample_count = {16, 16, 4, 16, 16};
    auto p = est::prepare_sweep(c);
    ASSERT_TRUE(p.sweep);
    EXPECT_FALSE(p.sweep->weighted());
    ASSERT_EQ(p.sweep->notes.size(), 1u);
    EXPECT_NE(p.sweep->notes[0].find("only 4 samples"), std::string::npos) << p.sweep->notes[0];
    c.sample_count.clear();  // deviations of the means themselves: trusted
    EXPECT_TRUE(est::prepare_sweep(c).sweep->weighted());
}

TEST(PrepareSweep, BadDeviationsAndCounts) {
    auto c = five_points();
    c.output_std_v = {0.002, 0.002, 0.0, 0.002, 0.002};
    auto p = est::prepare_sweep(c);
    ASSERT_FALSE(p.sweep);
    EXPECT_EQ(*p.error.point, 2u);
    EXPECT_NE(p.error.message.find("standard deviation"), std::string::npos);

    c.output_std_v.assign(5, 0.002);
    c.sample_count = {4, 4, 4, 2.5, 4};
    p = est::prepare_sweep(c);
    ASSERT_FALSE(p.sweep);
    EXPECT_EQ(*p.error.point, 3u);
    EXPECT_NE(p.error.message.find("sample count"), std::string::npos);

    c.sample_count = {4, 4};
    p = est::prepare_sweep(c);
    ASSERT_FALSE(p.sweep);
    EXPECT_NE(p.error.message.find("sample counts have 2 values"), std::string::npos);
}

TEST(PrepareSweep, ShortArcIsNotApplicableForTheFits) {
    auto s = prepared(synth_channel(paper_sensor(), -100, -80, 1));
    auto e = est::sine_fit(s);
    EXPECT_FALSE(e.ok());
    EXPECT_EQ(e.failure, est::Failure::not_applicable);
    EXPECT_NE(e.error.find("spans 20.0 deg"), std::string::npos) << e.error;
}

TEST(Wrap180, MapsIntoHalfOpenInterval) {
    EXPECT_DOUBLE_EQ(est::wrap180_deg(180.0), 180.0);
    EXPECT_DOUBLE_EQ(est::wrap180_deg(-180.0), 180.0);
    EXPECT_DOUBLE_EQ(est::wrap180_deg(270.0), -90.0);
    EXPECT_DOUBLE_EQ(est::wrap180_deg(-270.0), 90.0);
    EXPECT_DOUBLE_EQ(est::wrap180_deg(725.0), 5.0);
}

// Reference values computed independently (Python, closed forms: χ²(1) tail =
// erfc(√(T/2)); even df: Q(m, x) = e^−x Σ_{j<m} x^j/j!).
TEST(Bartlett, MatchesReferenceValues) {
    EXPECT_NEAR(est::bartlett_p({1, 2}, {10, 10}), 0.05109413826491855, 1e-9);
    EXPECT_NEAR(est::bartlett_p({1, 1.5, 2, 0.7, 1.2}, {16, 16, 20, 12, 16}), 0.0026693719340686994, 1e-9);
    for (const auto& [amp, p] : {std::pair{0.25, 0.7663521091638801}, {0.3, 0.0010375038492750621}}) {
        std::vector<double> s;
        for (int i = 0; i < 201; ++i) s.push_back(1 + amp * std::sin(i));
        EXPECT_NEAR(est::bartlett_p(s, std::vector<double>(201, 16)), p, 1e-9 + 1e-7 * p) << amp;
    }
    EXPECT_DOUBLE_EQ(est::bartlett_p({0.3, 0.3, 0.3}, {16, 16, 16}), 1.0);
    EXPECT_DOUBLE_EQ(est::bartlett_p({0.3}, {16}), 1.0);     // one point: nothing to compare
    EXPECT_DOUBLE_EQ(est::bartlett_p({0.3, 0.4}, {1, 16}), 1.0);  // a count of 1 has no deviation
}

TEST(PrepareSweep, DeviationsWeightOnlyWhenTheyDiffer) {
    auto c = five_points();
    c.sample_count.assign(5, 16);
    c.output_std_v = {0.0020, 0.0023, 0.0018, 0.0021, 0.0019};  // one noise level
    auto p = est::prepare_sweep(c);
    ASSERT_TRUE(p.sweep);
    EXPECT_FALSE(p.sweep->weighted());
    ASSERT_EQ(p.sweep->notes.size(), 1u);
    EXPECT_NE(p.sweep->notes[0].find("agree with one noise level (Bartlett p = "), std::string::npos) << p.sweep->notes[0];
    c.output_std_v = {0.002, 0.002, 0.002, 0.02, 0.02};  // ten times noisier near +90
    p = est::prepare_sweep(c);
    ASSERT_TRUE(p.sweep);
    EXPECT_TRUE(p.sweep->weighted());
    EXPECT_NE(p.sweep->notes[0].find("deviations differ (Bartlett p = "), std::string::npos) << p.sweep->notes[0];
    EXPECT_NEAR(p.sweep->sigma_v[4], 0.02 / 4, 1e-15);
}
