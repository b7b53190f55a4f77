// Behaviour of each estimator beyond the noiseless recovery: harmonics,
// sensitivity sources, ambiguity, coverage of the sweep, the bootstrap.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>

#include "synth.hpp"
#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/sine_fit.hpp"
#include "tiltbench/estimators/suite.hpp"

using namespace tiltbench;
using namespace tiltbench::synth;

namespace {
const est::BootstrapOptions kNoBootstrap{0, 1};

bool has_note(const est::Estimate& e, const std::string& text) {
    for (const auto& n : e.notes)
        if (n.find(text) != std::string::npos) return true;
    return false;
}
}  // namespace

TEST(HarmonicFit, OnePercentSecondHarmonicBiasesSineFitByAboutOneDegree) {
    // A 2nd harmonic of 1 % of B: K2 = 0.02 /g puts B·K2/2 = 1 mV on cos 2(θ+E).
    auto m = paper_sensor(0.42);
    m.k2_per_g = 0.02;
    const auto s = prepared(synth_channel(m));
    const auto sine = est::sine_fit(s);
    const auto harm = est::harmonic_fit(s);
    ASSERT_TRUE(sine.ok() && harm.ok());
    EXPECT_GT(std::fabs(sine.misalignment_deg - 0.42), 0.8);
    EXPECT_LT(std::fabs(sine.misalignment_deg - 0.42), 1.3);
    EXPECT_NEAR(harm.misalignment_deg, 0.42, 1e-6);
    EXPECT_NEAR(harm.harmonic->k2_per_g, 0.02, 1e-9);
    EXPECT_NEAR(harm.harmonic->second_harmonic_v, 0.001, 1e-9);
}

TEST(HarmonicFit, ThirdHarmonicGivesK3) {
    auto m = paper_sensor(-1.3, 90.0);
    m.k2_per_g = 0.01;
    m.k3_per_g2 = 0.03;
    const auto e = est::harmonic_fit(prepared(synth_channel(m)), {3, 0.01});
    ASSERT_TRUE(e.ok()) << e.error;
    EXPECT_NEAR(e.misalignment_deg, -1.3, 1e-6);
    EXPECT_NEAR(e.harmonic->k2_per_g, 0.01 / (1 + 0.75 * 0.03), 1e-9);  // per fundamental amplitude
    EXPECT_NEAR(*e.harmonic->k3_per_g2, 0.03 / (1 + 0.75 * 0.03), 1e-9);
}

TEST(HarmonicFit, SignificanceTellsWhichFitToTrust) {
    auto with = paper_sensor(0.42);
    with.k2_per_g = 0.05;
    const auto yes = est::harmonic_fit(prepared(synth_channel(with, -110, 90, 1, 0.002, 3)));
    ASSERT_TRUE(yes.ok());
    EXPECT_TRUE(yes.harmonic->second_harmonic_significant);
    EXPECT_LT(yes.harmonic->second_harmonic_p, 1e-6);
    EXPECT_TRUE(has_note(yes, "the sensor is nonlinear"));

    const auto no = est::harmonic_fit(prepared(synth_channel(paper_sensor(0.42), -110, 90, 1, 0.002, 3)));
    ASSERT_TRUE(no.ok());
    EXPECT_FALSE(no.harmonic->second_harmonic_significant);
    EXPECT_GT(no.harmonic->uncertainty_inflation, 2.0);
    EXPECT_TRUE(has_note(no, "nonlinearity term's to say"));
}

TEST(HarmonicFit, RejectsBadOptionsAndShortArcs) {
    const auto s = prepared(synth_channel(paper_sensor()));
    EXPECT_EQ(est::harmonic_fit(s, {4, 0.01}).failure, est::Failure::invalid_input);
    EXPECT_EQ(est::harmonic_fit(s, {2, 0.0}).failure, est::Failure::invalid_input);
    const auto short_arc = est::harmonic_fit(prepared(synth_channel(paper_sensor(), -100, -40, 1)));
    EXPECT_EQ(short_arc.failure, est::Failure::not_applicable);
    EXPECT_NE(short_arc.error.find("needs 90 deg"), std::string::npos) << short_arc.error;
}

