// Numbers that catch their own errors (issue 28): Monte Carlo against a known
// truth, each case under the conditions of the study that found it (the
// paper's arc −110…+90° at 1°, B = 0.1 V/g, E = 0.42°, σ = 1 mV unless named).
//
// Coverage tolerance: value ± u covers the truth with p = 0.683 for an honest
// u; over n replicates the count is binomial, sd √(p(1−p)/n) = 1.04 % at
// n = 2000, so the 68 ± 4 % is a 3.8 sd band (fixed seeds: the test is
// deterministic; a correct estimator lands outside it with odds ~10⁻⁴, a
// biased one — 48 % or 0 % before — never inside). At n = 500 (2.1 %, 1.9 sd)
// the first seeds of this file gave 72.6 % for an honest sine_fit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <optional>
#include <random>
#include <string>

#include "synth.hpp"
#include "tiltbench/estimators/sine_fit.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/crb.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/suite.hpp"

using namespace tiltbench;
using namespace tiltbench::synth;

namespace {

constexpr double kTrueE = 0.42;
constexpr double kNoiseV = 0.001;
constexpr std::uint64_t kSeedBase = 20261222;
constexpr int kReplicates = 2000;
constexpr double kCoverage = 0.683, kCoverageTolerance = 0.04;

est::SensorModel sensor_with_k2(double k2) {
    auto m = paper_sensor(kTrueE);
    m.k2_per_g = k2;
    return m;
}

// The suite with a short bootstrap: these cases judge the fits, and the
// derivative methods' u is not what they test.
est::SuiteOptions quick_suite(std::uint64_t seed) {
    est::SuiteOptions o;
    o.bootstrap = {40, seed};
    return o;
}

// The judged estimate's standard uncertainty as the budget combines it: its u
// and, when the method judges as it is, its nonlinearity term.
double judged_u(const est::Judging& j) {
    const auto& e = *j.estimate;
    return e.nonlinearity ? std::hypot(e.uncertainty_deg, e.nonlinearity->term_deg) : e.uncertainty_deg;
}

struct Coverage {
    int n = 0, covered = 0;
    double sum_err = 0, sum_err2 = 0, sum_z2 = 0;
    void add(double e, double u) {
        ++n;
        sum_err += e - kTrueE;
        sum_err2 += (e - kTrueE) * (e - kTrueE);
        sum_z2 += std::pow((e - kTrueE) / u, 2);
        covered += std::fabs(e - kTrueE) <= u;
    }
    double rms_z() const { return std::sqrt(sum_z2 / n); }
    double fraction() const { return static_cast<double>(covered) / n; }
    double bias() const { return sum_err / n; }
    // The standard deviation of bias(): the errors' sd over √n.
    double bias_sd() const { return std::sqrt((sum_err2 / n - bias() * bias()) / (n - 1)); }
};

}  // namespace

