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
    EXPECT_FALSE(e.ok);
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
    c.output_std_v.assign(6, 0.004);
    c.sample_count.assign(6, 16.0);
    auto p = est::prepare_sweep(c);
    ASSERT_TRUE(p.sweep);
    ASSERT_EQ(p.sweep->size(), 5u);
    EXPECT_NEAR(p.sweep->output_v[2], five_points().output_v[2] + 0.005, 1e-15);
    // each point: 0.004/sqrt(16) = 0.001; the mean of two: 0.001/sqrt(2)
    EXPECT_NEAR(p.sweep->sigma_v[2], 0.001 / std::sqrt(2.0), 1e-15);
    EXPECT_NEAR(p.sweep->sigma_v[0], 0.001, 1e-15);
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
    EXPECT_FALSE(e.ok);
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