TEST(AnalyticalFit, SensitivityFromTheFlipPoints) {
    const auto s = prepared(synth_channel(paper_sensor(0.0)));
    const auto flip = est::flip_sensitivity(s);
    ASSERT_TRUE(flip.ok) << flip.error;
    EXPECT_NEAR(flip.sensitivity_v_per_g, 0.1, 1e-12);
    EXPECT_EQ(flip.plus_1g_angle_deg, 90.0);
    EXPECT_EQ(flip.minus_1g_angle_deg, -90.0);
    const auto e = est::analytical_fit(s);
    ASSERT_TRUE(e.ok());
    EXPECT_NEAR(e.misalignment_deg, 0.0, 1e-6);
    EXPECT_EQ(e.value("sensitivity_source")->value, 1.0);
}

TEST(AnalyticalFit, FlipPointsFollowTheNominalPhase) {
    // φ0 = 180: +1 g at θ = -90, -1 g at θ = +90.
    const auto s = prepared(synth_channel(paper_sensor(0.0, 180.0)));
    const auto flip = est::flip_sensitivity(s);
    ASSERT_TRUE(flip.ok) << flip.error;
    EXPECT_EQ(flip.plus_1g_angle_deg, -90.0);
    EXPECT_NEAR(flip.sensitivity_v_per_g, 0.1, 1e-12);
}

TEST(AnalyticalFit, NoFlipPointsSaysToGiveTheSensitivity) {
    const auto e = est::analytical_fit(prepared(synth_channel(paper_sensor(), -60, 60, 1)));
    EXPECT_FALSE(e.ok());
    EXPECT_EQ(e.failure, est::Failure::not_applicable);
    EXPECT_NE(e.error.find("--sensitivity"), std::string::npos) << e.error;
    EXPECT_TRUE(std::isnan(e.misalignment_deg));
}

TEST(AnalyticalFit, WrongPhaseGivesNegativeFlipSensitivity) {
    auto c = synth_channel(paper_sensor(0.0, 180.0));
    c.nominal_phase_deg = 0.0;  // the user forgot the channel is inverted
    const auto e = est::analytical_fit(prepared(c));
    EXPECT_FALSE(e.ok());
    EXPECT_NE(e.error.find("nominal phase"), std::string::npos) << e.error;
}

TEST(AnalyticalFit, WrongGivenSensitivityIsFlagged) {
    const auto s = prepared(synth_channel(paper_sensor(0.42), -110, 90, 1, 0.002, 9));
    const auto e = est::analytical_fit(s, {0.09});
    ASSERT_TRUE(e.ok());
    EXPECT_TRUE(has_note(e, "differs from the data's own amplitude"));
    const auto fine = est::analytical_fit(s, {0.1});
    EXPECT_FALSE(has_note(fine, "differs"));
    EXPECT_EQ(est::analytical_fit(s, {-0.1}).failure, est::Failure::invalid_input);
}

TEST(Differential, SeveralSignChangesAreReportedNotPicked) {
    // A 4 deg (5-point) window on 2 mV noise: dV/dθ flips sign many times near -90.
    const auto s = prepared(synth_channel(paper_sensor(0.42), -110, 90, 1, 0.002, 11));
    est::DerivativeOptions o;
    o.window_deg = 4;
    const auto e = est::differential(s, o, kNoBootstrap);
    ASSERT_FALSE(e.positions.empty());
    const auto& p = e.positions.front();
    EXPECT_EQ(p.near_deg, -90.0);
    EXPECT_FALSE(p.ok);
    EXPECT_NE(p.error.find("sign changes of dV/dθ near -90 deg"), std::string::npos) << p.error;
    EXPECT_NE(p.error.find("widen the window"), std::string::npos);
    EXPECT_TRUE(std::isnan(p.misalignment_deg));
}

