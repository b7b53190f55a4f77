// Monte Carlo under the paper's conditions (-110..+90 deg, 1 deg steps,
// B = 0.1 V/g, σ = 2 mV), fixed seeds. The fits must be efficient and
// honest; the paper's derivative methods are measured and pinned loosely.
#include <gtest/gtest.h>

#include <random>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "synth.hpp"
#include "tiltbench/estimators/suite.hpp"
#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/crb.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/sine_fit.hpp"

using namespace tiltbench;
using namespace tiltbench::synth;

namespace {

constexpr double kTrueE = 0.42;
constexpr std::uint64_t kSeedBase = 20150630;

struct Stats {
    int runs = 0, ok = 0, covered = 0;
    double sum_err = 0, sum_sq = 0;
    std::vector<double> reported;
    void add(const est::Estimate& e) {
        ++runs;
        if (!e.ok()) return;
        ++ok;
        const double err = e.misalignment_deg - kTrueE;
        sum_err += err;
        sum_sq += err * err;
        if (std::fabs(err) <= e.uncertainty_deg) ++covered;
        reported.push_back(e.uncertainty_deg);
    }
    double bias() const { return sum_err / ok; }
    double rmse() const { return std::sqrt(sum_sq / ok); }
    double coverage() const { return static_cast<double>(covered) / ok; }
    double median_reported() {
        std::nth_element(reported.begin(), reported.begin() + reported.size() / 2, reported.end());
        return reported[reported.size() / 2];
    }
};

est::Sweep paper_sweep(int k) {
    return prepared(synth_channel(paper_sensor(kTrueE), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, kPaperNoiseV,
                                  kSeedBase + static_cast<std::uint64_t>(k)));
}

double paper_crb_deg(bool known_b) {
    const auto c = est::cramer_rao(paper_sweep(0), {0.1, kTrueE, kPaperNoiseV});
    return known_b ? c.crb_known_b_deg : c.crb_deg;
}

}  // namespace

TEST(MonteCarlo, SineFitIsUnbiasedEfficientAndHonest) {
    const int sweeps = 2000;  // binomial σ of the coverage: 1 %
    Stats st;
    for (int k = 0; k < sweeps; ++k) st.add(est::sine_fit(paper_sweep(k)));
    const double crb = paper_crb_deg(false);
    std::printf("sine_fit: bias %+.4f deg, RMSE %.4f deg, CRB %.4f deg, coverage %.3f\n", st.bias(), st.rmse(), crb,
                st.coverage());
    ASSERT_EQ(st.ok, sweeps);
    EXPECT_LT(std::fabs(st.bias()), 0.1 * crb);
    EXPECT_NEAR(st.rmse() / crb, 1.0, 0.10);
    EXPECT_NEAR(st.coverage(), 0.68, 0.05);
}

TEST(MonteCarlo, AnalyticalFitWithKnownSensitivityReachesItsBound) {
    const int sweeps = 1000;
    Stats st;
    for (int k = 0; k < sweeps; ++k) st.add(est::analytical_fit(paper_sweep(k), {0.1}));
    const double crb = paper_crb_deg(true);
    std::printf("analytical_fit (B known): bias %+.4f, RMSE %.4f, CRB(B known) %.4f, coverage %.3f\n", st.bias(),
                st.rmse(), crb, st.coverage());
    ASSERT_EQ(st.ok, sweeps);
    EXPECT_LT(std::fabs(st.bias()), 0.1 * crb);
    EXPECT_NEAR(st.rmse() / crb, 1.0, 0.10);
    EXPECT_NEAR(st.coverage(), 0.68, 0.05);
}

