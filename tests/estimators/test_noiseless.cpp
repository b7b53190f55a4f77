// Noiseless data: every estimator recovers E to 1e-6 deg (the reciprocal
// method to half a step), for E from -5 to +5 deg and phi0 of 0/90/180 deg.
#include <gtest/gtest.h>

#include <cmath>
#include <tuple>

#include "synth.hpp"
#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/sine_fit.hpp"

using namespace tiltbench;
using namespace tiltbench::synth;

namespace {
constexpr double kExactDeg = 1e-6;
const est::BootstrapOptions kNoBootstrap{0, 1};

class Noiseless : public ::testing::TestWithParam<std::tuple<double, double>> {
protected:
    double e_deg() const { return std::get<0>(GetParam()); }
    double phase_deg() const { return std::get<1>(GetParam()); }
    est::Sweep sweep() const { return prepared(synth_channel(paper_sensor(e_deg(), phase_deg()))); }
};
}  // namespace

TEST_P(Noiseless, SineFit) {
    auto e = est::sine_fit(sweep());
    ASSERT_TRUE(e.ok()) << e.error;
    EXPECT_NEAR(e.misalignment_deg, e_deg(), kExactDeg);
    EXPECT_NEAR(*e.offset_v, 2.09, 1e-12);
    EXPECT_NEAR(*e.sensitivity_v_per_g, 0.1, 1e-12);
    EXPECT_LT(e.uncertainty_deg, kExactDeg);
}

TEST_P(Noiseless, HarmonicFitSecondAndThird) {
    for (int h : {2, 3}) {
        auto e = est::harmonic_fit(sweep(), {h, 0.01});
        ASSERT_TRUE(e.ok()) << e.error;
        EXPECT_NEAR(e.misalignment_deg, e_deg(), kExactDeg) << "harmonic " << h;
        EXPECT_NEAR(e.harmonic->k2_per_g, 0.0, 1e-9);
    }
}

TEST_P(Noiseless, AnalyticalFitWithKnownSensitivity) {
    auto e = est::analytical_fit(sweep(), {0.1});
    ASSERT_TRUE(e.ok()) << e.error;
    EXPECT_NEAR(e.misalignment_deg, e_deg(), kExactDeg);
    EXPECT_NEAR(*e.offset_v, 2.09, 1e-12);
}

TEST_P(Noiseless, Differential) {
    auto e = est::differential(sweep(), {}, kNoBootstrap);
    ASSERT_TRUE(e.ok()) << e.error;
    EXPECT_NEAR(e.misalignment_deg, e_deg(), kExactDeg);
    int ok_positions = 0;
    for (const auto& p : e.positions) {
        if (!p.ok) continue;
        ++ok_positions;
        EXPECT_NEAR(p.misalignment_deg, e_deg(), kExactDeg) << p.feature << " near " << p.near_deg;
    }
    // -110..+90 always holds one extremum and one slope peak with room to search.
    EXPECT_GE(ok_positions, 2);
}

TEST_P(Noiseless, ReciprocalDifferentialToHalfAStep) {
    auto e = est::reciprocal_differential(sweep(), {}, kNoBootstrap);
    ASSERT_TRUE(e.ok()) << e.error;
    EXPECT_LE(std::fabs(e.misalignment_deg - e_deg()), kPaperStepDeg / 2 + 1e-12);
}

INSTANTIATE_TEST_SUITE_P(EAndPhase, Noiseless,
                         ::testing::Combine(::testing::Values(-5.0, -2.5, -0.42, 0.0, 0.42, 1.7, 5.0),
                                            ::testing::Values(0.0, 90.0, 180.0)));

TEST(NoiselessPaperMa6, DifferentialFindsTheZeroCrossingAtMinus90_42) {
    // The paper's MA6: zero crossing of dV/dθ at -90.42 deg, E = +0.42 deg.
    auto e = est::differential(prepared(synth_channel(paper_sensor(0.42))), {}, kNoBootstrap);
    ASSERT_TRUE(e.ok());
    ASSERT_FALSE(e.positions.empty());
    EXPECT_EQ(e.positions.front().near_deg, -90.0);
    EXPECT_NEAR(e.positions.front().found_deg, -90.42, kExactDeg);
}