TEST(Differential, ExtremumOutsideTheSearchZone) {
    const auto s = prepared(synth_channel(paper_sensor(15.0), -130, 90, 1));
    const auto e = est::differential(s, {}, kNoBootstrap);
    ASSERT_FALSE(e.positions.empty());
    EXPECT_FALSE(e.positions.front().ok);
    EXPECT_NE(e.positions.front().error.find("does not change sign"), std::string::npos) << e.positions.front().error;
}

TEST(Differential, SweepThatMissesEveryFeature) {
    const auto e = est::differential(prepared(synth_channel(paper_sensor(), -60, -20, 1)), {}, kNoBootstrap);
    EXPECT_FALSE(e.ok());
    EXPECT_EQ(e.failure, est::Failure::not_applicable);
    EXPECT_NE(e.error.find("contains no extremum or slope peak"), std::string::npos) << e.error;
}

TEST(Differential, EdgeOfTheSweepIsNotCovered) {
    // -110..+90: the extremum near +90 has no room for the window.
    const auto e = est::differential(prepared(synth_channel(paper_sensor())), {}, kNoBootstrap);
    ASSERT_EQ(e.positions.size(), 3u);
    EXPECT_EQ(e.positions.back().near_deg, 90.0);
    EXPECT_FALSE(e.positions.back().ok);
    EXPECT_NE(e.positions.back().error.find("does not reach the extremum near +90 deg"), std::string::npos);
}

TEST(Differential, NonUniformSpacingIsHandled) {
    // A dense zone of 0.25 deg steps around -90 inside 2 deg steps.
    est::Channel c;
    const auto m = paper_sensor(0.42);
    for (double a = -110; a < -100; a += 2) c.angle_deg.push_back(a);
    for (double a = -100; a < -80; a += 0.25) c.angle_deg.push_back(a);
    for (double a = -80; a <= 90; a += 2) c.angle_deg.push_back(a);
    for (double a : c.angle_deg) c.output_v.push_back(est::model_output_v(m, a));
    // A 5 deg window: 21 points in the dense zone, 3 or 4 in the coarse one
    // (too few there: the slope peak near 0 is not measured).
    est::DerivativeOptions o;
    o.window_deg = 5;
    const auto e = est::differential(prepared(c), o, kNoBootstrap);
    ASSERT_TRUE(e.ok()) << e.error;
    ASSERT_TRUE(e.positions.front().ok);
    for (const auto& p : e.positions)
        if (p.ok) {
            EXPECT_NEAR(p.misalignment_deg, 0.42, 1e-6) << p.feature << " near " << p.near_deg;
        }
    // The default 20 deg window spans dense and coarse samples alike; its
    // unequal weights cost a bias far below the noise (2e-4 deg here).
    const auto wide = est::differential(prepared(c), {}, kNoBootstrap);
    ASSERT_TRUE(wide.ok()) << wide.error;
    EXPECT_NEAR(wide.misalignment_deg, 0.42, 1e-3);
}

TEST(Differential, FullTumbleMeasuresBothExtremaAndTheSlopePeak) {
    const auto e = est::differential(prepared(synth_channel(paper_sensor(-2.2), -180, 179, 1)), {}, kNoBootstrap);
    ASSERT_TRUE(e.ok()) << e.error;
    int extrema = 0, peaks = 0;
    for (const auto& p : e.positions) {
        if (!p.ok) continue;
        (p.feature == "extremum" ? extrema : peaks) += 1;
        EXPECT_NEAR(p.misalignment_deg, -2.2, 1e-6) << p.feature << " near " << p.near_deg;
    }
    EXPECT_EQ(extrema, 2);  // -90 and +90
    EXPECT_EQ(peaks, 1);    // 0; ±180 sit at the ends of the tumble
}