// On the paper's arc sine_fit is biased about −52° per unit K2. Every linear
// fit now carries the bias the sweep's design gives the harmonic fit's K2;
// where that exceeds its u the part's method gives way to harmonic_fit.
// What judges a part of sine_fit or of analytical_fit covers 68 ± 4 % at K2 = 0, 0.002 and 0.01 /g (before:
// sine_fit 68, 48, 0 %; analytical_fit at 0.01: 11 % in the study), over 2000 sweeps each.
TEST(Nonlinearity, TheJudgedEstimateCoversOnThePapersArcWhateverK2) {
    const char* parts[] = {est::kSineFit, est::kAnalyticalFit};
    for (double k2 : {0.0, 0.002, 0.01}) {
        Coverage judged[2], alone[2];
        int fell_back[2] = {0, 0};
        for (int k = 0; k < kReplicates; ++k) {
            const auto seed = kSeedBase + static_cast<std::uint64_t>(k);
            const auto s = prepared(synth_channel(sensor_with_k2(k2), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, kNoiseV, seed));
            const auto a = est::analyze_channel(s, quick_suite(seed));
            for (int m = 0; m < 2; ++m) {
                const auto j = est::judging_estimate(a, parts[m]);
                ASSERT_NE(j.estimate, nullptr) << j.note;
                judged[m].add(j.estimate->misalignment_deg, judged_u(j));
                const auto* own = a.find(parts[m]);
                ASSERT_TRUE(own->ok()) << own->error;
                alone[m].add(own->misalignment_deg, own->uncertainty_deg);
                fell_back[m] += j.estimate->estimator == est::kHarmonicFit;
                if (j.estimate->estimator == est::kHarmonicFit) {
                    EXPECT_NE(j.note.find("judged by harmonic_fit"), std::string::npos);
                }
            }
        }
        for (int m = 0; m < 2; ++m) {
            std::printf("K2 = %.3f, a part of %s: judged coverage %.1f %% (bias %+.3f), fell back %d of %d; alone %.1f %% "
                        "(bias %+.3f)\n",
                        k2, parts[m], 100 * judged[m].fraction(), judged[m].bias(), fell_back[m], kReplicates,
                        100 * alone[m].fraction(), alone[m].bias());
            EXPECT_NEAR(judged[m].fraction(), kCoverage, kCoverageTolerance) << "K2 = " << k2 << ", " << parts[m];
            if (k2 >= 0.01 || (k2 >= 0.002 && m == 0)) {
                EXPECT_LT(alone[m].fraction(), kCoverage - kCoverageTolerance)
                    << parts[m] << ": the case must be one that fails without the rule";
            }
        }
    }
}

// The term is the sweep's design, not a guess. On a noiseless sensor with
// K2 = 0.004 harmonic_fit is exact and, by Frisch–Waugh, sine_fit on the data
// is sine_fit on the harmonic fit's curve: b̂ is exactly sine_fit − truth.
// With noise, over 2000 sweeps at K2 = 0 the b̂ scatter as their u(b̂) says.
TEST(Nonlinearity, SineFitsTermIsTheBiasOfTheFittedK2AndItsUIsHonest) {
    const auto exact = est::analyze_channel(prepared(synth_channel(sensor_with_k2(0.004))), quick_suite(7));
    const auto* sf = exact.find(est::kSineFit);
    const auto* hf = exact.find(est::kHarmonicFit);
    ASSERT_TRUE(sf->nonlinearity);
    EXPECT_FALSE(hf->nonlinearity);
    EXPECT_NEAR(hf->misalignment_deg, kTrueE, 1e-9);
    EXPECT_NEAR(sf->nonlinearity->bias_deg, sf->misalignment_deg - kTrueE, 1e-9);
    EXPECT_NEAR(sf->nonlinearity->k2_per_g, 0.004, 1e-9);
    // On this arc about −52° per unit K2.
    EXPECT_NEAR(sf->nonlinearity->sensitivity_deg_per_k2, -52.0, 2.0);

    double sum_sq = 0, sum_u2 = 0;
    for (int k = 0; k < kReplicates; ++k) {
        const auto seed = kSeedBase + 3000 + static_cast<std::uint64_t>(k);
        const auto a = est::analyze_channel(
            prepared(synth_channel(sensor_with_k2(0.0), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, kNoiseV, seed)), quick_suite(seed));
        const auto& n = *a.find(est::kSineFit)->nonlinearity;
        EXPECT_NEAR(n.term_deg, std::hypot(n.bias_deg, n.bias_u_deg), 1e-12);
        sum_sq += n.bias_deg * n.bias_deg;
        sum_u2 += n.bias_u_deg * n.bias_u_deg;
    }
    // The rms of b̂ over its rms u: a χ² on 2000 dof, sd of the ratio √(1/4000) = 1.6 %; ±5 % is 3 sd.
    const double ratio = std::sqrt(sum_sq / sum_u2);
    std::printf("K2 = 0: rms b = %.4f deg, rms u(b) = %.4f deg, ratio %.3f\n", std::sqrt(sum_sq / kReplicates),
                std::sqrt(sum_u2 / kReplicates), ratio);
    EXPECT_NEAR(ratio, 1.0, 0.05);
}