TEST(MonteCarlo, AnalyticalFitWithFlipPointSensitivityCarriesItsUncertainty) {
    // B from two single noisy points: E is much worse, and the reported
    // uncertainty, which propagates u(B), must say so.
    const int sweeps = 1000;
    Stats st;
    for (int k = 0; k < sweeps; ++k) st.add(est::analytical_fit(paper_sweep(k)));
    std::printf("analytical_fit (flip B): bias %+.4f, RMSE %.4f, median u %.4f, coverage %.3f\n", st.bias(),
                st.rmse(), st.median_reported(), st.coverage());
    ASSERT_EQ(st.ok, sweeps);
    EXPECT_GT(st.rmse(), 1.5 * paper_crb_deg(false));
    EXPECT_NEAR(st.coverage(), 0.68, 0.05);
}

TEST(MonteCarlo, HarmonicFitIsHonestAndCostsUncertaintyOnAPartialArc) {
    const int sweeps = 1000;
    Stats st;
    int false_alarms = 0;
    for (int k = 0; k < sweeps; ++k) {
        const auto e = est::harmonic_fit(paper_sweep(k));
        st.add(e);
        if (e.ok() && e.harmonic->second_harmonic_significant) ++false_alarms;
    }
    const double inflation = st.rmse() / paper_crb_deg(false);
    std::printf("harmonic_fit: RMSE %.4f deg (%.1fx the sine CRB), coverage %.3f, false alarms %d/%d\n", st.rmse(),
                inflation, st.coverage(), false_alarms, sweeps);
    EXPECT_LT(std::fabs(st.bias()), 0.1 * st.rmse());
    EXPECT_NEAR(st.coverage(), 0.68, 0.05);
    EXPECT_GT(inflation, 2.0);  // "inflates the uncertainty several-fold"
    // The F-test at p < 0.01 raises about 1 % false alarms (binomial σ 0.3 %).
    EXPECT_LT(false_alarms, sweeps * 0.025);
}

TEST(MonteCarlo, PapersDerivativeMethodsMeasured) {
    // Point estimates only (no bootstrap), default options: window 20 deg, order 2,
    // search ±10 deg. Pinned loosely around the measured values (500 sweeps,
    // seeds 20150630+k): differential RMSE 2.1 deg with ~12 % of sweeps
    // ambiguous; reciprocal RMSE 4.1 deg — 10 to 20 times the CRB.
    const int sweeps = 500;
    Stats diff, recip;
    for (int k = 0; k < sweeps; ++k) {
        const auto s = paper_sweep(k);
        diff.add(est::differential(s, {}, {0, 1}));
        recip.add(est::reciprocal_differential(s, {}, {0, 1}));
    }
    std::printf("differential: %d/%d located, RMSE %.3f deg; reciprocal_differential: %d/%d, RMSE %.3f deg\n",
                diff.ok, sweeps, diff.rmse(), recip.ok, sweeps, recip.rmse());
    EXPECT_GT(diff.ok, sweeps * 0.75);
    EXPECT_GT(diff.rmse(), 1.2);
    EXPECT_LT(diff.rmse(), 3.2);
    EXPECT_EQ(recip.ok, sweeps);
    EXPECT_GT(recip.rmse(), 2.5);
    EXPECT_LT(recip.rmse(), 5.8);  // a uniform guess over ±10 deg would score 5.8
}

TEST(MonteCarlo, BootstrapUncertaintyOfTheDerivativeMethodsIsRealistic) {
    // The reported bootstrap uncertainty should match the real scatter
    // within a factor of 1.5 (median over sweeps).
    const int sweeps = 100;
    Stats diff, recip;
    for (int k = 0; k < sweeps; ++k) {
        const auto s = paper_sweep(k);
        const est::BootstrapOptions boot{200, 7u + static_cast<std::uint64_t>(k)};
        diff.add(est::differential(s, {}, boot));
        recip.add(est::reciprocal_differential(s, {}, boot));
    }
    const double d_ratio = diff.median_reported() / diff.rmse();
    const double r_ratio = recip.median_reported() / recip.rmse();
    std::printf("bootstrap u / RMSE: differential %.2f (coverage %.2f), reciprocal %.2f (coverage %.2f)\n", d_ratio,
                diff.coverage(), r_ratio, recip.coverage());
    EXPECT_GT(d_ratio, 1 / 1.5);
    EXPECT_LT(d_ratio, 1.5);
    EXPECT_GT(r_ratio, 1 / 1.5);
    EXPECT_LT(r_ratio, 1.5);
}