TEST(Differential, RejectsBadOptions) {
    const auto s = prepared(synth_channel(paper_sensor()));
    for (auto [w, p] : {std::pair{0.0, 2}, std::pair{-5.0, 2}, std::pair{91.0, 2}, std::pair{20.0, 0}, std::pair{20.0, 5}}) {
        est::DerivativeOptions o;
        o.window_deg = w;
        o.polynomial_order = p;
        const auto e = est::differential(s, o, kNoBootstrap);
        EXPECT_EQ(e.failure, est::Failure::invalid_input) << w << "," << p;
        EXPECT_FALSE(e.error.empty());
    }
}

TEST(Bootstrap, SameSeedSameUncertaintyOtherSeedOther) {
    const auto s = prepared(synth_channel(paper_sensor(0.42), -110, 90, 1, 0.002, 21));
    const auto a = est::differential(s, {}, {100, 5});
    const auto b = est::differential(s, {}, {100, 5});
    const auto c = est::differential(s, {}, {100, 6});
    ASSERT_TRUE(a.ok() && b.ok() && c.ok());
    EXPECT_EQ(a.uncertainty_deg, b.uncertainty_deg);
    EXPECT_NE(a.uncertainty_deg, c.uncertainty_deg);
    EXPECT_GT(a.uncertainty_deg, 0.5);
    EXPECT_EQ(a.misalignment_deg, c.misalignment_deg);  // the estimate itself is not resampled
}

TEST(Bootstrap, HeadlineIsThePositionWithTheSmallestUncertainty) {
    const auto s = prepared(synth_channel(paper_sensor(0.42), -110, 90, 1, 0.002, 22));
    const auto e = est::differential(s, {}, {200, 1});
    ASSERT_TRUE(e.ok());
    for (const auto& p : e.positions)
        if (p.ok) {
            EXPECT_GE(p.uncertainty_deg, e.uncertainty_deg);
        }
    EXPECT_TRUE(has_note(e, "headline from the"));
}

TEST(ReciprocalDifferential, PeaksFlankTheAsymptote) {
    // Noiseless, E = 0.42: dV/dθ crosses zero at -90.42, between the
    // midpoints -90.5 and -89.5: the -ve peak left, the +ve right.
    const auto e = est::reciprocal_differential(prepared(synth_channel(paper_sensor(0.42))), {}, kNoBootstrap);
    ASSERT_TRUE(e.ok());
    const auto& p = e.positions.front();
    ASSERT_TRUE(p.ok);
    EXPECT_EQ(p.values[0].name, "positive_peak_deg");
    EXPECT_DOUBLE_EQ(p.values[0].value, -89.5);
    EXPECT_DOUBLE_EQ(p.values[1].value, -90.5);
    EXPECT_DOUBLE_EQ(p.found_deg, -90.0);
    EXPECT_DOUBLE_EQ(e.misalignment_deg, 0.0);
}

TEST(ReciprocalDifferential, ACoarseGridBoundsTheUncertaintyFromBelow) {
    // 5 deg steps, no noise: every replicate picks the same pair of
    // midpoints, so the bootstrap spread is 0; the grid says 5/sqrt(12).
    const auto e = est::reciprocal_differential(prepared(synth_channel(paper_sensor(0.42), -110, 90, 5)), {}, {200, 1});
    ASSERT_TRUE(e.ok()) << e.error;
    EXPECT_NEAR(e.uncertainty_deg, 5.0 / std::sqrt(12.0), 1e-9);
    EXPECT_TRUE(has_note(e, "grid of the points limits this estimate")) << e.notes.front();
    EXPECT_LE(std::fabs(e.misalignment_deg - 0.42), 2.5);  // within half a step of the truth
    // On the paper's 1 deg grid with its noise the bootstrap spread dominates: no note.
    const auto fine = est::reciprocal_differential(prepared(synth_channel(paper_sensor(0.42), -110, 90, 1, 0.002, 3)), {},
                                                   {200, 1});
    ASSERT_TRUE(fine.ok());
    EXPECT_FALSE(has_note(fine, "grid of the points"));
}