// sine_fit's and analytical_fit's terms come from their normal equations in
// closed form (nonlinearity.cpp, Curves): they must be what the estimators
// themselves say when run on the harmonic fit's curves f(θ) + κ B sin²(θ + α)
// at the sweep's own angles (κ = 0, K̂2, and the 10⁻³ /g step). On noisy
// sweeps with and without K2, unweighted and weighted, with the sensitivity
// from the flip points and given.
TEST(Nonlinearity, TheFitsTermsAreTheirEstimatorsRunOnTheHarmonicFitsCurves) {
    struct Case {
        double k2;
        bool weighted;
        std::optional<double> given_sensitivity_v_per_g;
    };
    const Case cases[] = {{0.0, false, {}}, {0.004, false, {}}, {0.01, true, {}}, {0.004, false, 0.1}};
    int seed = 0;
    for (const auto& c : cases) {
        auto sweep = prepared(synth_channel(sensor_with_k2(c.k2), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, kNoiseV,
                                            kSeedBase + 5000 + static_cast<std::uint64_t>(++seed)));
        if (c.weighted)
            for (std::size_t i = 0; i < sweep.size(); ++i) sweep.sigma_v.push_back(kNoiseV * (1.0 + 0.5 * (i % 3)));
        auto o = quick_suite(7);
        o.analytical.sensitivity_v_per_g = c.given_sensitivity_v_per_g;
        const auto a = est::analyze_channel(sweep, o);
        const auto* hf = a.find(est::kHarmonicFit);
        ASSERT_TRUE(hf && hf->ok() && hf->harmonic);
        const double b = *hf->sensitivity_v_per_g, alpha = (hf->misalignment_deg + sweep.nominal_phase_deg) * est::kRadPerDeg;
        const double k2 = hf->harmonic->k2_per_g;
        const auto curve = [&](double kappa) {
            est::Sweep w = sweep;
            for (std::size_t i = 0; i < w.size(); ++i) {
                const double x = sweep.angle_deg[i] * est::kRadPerDeg + alpha;
                w.output_v[i] = *hf->offset_v + b * std::sin(x) + kappa * b * std::sin(x) * std::sin(x);
            }
            return w;
        };
        const est::Sweep c0 = curve(0.0), ck2 = curve(k2), cstep = curve(1e-3);
        for (const char* name : {est::kSineFit, est::kAnalyticalFit}) {
            const auto run = [&](const est::Sweep& w) {
                const auto e = name == std::string(est::kSineFit) ? est::sine_fit(w) : est::analytical_fit(w, o.analytical);
                EXPECT_TRUE(e.ok()) << name << ": " << e.error;
                return e.misalignment_deg;
            };
            const auto* e = a.find(name);
            ASSERT_TRUE(e && e->ok() && e->nonlinearity) << name << " at K2 = " << c.k2;
            const double e0 = run(c0);
            EXPECT_NEAR(e->nonlinearity->k2_per_g, k2, 1e-12);
            EXPECT_NEAR(e->nonlinearity->bias_deg, run(ck2) - e0, 1e-9) << name << " at K2 = " << c.k2;
            const double sensitivity = (run(cstep) - e0) / 1e-3;
            EXPECT_NEAR(e->nonlinearity->sensitivity_deg_per_k2, sensitivity, 1e-5 * std::fabs(sensitivity) + 1e-6)
                << name << " at K2 = " << c.k2;
            EXPECT_GT(std::fabs(sensitivity), 1.0) << name << ": on this arc a linear fit moves with K2";
        }
    }
}