// Method quality, honestly: over 200 paper sweeps the reciprocal method's
// error scatters as widely as an answer drawn with no information at all
// (the midpoint of two peaks anywhere in its ±10 deg zone: h/√6 = 4.08 deg),
// and its estimate is flagged uninformative in at least 95 % of them; the
// sine fit (u 0.2 deg) and the differential (RMSE ~2 deg, well inside its
// h/√3 = 5.8 deg) in at most 5 %.
TEST(MonteCarlo, UninformativeEstimatesAreFlagged) {
    const int sweeps = 200;
    Stats recip;
    int recip_flagged = 0, diff_flagged = 0, diff_ok = 0, sine_flagged = 0;
    double uninformed = 0;
    for (int k = 0; k < sweeps; ++k) {
        const auto s = paper_sweep(k);
        const est::BootstrapOptions boot{200, 11u + static_cast<std::uint64_t>(k)};
        const auto r = est::reciprocal_differential(s, {}, boot);
        ASSERT_TRUE(r.ok()) << r.error;
        recip.add(r);
        recip_flagged += !r.informative();
        uninformed = r.uninformed_u_deg;
        const auto d = est::differential(s, {}, boot);
        if (d.ok()) {
            ++diff_ok;
            diff_flagged += !d.informative();
        }
        sine_flagged += !est::sine_fit(s).informative();
    }
    std::printf("reciprocal_differential: RMSE %.2f deg against %.2f uninformed, flagged in %d of %d; differential flagged "
                "in %d of %d; sine_fit in %d\n",
                recip.rmse(), uninformed, recip_flagged, sweeps, diff_flagged, diff_ok, sine_flagged);
    EXPECT_NEAR(uninformed, 10.0 / std::sqrt(6.0), 1e-9);
    EXPECT_GT(recip.rmse(), est::Estimate::kInformativeFraction * uninformed);  // it should be flagged
    EXPECT_GE(recip_flagged, sweeps * 95 / 100);
    EXPECT_LE(diff_flagged, diff_ok * 5 / 100);
    EXPECT_EQ(sine_flagged, 0);
}

// Errors in variables: a hand-read inclinometer whose point angles scatter by
// 0.5 deg (stored with each point), a quiet output (0.2 mV): near 0 deg the
// angle error moves V by up to B·0.5° = 0.87 mV, near ±90 deg not at all.
// Over 200 sweeps, weighting every point by 1/(σ_V² + (B cos(θ+E) σθ)²) keeps
// E unbiased with an honest u (68 % ± 5 %) and scatters less than the fit
// that takes the angles as exact.
TEST(MonteCarlo, ErrorsInVariablesWeightTheFitsByTheAngleDeviation) {
    const int sweeps = 200;
    constexpr double kAngleSigmaDeg = 0.5, kNoiseV = 0.0002;
    Stats eiv, exact;
    int noted = 0;
    for (int k = 0; k < sweeps; ++k) {
        std::mt19937_64 rng(kSeedBase + 7000 + static_cast<std::uint64_t>(k));
        std::normal_distribution<double> z(0.0, 1.0);
        est::Channel c;
        const auto m = paper_sensor(kTrueE);
        for (double a = kPaperFromDeg; a <= kPaperToDeg; a += kPaperStepDeg) {
            c.angle_deg.push_back(a + kAngleSigmaDeg * z(rng));  // what the inclinometer said
            c.output_v.push_back(est::model_output_v(m, a) + kNoiseV * z(rng));
        }
        est::Channel with = c;
        with.angle_std_deg.assign(c.angle_deg.size(), kAngleSigmaDeg);
        const auto a = est::analyze_channel(prepared(with), {});
        const auto b = est::analyze_channel(prepared(c), {});
        eiv.add(*a.find(est::kSineFit));
        exact.add(*b.find(est::kSineFit));
        for (const auto& n : a.find(est::kSineFit)->notes) noted += n.find("errors in variables") != std::string::npos;
        for (const auto& n : a.notes) noted += n.find("errors in variables") != std::string::npos;
    }
    std::printf("errors in variables: sine_fit RMSE %.4f deg (coverage %.2f, bias %+.4f) against %.4f (coverage %.2f) with "
                "the angles taken as exact\n",
                eiv.rmse(), eiv.coverage(), eiv.bias(), exact.rmse(), exact.coverage());
    EXPECT_EQ(noted, sweeps);
    EXPECT_LT(std::fabs(eiv.bias()), 3 * eiv.rmse() / std::sqrt(static_cast<double>(sweeps)));
    EXPECT_NEAR(eiv.coverage(), 0.683, 0.05);
    EXPECT_LT(eiv.rmse(), 0.9 * exact.rmse());
}