TEST(ReciprocalDifferential, SweepNotReachingTheExtremum) {
    const auto e = est::reciprocal_differential(prepared(synth_channel(paper_sensor(), -88, 60, 1)), {}, kNoBootstrap);
    EXPECT_FALSE(e.ok());
    EXPECT_NE(e.error.find("does not reach the extremum near -90 deg"), std::string::npos) << e.error;
    const auto none = est::reciprocal_differential(prepared(synth_channel(paper_sensor(), -60, 60, 1)), {}, kNoBootstrap);
    EXPECT_FALSE(none.ok());
    EXPECT_NE(none.error.find("does not reach an extremum"), std::string::npos) << none.error;
}

TEST(Suite, RunsEveryEstimatorAndReportsEfficiency) {
    const auto s = prepared(synth_channel(paper_sensor(0.42), -110, 90, 1, 0.002, 31));
    const auto a = est::analyze_channel(s);
    ASSERT_FALSE(a.input_error);
    ASSERT_EQ(a.estimates.size(), 5u);
    const char* names[] = {est::kSineFit, est::kHarmonicFit, est::kAnalyticalFit, est::kDifferential,
                           est::kReciprocalDifferential};
    for (int i = 0; i < 5; ++i) {
        EXPECT_EQ(a.estimates[i].estimator, names[i]);
        EXPECT_TRUE(a.estimates[i].ok()) << names[i] << ": " << a.estimates[i].error;
        ASSERT_TRUE(a.estimates[i].efficiency) << names[i];
        EXPECT_GT(*a.estimates[i].efficiency, 0.0);
    }
    EXPECT_NEAR(a.noise_v, 0.002, 0.0003);
    EXPECT_NEAR(a.crb.crb_deg, 0.218, 0.03);
    EXPECT_NEAR(*a.find(est::kSineFit)->efficiency, 1.0, 0.05);
    EXPECT_LT(*a.find(est::kDifferential)->efficiency, 0.1);
}

TEST(Suite, WeightedSweepUsesTheDeviations) {
    // Points near +90 ten times noisier, and said so: the weighted fit beats
    // the same data unweighted.
    auto c = synth_channel(paper_sensor(0.42));
    std::mt19937_64 rng(5);
    std::normal_distribution<double> z(0, 1);
    for (std::size_t i = 0; i < c.angle_deg.size(); ++i) {
        const double sd = c.angle_deg[i] > 0 ? 0.02 : 0.002;
        c.output_v[i] += sd * z(rng);
        c.output_std_v.push_back(sd);
    }
    const auto weighted = est::sine_fit(prepared(c));
    c.output_std_v.clear();
    const auto plain = est::sine_fit(prepared(c));
    ASSERT_TRUE(weighted.ok() && plain.ok());
    EXPECT_LT(weighted.uncertainty_deg, 0.6 * plain.uncertainty_deg);
    EXPECT_NEAR(*weighted.fit->chi2_per_dof, 1.0, 0.3);
    EXPECT_LT(std::fabs(weighted.misalignment_deg - 0.42), 4 * weighted.uncertainty_deg);
}