// A full circle and an arc symmetric about −90° leave a linear fit unbiased by
// K2 (the harmonic is even about the flip point, ∂V/∂E odd): the term is
// negligible and sine_fit judges, at K2 = 0.01 too, and covers.
TEST(Nonlinearity, AFullCircleOrASymmetricArcLetsSineFitJudge) {
    struct Arc {
        const char* name;
        double from_deg, to_deg, step_deg;
    };
    for (const Arc arc : {Arc{"full_circle", -180, 178, 2}, Arc{"symmetric", -180, 0, 1}}) {
        Coverage judged;
        int sine_judged = 0;
        for (int k = 0; k < 300; ++k) {
            const auto seed = kSeedBase + 7000 + static_cast<std::uint64_t>(k);
            const auto s = prepared(synth_channel(sensor_with_k2(0.01), arc.from_deg, arc.to_deg, arc.step_deg, kNoiseV, seed));
            const auto a = est::analyze_channel(s, quick_suite(seed));
            const auto j = est::judging_estimate(a, est::kSineFit);
            ASSERT_NE(j.estimate, nullptr);
            sine_judged += j.estimate->estimator == est::kSineFit;
            judged.add(j.estimate->misalignment_deg, judged_u(j));
            const auto* sf = a.find(est::kSineFit);
            ASSERT_TRUE(sf->nonlinearity);
            EXPECT_LT(sf->nonlinearity->term_deg, 0.5 * sf->uncertainty_deg) << arc.name;
        }
        std::printf("%s at K2 = 0.01: sine_fit judged %d of 300, coverage %.1f %% (bias %+.4f)\n", arc.name, sine_judged,
                    100 * judged.fraction(), judged.bias());
        EXPECT_EQ(sine_judged, 300) << arc.name;
        // 300 replicates: sd 2.7 %, ±6 % is 2.2 sd.
        EXPECT_NEAR(judged.fraction(), kCoverage, 0.06) << arc.name;
    }
}

// One glitch: +20 mV (20 σ) at 0° on the paper's arc. Before, sine_fit moved +0.19° with 52 % coverage and its
// reported bound inflated to 0.189° (true 0.109° at 2 mV). Now the point is found by its studentised residual and
// left out with a note, in every sweep; sine_fit covers 68 ± 4 % (binomial, 2000: ±3.8 sd) and the reported CRB is
// the clean one (within 3 % of the bound from the true σ). On clean sweeps no point is taken for one (|t| > 5 has odds
// ~1.2·10⁻⁶ a point on 195 dof: 0.5 expected in 2000 × 201 points, and more than 3 has odds of 0.2 %).
TEST(Outliers, AGlitchIsFoundLeftOutAndTheEstimateCoversAgain) {
    Coverage sine;
    int found = 0, clean_flagged = 0;
    double crb_sum = 0;
    const double true_crb = est::cramer_rao(prepared(synth_channel(paper_sensor(kTrueE))), {0.1, kTrueE, kNoiseV}).crb_deg;
    for (int k = 0; k < kReplicates; ++k) {
        const auto seed = kSeedBase + 9000 + static_cast<std::uint64_t>(k);
        auto c = synth_channel(sensor_with_k2(0.0), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, kNoiseV, seed);
        clean_flagged += !est::analyze_channel(prepared(c), quick_suite(seed)).outliers.empty();
        const std::size_t at = 110;  // 0 deg
        ASSERT_EQ(c.angle_deg[at], 0.0);
        c.output_v[at] += 20 * kNoiseV;
        const auto a = est::analyze_channel(prepared(c), quick_suite(seed));
        ASSERT_FALSE(a.outliers.empty()) << k;
        EXPECT_EQ(a.outliers[0].index, at) << k;  // the worst first
        if (a.outliers[0].index == at && a.outliers[0].angle_deg == 0.0) {
            ++found;
            EXPECT_NEAR(a.outliers[0].residual_v, 20 * kNoiseV, 5 * kNoiseV);
            EXPECT_GT(a.outliers[0].studentised, 5.0);
        }
        const auto* sf = a.find(est::kSineFit);
        ASSERT_TRUE(sf->ok());
        EXPECT_EQ(sf->points_used, 201u - a.outliers.size());
        sine.add(sf->misalignment_deg, sf->uncertainty_deg);
        crb_sum += a.crb.crb_deg;
        if (k == 0) {
            bool noted = false;
            for (const auto& n : sf->notes) noted = noted || n.find("1 outlier left out of every estimate") != std::string::npos;
            EXPECT_TRUE(noted);
        }
    }
    std::printf("rms error/u %.3f\n", sine.rms_z());
    std::printf("one 20-sigma glitch: found in %d of %d, sine_fit coverage %.1f %% (bias %+.4f), mean CRB %.4f (true %.4f); "
                "clean sweeps flagged %d\n",
                found, kReplicates, 100 * sine.fraction(), sine.bias(), crb_sum / kReplicates, true_crb, clean_flagged);
    EXPECT_EQ(found, kReplicates);
    EXPECT_LE(clean_flagged, 3);
    EXPECT_NEAR(sine.fraction(), kCoverage, kCoverageTolerance);
    EXPECT_NEAR(crb_sum / kReplicates / true_crb, 1.0, 0.03);
    // Off, the glitch is kept (the study's case).
    auto c = synth_channel(sensor_with_k2(0.0), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, kNoiseV, 1);
    c.output_v[110] += 20 * kNoiseV;
    auto o = quick_suite(1);
    o.outlier_threshold = 0;
    EXPECT_TRUE(est::analyze_channel(prepared(c), o).outliers.empty());
}