// Two devices swept together read the same angles: the inclinometer's
// errors (0.2 deg per point) enter both fits alike. Over 600 sweeps the
// covariance of their E errors is what their fits' angle parts a₁·a₂ predict
// (within 25 %: 3 standard errors of a covariance at ρ ≈ 0.5 over 600), for
// sine_fit and harmonic_fit. a₁·a₂ is the covariance's upper bound (Cauchy–
// Schwarz; the pair offset takes it): it is reached when both fits weight the
// points alike, and these two devices (B 0.10 and 0.12 V/g) come within 15 %
// of it. The part is less than u, and without the angles' deviations the
// fits claim none.
TEST(MonteCarlo, DevicesSweptTogetherShareTheAnglePartTheirFitsReport) {
    const int sweeps = 600;
    constexpr double kAngleSigmaDeg = 0.2, kNoiseV = 0.0001;
    const auto m1 = paper_sensor(kTrueE);
    auto m2 = paper_sensor(-0.3);
    m2.offset_v = 2.3;
    m2.sensitivity_v_per_g = 0.12;
    for (const char* method : {est::kSineFit, est::kHarmonicFit}) {
        double cov = 0, predicted = 0, s1 = 0, s2 = 0;
        int below_u = 0, without = 0;
        for (int k = 0; k < sweeps; ++k) {
            std::mt19937_64 rng(kSeedBase + 9000 + static_cast<std::uint64_t>(k));
            std::normal_distribution<double> z(0.0, 1.0);
            est::Channel c1, c2;
            for (double a = kPaperFromDeg; a <= kPaperToDeg; a += kPaperStepDeg) {
                const double read = a + kAngleSigmaDeg * z(rng);  // one inclinometer for both
                c1.angle_deg.push_back(read);
                c2.angle_deg.push_back(read);
                c1.output_v.push_back(est::model_output_v(m1, a) + kNoiseV * z(rng));
                c2.output_v.push_back(est::model_output_v(m2, a) + kNoiseV * z(rng));
            }
            const auto bare_analysis = est::analyze_channel(prepared(c1), {});  // alive while `bare` points into it
            const auto* bare = bare_analysis.find(method);
            without += bare->ok() && bare->fit && !bare->fit->angle_uncertainty_deg;
            c1.angle_std_deg.assign(c1.angle_deg.size(), kAngleSigmaDeg);
            c2.angle_std_deg.assign(c2.angle_deg.size(), kAngleSigmaDeg);
            const auto a1 = est::analyze_channel(prepared(c1), {});
            const auto a2 = est::analyze_channel(prepared(c2), {});
            const auto* e1 = a1.find(method);
            const auto* e2 = a2.find(method);
            ASSERT_TRUE(e1->ok() && e2->ok() && e1->fit && e2->fit) << method;
            ASSERT_TRUE(e1->fit->angle_uncertainty_deg && e2->fit->angle_uncertainty_deg) << method;
            const double d1 = e1->misalignment_deg - kTrueE, d2 = e2->misalignment_deg + 0.3;
            cov += d1 * d2 / sweeps;
            s1 += d1 * d1 / sweeps;
            s2 += d2 * d2 / sweeps;
            predicted += *e1->fit->angle_uncertainty_deg * *e2->fit->angle_uncertainty_deg / sweeps;
            below_u += *e1->fit->angle_uncertainty_deg < e1->uncertainty_deg;
        }
        std::printf("%s, two devices on one inclinometer: cov(E1, E2) %.3g deg^2 (correlation %.2f), predicted a1*a2 %.3g\n",
                    method, cov, cov / std::sqrt(s1 * s2), predicted);
        EXPECT_NEAR(cov / predicted, 1.0, 0.25) << method;
        EXPECT_EQ(below_u, sweeps) << method;
        EXPECT_EQ(without, sweeps) << method;
    }
}