// Dense data (issue 29). The differential's window is a span in degrees, so on dense data it held more samples as the
// points got denser, and its weights grew as n². Past max_window_points a window's worth, the points are averaged in
// bins of equal counts first. Paired on the same 60 sweeps of 5001 points (3 a bin), the binned u is the raw one's
// within 3 % (measured +0.5 ± 0.6 % over 122) and the answers differ by under a fifth of u rms (measured 0.05 u).
TEST(DenseData, BinnedForTheWindowTheDifferentialGivesTheRawAnswerAndItsU) {
    double ratio = 0, moved2 = 0;
    int n = 0;
    for (int k = 0; k < 60; ++k) {
        const auto s = prepared(synth_channel(paper_sensor(0.42), kPaperFromDeg, kPaperToDeg, 0.04, 0.002, 900 + k));
        ASSERT_EQ(s.size(), 5001u);
        est::DerivativeOptions raw_o;
        raw_o.max_window_points = 100000;
        const auto binned = est::differential(s, {}, {200, 900ull + k});
        const auto raw = est::differential(s, raw_o, {200, 900ull + k});
        if (!binned.ok() || !raw.ok()) continue;
        ++n;
        ratio += binned.uncertainty_deg / raw.uncertainty_deg;
        moved2 += std::pow((binned.misalignment_deg - raw.misalignment_deg) / raw.uncertainty_deg, 2);
        EXPECT_EQ(binned.points_used, 5001u);
        bool noted = false;
        for (const auto& note : binned.notes) noted = noted || note.find("5001 points averaged 3 a bin") != std::string::npos;
        EXPECT_TRUE(noted) << k;
        for (const auto& note : raw.notes) EXPECT_EQ(note.find("dense data"), std::string::npos);
    }
    ASSERT_GE(n, 30);
    std::printf("%d sweeps: binned u / raw u %.4f, rms(binned - raw) / u %.3f\n", n, ratio / n, std::sqrt(moved2 / n));
    EXPECT_NEAR(ratio / n, 1.0, 0.03);
    EXPECT_LT(std::sqrt(moved2 / n), 0.2);
    // The figure's derivative series is binned alike: a point a bin, not a point a sample.
    const auto dense = prepared(synth_channel(paper_sensor(0.42), kPaperFromDeg, kPaperToDeg, 0.001, 0.002, 1));
    const auto series = est::derivative_series(dense, {});
    EXPECT_GT(series.angle_deg.size(), 1000u);
    EXPECT_LT(series.angle_deg.size(), 3000u);
    // Bins of equal counts: the mean of each, and the last what is left.
    const auto b = est::binned(prepared(synth_channel(paper_sensor(0.42), 0, 10, 1, 0.0, 1)), 4);
    ASSERT_EQ(b.size(), 3u);
    EXPECT_DOUBLE_EQ(b.angle_deg[0], 1.5);
    EXPECT_DOUBLE_EQ(b.angle_deg[1], 5.5);
    EXPECT_DOUBLE_EQ(b.angle_deg[2], 9.0);
    EXPECT_EQ(est::most_points_within(dense, 20.0), 20001u);
    est::DerivativeOptions bad;
    bad.max_window_points = 3;
    EXPECT_NE(est::check_options(bad).find("the most samples a window holds"), std::string::npos);
}

namespace {

// sine_fit written the long way: the N×3 design matrix D, W = diag(1/σᵢ²)
// (identity when unweighted), c from a QR of W^½D, C = σ̂²(DᵀWD)⁻¹ with
// σ̂² = rᵀWr/(N−3), α = atan2(Q, P), and the angle part Σ hᵢ² σθᵢ² with
// hᵢ = wᵢ (∂α/∂c)ᵀ (DᵀWD)⁻¹ dᵢ · (P cos θᵢ − Q sin θᵢ).
struct Reference {
    double e_deg, u_deg, offset_v, offset_u_v, b_v, b_u_v, rms_v, angle_u_deg;
};
Reference reference_sine_fit(const est::Sweep& s) {
    const auto n = static_cast<Eigen::Index>(s.size());
    Eigen::MatrixXd d(n, 3);
    Eigen::VectorXd v(n), w(n);
    for (Eigen::Index i = 0; i < n; ++i) {
        const double a = s.angle_deg[static_cast<std::size_t>(i)] * est::kRadPerDeg;
        d.row(i) << 1.0, std::sin(a), std::cos(a);
        v(i) = s.output_v[static_cast<std::size_t>(i)];
        w(i) = s.weighted() ? 1.0 / std::pow(s.sigma_v[static_cast<std::size_t>(i)], 2) : 1.0;
    }
    const Eigen::VectorXd sw = w.cwiseSqrt();
    const Eigen::VectorXd c = (sw.asDiagonal() * d).colPivHouseholderQr().solve(sw.asDiagonal() * v);
    const Eigen::VectorXd r = v - d * c;
    const double sigma2 = r.dot(w.asDiagonal() * r) / static_cast<double>(n - 3);
    const Eigen::Matrix3d inv = (d.transpose() * w.asDiagonal() * d).inverse();
    const Eigen::Matrix3d cov = sigma2 * inv;
    const double p = c(1), q = c(2), b2 = p * p + q * q, b = std::sqrt(b2);
    const Eigen::Vector3d g_alpha(0.0, -q / b2, p / b2), g_b(0.0, p / b, q / b);
    double angle = 0.0;
    for (Eigen::Index i = 0; i < n; ++i) {
        const double h = w(i) * g_alpha.dot(inv * d.row(i).transpose()) * (p * d(i, 2) - q * d(i, 1));
        angle += h * h * std::pow(s.sigma_angle_deg[static_cast<std::size_t>(i)], 2);
    }
    return {std::atan2(q, p) * est::kDegPerRad - s.nominal_phase_deg, std::sqrt(g_alpha.dot(cov * g_alpha)) * est::kDegPerRad,
            c(0), std::sqrt(cov(0, 0)), b, std::sqrt(g_b.dot(cov * g_b)), std::sqrt(r.squaredNorm() / static_cast<double>(n)),
            std::sqrt(angle)};
}

}  // namespace