// "Informative" means informative (issue 28). On the planner's 10° grid reciprocal_differential answered exactly
// 0.000 ± 2.887° for every E (the midpoint of two points of the zone) and said informative. Now such an answer is
// grid-limited: the bootstrap does not move it off its grid step, so it is flagged, for E = 0.42, 3 and −4° (or the
// method says it cannot run: the grid has no point where the asymptote is). Every estimate that still says
// informative, over these cases, covers at least 64 % (of 200 each).
TEST(Informative, AnAnswerTheDataCannotMoveIsNeverInformative) {
    for (double e_true : {0.42, 3.0, -4.0}) {
        int flagged = 0, informative = 0, covered = 0;
        std::vector<double> answers;
        for (int k = 0; k < 200; ++k) {
            const auto seed = kSeedBase + 20000 + static_cast<std::uint64_t>(k);
            const auto s = prepared(synth_channel(paper_sensor(e_true), kPaperFromDeg, kPaperToDeg, 10.0, 0.002 / 8, seed));
            const auto r = est::reciprocal_differential(s, {}, {100, seed});
            if (!r.ok()) {  // no answer claimed
                ++flagged;
                EXPECT_FALSE(r.informative());
                continue;
            }
            answers.push_back(r.misalignment_deg);
            if (!r.informative()) {
                ++flagged;
                continue;
            }
            ++informative;
            covered += std::fabs(r.misalignment_deg - e_true) <= r.uncertainty_deg;
        }
        const bool all_same = std::all_of(answers.begin(), answers.end(), [&](double a) { return a == answers.front(); });
        std::printf("10 deg grid, E = %+.2f: %zu answers, %s (first %+.3f), flagged or failed %d of 200, informative %d covering %d\n",
                    e_true, answers.size(), all_same ? "all the same" : "varying", answers.empty() ? 0.0 : answers.front(), flagged,
                    informative, covered);
        if (all_same) {
            EXPECT_EQ(flagged, 200) << "E = " << e_true << ": an answer that does not move is never informative";
        }
        if (informative > 0) {
            EXPECT_GE(static_cast<double>(covered) / informative, 0.64) << "E = " << e_true;
        }
    }
    // On the 1° grid of the paper's conditions the answer moves with E.
    const auto fine = [](double e) {
        return est::reciprocal_differential(prepared(synth_channel(paper_sensor(e), kPaperFromDeg, kPaperToDeg, 1.0, 0.0002, 3)),
                                            {}, {100, 3});
    };
    EXPECT_NEAR(fine(3.0).misalignment_deg - fine(-4.0).misalignment_deg, 7.0, 0.6);
}