// A short sweep (13 points, 10 residual degrees of freedom): ±u covers less
// than 68 % (Student t), and the coverage factor the fit reports makes a 95 %
// interval that does cover 95 %. The factor itself against t tables.
TEST(MonteCarlo, FewPointsCarryTheirStudentTCoverageFactor) {
    auto factor = [](double from, double to, double step) {
        const auto e = est::sine_fit(prepared(synth_channel(paper_sensor(kTrueE), from, to, step, kPaperNoiseV, 3)));
        EXPECT_TRUE(e.ok());
        return std::pair{e.fit ? e.fit->coverage_factor_95 : NAN, e.notes};
    };
    // t(0.975; ν) for ν = 3, 10, 30 and 198 (tables: 3.18245, 2.22814, 2.04227, 1.97202)
    EXPECT_NEAR(factor(-110, 90, 40).first, 3.18245, 1e-5);     // 6 points
    const auto [k10, notes10] = factor(-110, 70, 15);            // 13 points
    EXPECT_NEAR(k10, 2.22814, 1e-5);
    ASSERT_FALSE(notes10.empty());
    EXPECT_NE(notes10.back().find("10 residual degrees of freedom: a 95 % interval is +/-2.23 u"), std::string::npos)
        << notes10.back();
    EXPECT_NEAR(factor(-110, 90, 200.0 / 32).first, 2.04227, 1e-5);  // 33 points
    const auto [k198, notes198] = factor(-110, 90, 200.0 / 200);     // 201 points: no note
    EXPECT_NEAR(k198, 1.97202, 1e-5);
    for (const auto& n : notes198) EXPECT_EQ(n.find("degrees of freedom"), std::string::npos) << n;

    int in1 = 0, in95 = 0;
    constexpr int kRuns = 4000;
    for (int k = 0; k < kRuns; ++k) {
        const auto e = est::sine_fit(prepared(synth_channel(paper_sensor(kTrueE), -110, 70, 15, kPaperNoiseV,
                                                            kSeedBase + 7000 + static_cast<std::uint64_t>(k))));
        ASSERT_TRUE(e.ok());
        const double z = std::fabs(e.misalignment_deg - kTrueE) / e.uncertainty_deg;
        in1 += z <= 1.0;
        in95 += z <= e.fit->coverage_factor_95;
    }
    std::printf("13-point sweeps: ±u covers %.1f %% (t(10): 65.9 %%), ±k95·u covers %.1f %%\n", 100.0 * in1 / kRuns,
                100.0 * in95 / kRuns);
    EXPECT_NEAR(static_cast<double>(in95) / kRuns, 0.95, 0.012);  // 3.5σ of a binomial at 4000
    EXPECT_LT(static_cast<double>(in1) / kRuns, 0.683);
}