// The fast sine_fit (two passes, its sums written out) against the long way,
// unweighted and weighted, with angle deviations, on 201 and on 2,001
// points (the latter past the stack buffer): equal to 1e-9 of each value.
TEST(SineFit, EqualsTheDirectLeastSquaresWeightedOrNot) {
    for (const double step : {1.0, 0.1}) {
        for (const bool weighted : {false, true}) {
            auto c = synth_channel(paper_sensor(0.42, 30.0), -110, 90, step, 0.002, 7);
            std::mt19937_64 rng(11);
            std::uniform_real_distribution<double> u(0.5, 2.0);
            for (std::size_t i = 0; i < c.angle_deg.size(); ++i) {
                if (weighted) c.output_std_v.push_back(0.002 * u(rng));
                c.angle_std_deg.push_back(0.01 * u(rng));
            }
            const auto s = prepared(c);
            ASSERT_EQ(s.weighted(), weighted);
            ASSERT_EQ(s.sigma_angle_deg.size(), s.size());
            const auto e = est::sine_fit(s);
            ASSERT_TRUE(e.ok()) << e.error;
            const auto ref = reference_sine_fit(s);
            const auto near = [](double got, double want) { return std::fabs(got - want) <= 1e-9 * std::fabs(want); };
            SCOPED_TRACE(testing::Message() << "step " << step << (weighted ? ", weighted" : ", unweighted"));
            EXPECT_TRUE(near(e.misalignment_deg, ref.e_deg)) << e.misalignment_deg << " vs " << ref.e_deg;
            EXPECT_TRUE(near(e.uncertainty_deg, ref.u_deg)) << e.uncertainty_deg << " vs " << ref.u_deg;
            EXPECT_TRUE(near(*e.offset_v, ref.offset_v));
            EXPECT_TRUE(near(*e.fit->offset_uncertainty_v, ref.offset_u_v));
            EXPECT_TRUE(near(*e.sensitivity_v_per_g, ref.b_v));
            EXPECT_TRUE(near(*e.fit->sensitivity_uncertainty_v_per_g, ref.b_u_v));
            EXPECT_TRUE(near(*e.residual_rms_v, ref.rms_v));
            ASSERT_TRUE(e.fit->angle_uncertainty_deg);
            EXPECT_TRUE(near(*e.fit->angle_uncertainty_deg, ref.angle_u_deg)) << *e.fit->angle_uncertainty_deg << " vs " << ref.angle_u_deg;
            EXPECT_EQ(e.points_used, s.size());
        }
    }
}
