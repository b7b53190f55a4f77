// Data a tester would throw at the analysis: noiseless sweeps written to the
// last digit, one absurd angle or output among good points. The analysis
// answers every one with a result or an error naming the point, in time and
// memory that follow the number of points, never a value.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "synth.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/suite.hpp"

using namespace tiltbench;
using namespace tiltbench::synth;

namespace {

// The sweep: V = 2.5 + 0.1 sin θ, θ = −110…90, no noise at all.
est::Channel clean_channel() {
    est::SensorModel m = paper_sensor(0.0);
    m.offset_v = 2.5;
    return synth_channel(m);
}

bool valid_utf8(const std::string& s) {
    for (std::size_t i = 0; i < s.size();) {
        const auto c = static_cast<unsigned char>(s[i]);
        const std::size_t len = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
        if (len == 0 || i + len > s.size()) return false;
        for (std::size_t k = 1; k < len; ++k)
            if ((static_cast<unsigned char>(s[i + k]) >> 6) != 0x2) return false;
        i += len;
    }
    return true;
}

}  // namespace

// Regression: the rounding-level branch pushed a note buffer it never wrote.
TEST(HostileInput, NoiselessSweepGivesHarmonicFitExactlyItsRoundingNote) {
    const auto s = prepared(clean_channel());
    for (int h : {2, 3}) {
        const auto e = est::harmonic_fit(s, {h, 0.01});
        ASSERT_TRUE(e.ok()) << e.error;
        ASSERT_EQ(e.notes.size(), 1u) << "harmonic " << h;
        EXPECT_EQ(e.notes[0], "residuals at rounding level: no test of the harmonics");
    }
}

TEST(HostileInput, EveryNoteOfANoiselessAnalysisIsReadableText) {
    const auto a = est::analyze_channel(prepared(clean_channel()));
    ASSERT_FALSE(a.input_error);
    for (const auto& e : a.estimates) {
        for (const auto& n : e.notes) {
            EXPECT_FALSE(n.empty()) << e.estimator;
            EXPECT_TRUE(valid_utf8(n)) << e.estimator;
        }
        EXPECT_TRUE(valid_utf8(e.error)) << e.estimator;
    }
}

TEST(HostileInput, AnAngleBeyondOneTurnIsAnErrorNamingThePoint) {
    for (double bad : {361.0, -1e9, 1e9, 1e20, 1e308}) {
        auto c = clean_channel();
        c.angle_deg.push_back(bad);
        c.output_v.push_back(2.0);
        const auto p = est::prepare_sweep(c);
        ASSERT_FALSE(p.sweep) << bad;
        ASSERT_TRUE(p.error.point);
        EXPECT_EQ(*p.error.point, c.angle_deg.size() - 1);
        EXPECT_NE(p.error.message.find("outside -360..+360 deg"), std::string::npos) << p.error.message;
    }
    auto c = clean_channel();
    c.angle_deg.back() = 360.0;  // one whole turn is still a reading
    EXPECT_TRUE(est::prepare_sweep(c).sweep);
}

TEST(HostileInput, AnAbsurdOutputIsAnErrorNamingThePoint) {
    for (double bad : {1e200, -1e7}) {
        auto c = clean_channel();
        c.output_v[111] = bad;
        const auto p = est::prepare_sweep(c);
        ASSERT_FALSE(p.sweep) << bad;
        ASSERT_TRUE(p.error.point);
        EXPECT_EQ(*p.error.point, 111u);
        EXPECT_NE(p.error.message.find("output"), std::string::npos) << p.error.message;
    }
}

// A Sweep built by hand (not through prepare_sweep) with an absurd angle: the
// derivative methods still look at a bounded number of features, so they
// return at once instead of allocating a plan per 360 deg of a 1e308 range.
TEST(HostileInput, DerivativeMethodsStayBoundedOnAnUnpreparedSweep) {
    auto s = prepared(clean_channel());
    s.angle_deg.back() = 1e308;
    const auto d = est::differential(s, {}, {0, 1});
    const auto r = est::reciprocal_differential(s, {}, {0, 1});
    EXPECT_LE(d.positions.size(), 12u);
    EXPECT_LE(r.positions.size(), 12u);
}