// analytical_fit at high noise (issue 28). With B = (V₊ − V₋)/2 from two points, Ê is curved in their noise and
// biased at second order, −35° (σ/B)² on the paper's arc: −0.35 ± 0.05° at 10 mV over 2000 sweeps (before). It is
// now corrected by ½ Σ σ²/wᵢ ∂²Ê/∂Vᵢ² (docs/metrology.md): the mean error is within 3.5 sd of zero and ±u covers
// 68 ± 4 % (binomial, 2000: ±3.8 sd), and the correction (mean −0.30°) accounts for the uncorrected bias within
// 3.5 sd. Past σ/B ≈ 0.24 the expansion's own bias exceeds u/3 on the design: at 30 mV every sweep is
// uninformative, with a note; at 20 mV none is and ±u still covers 68 ± 4 %.
TEST(AnalyticalFit, TheFlipPointsNoiseBiasIsCorrectedAndPastAThirdOfUTheFitIsUninformative) {
    const auto run = [](double noise_v, int replicates, auto&& each) {
        for (int k = 0; k < replicates; ++k) {
            const auto seed = kSeedBase + 30000 + static_cast<std::uint64_t>(k);
            const auto e = est::analytical_fit(
                prepared(synth_channel(paper_sensor(kTrueE), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, noise_v, seed)));
            ASSERT_TRUE(e.ok()) << e.error;
            each(e);
        }
    };
    Coverage corrected, uncorrected;
    double correction_sum = 0;
    int limited = 0;
    run(0.010, kReplicates, [&](const est::Estimate& e) {
        const auto* c = e.value("noise_bias_correction_deg");
        ASSERT_NE(c, nullptr);
        corrected.add(e.misalignment_deg, e.uncertainty_deg);
        uncorrected.add(e.misalignment_deg + c->value, e.uncertainty_deg);
        correction_sum += c->value;
        limited += e.noise_limited;
    });
    const double sd = corrected.bias_sd();
    std::printf("10 mV: corrected bias %+.3f (sd %.3f), coverage %.1f %%; uncorrected bias %+.3f; mean correction %+.3f; "
                "noise-limited %d\n",
                corrected.bias(), sd, 100 * corrected.fraction(), uncorrected.bias(), correction_sum / kReplicates, limited);
    EXPECT_LT(std::fabs(corrected.bias()), 3.5 * sd);
    EXPECT_NEAR(corrected.fraction(), kCoverage, kCoverageTolerance);
    EXPECT_LT(uncorrected.bias(), -3.5 * sd) << "the bias the correction removes is there";
    EXPECT_NEAR(correction_sum / kReplicates, uncorrected.bias(), 3.5 * sd);
    EXPECT_EQ(limited, 0);

    Coverage at20;
    int informative20 = 0;
    run(0.020, kReplicates, [&](const est::Estimate& e) {
        informative20 += e.informative();
        at20.add(e.misalignment_deg, e.uncertainty_deg);
    });
    std::printf("20 mV: informative %d of %d, coverage %.1f %%\n", informative20, kReplicates, 100 * at20.fraction());
    EXPECT_EQ(informative20, kReplicates);
    EXPECT_NEAR(at20.fraction(), kCoverage, kCoverageTolerance);

    int informative30 = 0, noted = 0;
    run(0.030, 300, [&](const est::Estimate& e) {
        informative30 += e.informative();
        EXPECT_TRUE(e.noise_limited);
        for (const auto& n : e.notes) noted += n.find("too noisy for this fit") != std::string::npos;
    });
    EXPECT_EQ(informative30, 0);
    EXPECT_EQ(noted, 300);
    // A given B has no noise of its own: nothing to correct.
    const auto given = est::analytical_fit(
        prepared(synth_channel(paper_sensor(kTrueE), kPaperFromDeg, kPaperToDeg, kPaperStepDeg, 0.03, 5)),
        est::AnalyticalOptions{0.1});
    EXPECT_EQ(given.value("noise_bias_correction_deg"), nullptr);
    EXPECT_FALSE(given.noise_limited);
}

// The angle-noise part of the type-A term (issue 28). With the inclinometer's noise dominant (0.3° a reading against
// 0.2 mV outputs) and no angle_deg_std in the data, the fits weighted every point alike: their u holds the mean
// scatter, too much where the slope is small (the derivative methods' extremum, analytical_fit's flip points) and
// too little where it is large. Measured: differential covers 94 %, analytical_fit 89 %, harmonic_fit 78 %
// (the study: 72–78 %). With the instrument's stated noise every point is weighted by
// σᵢ² = σ_V² + (B cos(θᵢ+φ0+E) σθ)² (errors in variables) and each covers 68 ± 4 % of 2000 (±3.8 sd).
// reciprocal_differential is left out: here its u is at the uninformed bound (its answer is nearly a guess over the
// zone, whose ±sd covers 61–66 %) and it is never informative; Informative.EveryEstimateThatSaysSo... checks it.
TEST(AngleNoise, TheInstrumentsStatedNoiseWeightsThePointsAndEveryFitCovers) {
    constexpr double kAngleNoiseDeg = 0.3, kOutputNoiseV = 0.0002;
    const char* judged[] = {est::kSineFit, est::kHarmonicFit, est::kAnalyticalFit, est::kDifferential};
    for (const bool stated : {false, true}) {
        std::map<std::string, Coverage> cover;
        int noted = 0;
        for (int k = 0; k < kReplicates; ++k) {
            const auto seed = kSeedBase + 40000 + static_cast<std::uint64_t>(k);
            std::mt19937_64 rng(seed);
            std::normal_distribution<double> unit(0.0, 1.0);
            est::Channel c;
            for (int i = 0; i <= 200; ++i) {
                const double at = kPaperFromDeg + i;  // what the inclinometer read; the truth is off by its noise
                c.angle_deg.push_back(at);
                c.output_v.push_back(est::model_output_v(paper_sensor(kTrueE), at + kAngleNoiseDeg * unit(rng)) +
                                     kOutputNoiseV * unit(rng));
            }
            if (stated) c.stated_angle_noise_deg = kAngleNoiseDeg;
            const auto s = prepared(c);
            for (const auto& n : s.notes) noted += n.find("the inclinometer's stated noise") != std::string::npos;
            est::SuiteOptions o;
            o.bootstrap = {100, seed};
            const auto a = est::analyze_channel(s, o);
            for (const char* name : judged) {
                const auto* e = a.find(name);
                ASSERT_TRUE(e && e->ok()) << name;
                cover[name].add(e->misalignment_deg, e->uncertainty_deg);
            }
        }
        for (const char* name : judged)
            std::printf("%s stated noise: %-15s coverage %.1f %%, rms error/u %.2f\n", stated ? "with" : "no  ", name,
                        100 * cover[name].fraction(), cover[name].rms_z());
        EXPECT_EQ(noted, stated ? kReplicates : 0);
        if (stated) {
            for (const char* name : judged) EXPECT_NEAR(cover[name].fraction(), kCoverage, kCoverageTolerance) << name;
        } else {
            EXPECT_GT(cover[est::kDifferential].fraction(), kCoverage + kCoverageTolerance) << "the case is the study's";
        }
    }
}

// "No estimate that says it is informative covers less than 64 % in any case of the table" (issue 28). Every case of
// the study, 500 sweeps each, the suite as the station runs it (a 200-replicate bootstrap); for every estimator, the
// sweeps where it says informative, and whether value ± u (with its nonlinearity term, as the budget combines it)
// covers the truth. Tolerance: for an honest u the count is binomial, so a fraction below 68.3 % − 3 sd (sd
// √(p(1−p)/n) for the n informative ones: 62.1 % at n = 500, 65.5 % at 2500) fails with odds 1.3·10⁻³ per row
// (harmonic_fit on the 10° grid has 14 dof, so ±u covers P(|t₁₄| < 1) = 66.7 %: measured 66.4 % of 6000).
// Before, reciprocal_differential decided on a u the same noise had lowered: with the angle noise stated its u sits
// at the bound (the output's own noise, which sets it at the extremum, is the residuals' variance less the angle
// part, ±22 %), and the sweeps whose estimate came out low passed: 184 of 2500, covering 54.3 % (floor 58.0 %).
// Now u must pass the bound raised by twice its own relative sd: none of them does, and at 0.1 mV, where its u is
// near the bound without angle noise, 440 of 1000 pass and cover 67.0 %.
TEST(Informative, EveryEstimateThatSaysSoCoversInEveryCaseOfTheStudy) {
    struct Case {
        const char* name;
        double e_true;
        std::function<est::Channel(std::uint64_t)> make;
        int sweeps = 500;
    };
    const auto plain = [](double k2, double noise_v, double step_deg, double e) {
        return [=](std::uint64_t seed) {
            auto m = sensor_with_k2(k2);
            m.misalignment_deg = e;
            return synth_channel(m, kPaperFromDeg, kPaperToDeg, step_deg, noise_v, seed);
        };
    };
    const auto angle_noise = [](bool stated) {
        return [=](std::uint64_t seed) {
            std::mt19937_64 rng(seed);
            std::normal_distribution<double> unit(0.0, 1.0);
            est::Channel c;
            for (int i = 0; i <= 200; ++i) {
                c.angle_deg.push_back(kPaperFromDeg + i);
                c.output_v.push_back(est::model_output_v(paper_sensor(kTrueE), kPaperFromDeg + i + 0.3 * unit(rng)) +
                                     0.0002 * unit(rng));
            }
            if (stated) c.stated_angle_noise_deg = 0.3;
            return c;
        };
    };
    const Case cases[] = {
        {"the study's base, 1 mV", kTrueE, plain(0.0, kNoiseV, 1.0, kTrueE)},
        {"K2 = 0.002 /g", kTrueE, plain(0.002, kNoiseV, 1.0, kTrueE)},
        {"K2 = 0.01 /g", kTrueE, plain(0.01, kNoiseV, 1.0, kTrueE)},
        {"one 20-sigma point at 0 deg", kTrueE,
         [&](std::uint64_t seed) {
             auto c = plain(0.0, kNoiseV, 1.0, kTrueE)(seed);
             c.output_v[110] += 20 * kNoiseV;
             return c;
         }},
        {"10 mV", kTrueE, plain(0.0, 0.010, 1.0, kTrueE)},
        {"10 deg grid, E = 0.42", 0.42, plain(0.0, kNoiseV, 10.0, 0.42)},
        {"10 deg grid, E = 3", 3.0, plain(0.0, kNoiseV, 10.0, 3.0)},
        {"10 deg grid, E = -4", -4.0, plain(0.0, kNoiseV, 10.0, -4.0)},
        {"angle noise, none stated", kTrueE, angle_noise(false)},
        {"angle noise, stated", kTrueE, angle_noise(true), 2500},
        // Not the study's: 0.1 mV, where reciprocal_differential's u is at its bound (u ≈ 0.7 u₀), so the rule
        // decides sweep by sweep and lets some through.
        {"0.1 mV", kTrueE, plain(0.0, 0.0001, 1.0, kTrueE), 1000},
    };
    for (const auto& c : cases) {
        const int kSweeps = c.sweeps;
        std::map<std::string, std::pair<int, int>> rows;  // informative, covered
        for (int k = 0; k < kSweeps; ++k) {
            const auto seed = kSeedBase + 50000 + static_cast<std::uint64_t>(k);
            est::SuiteOptions o;
            o.bootstrap.seed = seed;
            const auto a = est::analyze_channel(prepared(c.make(seed)), o);
            for (const auto& e : a.estimates) {
                auto& row = rows[e.estimator];
                if (!e.informative()) continue;
                const double u = e.nonlinearity ? std::hypot(e.uncertainty_deg, e.nonlinearity->term_deg) : e.uncertainty_deg;
                ++row.first;
                row.second += std::fabs(e.misalignment_deg - c.e_true) <= u;
            }
        }
        for (const auto& [name, row] : rows) {
            const auto [n, covered] = row;
            const double fraction = n > 0 ? static_cast<double>(covered) / n : 0.0;
            const double floor = kCoverage - 3.0 * std::sqrt(kCoverage * (1 - kCoverage) / std::max(n, 1));
            std::printf("%-28s %-24s informative %3d of %d, covering %5.1f %% (floor %5.1f %%)\n", c.name, name.c_str(), n,
                        kSweeps, 100 * fraction, 100 * floor);
            if (n > 0) {
                EXPECT_GE(fraction, floor) << c.name << ": " << name << " says informative and covers too little";
            }
        }
        if (std::string(c.name) == "0.1 mV") {
            EXPECT_GE(rows[est::kReciprocalDifferential].first, 100) << "the rule still lets an informed answer through";
        }
    }
}
