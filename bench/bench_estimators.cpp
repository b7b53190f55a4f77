// Every estimator on 201 and 2001 points (paper conditions, σ = 2 mV), the
// derivative methods with and without the bootstrap, and the whole suite
// (also on 20,001 points). Targets: the suite without bootstrap on 201
// points under 50 µs (issue 2), on 20,001 under 5 ms (issue 34); sine_fit
// within 1.3x of its peer, BM_bare_sine_fit, the same fit bare (issue 34).
//
//   build/bench/bench_estimators --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <cmath>

#include "synth.hpp"
#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/sine_fit.hpp"
#include "tiltbench/estimators/suite.hpp"

using namespace tiltbench;

namespace {

// 201 points: 1 deg steps over -110..+90; 2001 points: 0.1 deg steps; 20001: 0.01 deg.
double step_of(benchmark::State& state) { return state.range(0) == 201 ? 1.0 : state.range(0) == 2001 ? 0.1 : 0.01; }
est::Sweep sweep_of(benchmark::State& state) {
    return synth::prepared(synth::synth_channel(synth::paper_sensor(0.42), -110, 90, step_of(state), 0.002, 42));
}

// The peer: the same fit bare. V = A + P sin θ + Q cos θ by its normal
// equations (nine sums and Σv², a 3×3 inverse by cofactors), σ̂² from the
// sums, u(E)² = σ̂² gᵀ(DᵀD)⁻¹g with g = (0, −Q, P)/B²: no checks, no
// diagnostics, nothing else.
struct BareFit {
    double e_deg, u_deg;
};
BareFit bare_sine_fit(const est::Sweep& s) {
    double n = 0, sa = 0, ca = 0, ss = 0, sc = 0, cc = 0, v0 = 0, vs = 0, vc = 0, vv = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double a = s.angle_deg[i] * est::kRadPerDeg, sn = std::sin(a), cs = std::cos(a), v = s.output_v[i];
        n += 1;
        sa += sn;
        ca += cs;
        ss += sn * sn;
        sc += sn * cs;
        cc += cs * cs;
        v0 += v;
        vs += v * sn;
        vc += v * cs;
        vv += v * v;
    }
    const double m[3][3] = {{n, sa, ca}, {sa, ss, sc}, {ca, sc, cc}};
    double inv[3][3];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            const int r1 = (c + 1) % 3, r2 = (c + 2) % 3, c1 = (r + 1) % 3, c2 = (r + 2) % 3;
            inv[r][c] = m[r1][c1] * m[r2][c2] - m[r1][c2] * m[r2][c1];
        }
    const double det = m[0][0] * inv[0][0] + m[0][1] * inv[1][0] + m[0][2] * inv[2][0];
    const double b[3] = {v0, vs, vc};
    double coef[3] = {0, 0, 0};
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) coef[r] += inv[r][c] / det * b[c];
    const double rss = vv - (coef[0] * v0 + coef[1] * vs + coef[2] * vc);
    const double sigma2 = rss / (n - 3), p = coef[1], q = coef[2], b2 = p * p + q * q;
    const double g1 = -q / b2, g2 = p / b2;
    const double u2 = sigma2 * (g1 * g1 * inv[1][1] + 2 * g1 * g2 * inv[1][2] + g2 * g2 * inv[2][2]) / det;
    return {std::atan2(q, p) * est::kDegPerRad, std::sqrt(u2) * est::kDegPerRad};
}
void BM_bare_sine_fit(benchmark::State& state) {
    const auto s = sweep_of(state);
    const auto ours = est::sine_fit(s);
    const auto bare = bare_sine_fit(s);  // the same numbers, or it is no peer
    if (std::fabs(bare.e_deg - ours.misalignment_deg) > 1e-9 || std::fabs(bare.u_deg / ours.uncertainty_deg - 1) > 1e-6)
        state.SkipWithError("the bare fit disagrees with sine_fit");
    for (auto _ : state) benchmark::DoNotOptimize(bare_sine_fit(s));
}
const est::BootstrapOptions kNoBootstrap{0, 1};

void BM_prepare_sweep(benchmark::State& state) {
    const auto c = synth::synth_channel(synth::paper_sensor(0.42), -110, 90, step_of(state), 0.002, 42);
    for (auto _ : state) benchmark::DoNotOptimize(est::prepare_sweep(c));
}
void BM_sine_fit(benchmark::State& state) {
    const auto s = sweep_of(state);
    for (auto _ : state) benchmark::DoNotOptimize(est::sine_fit(s));
}
void BM_harmonic_fit(benchmark::State& state) {
    const auto s = sweep_of(state);
    for (auto _ : state) benchmark::DoNotOptimize(est::harmonic_fit(s));
}
void BM_analytical_fit(benchmark::State& state) {
    const auto s = sweep_of(state);
    for (auto _ : state) benchmark::DoNotOptimize(est::analytical_fit(s));
}
void BM_differential(benchmark::State& state) {
    const auto s = sweep_of(state);
    for (auto _ : state) benchmark::DoNotOptimize(est::differential(s, {}, kNoBootstrap));
}
void BM_reciprocal_differential(benchmark::State& state) {
    const auto s = sweep_of(state);
    for (auto _ : state) benchmark::DoNotOptimize(est::reciprocal_differential(s, {}, kNoBootstrap));
}
void BM_cramer_rao(benchmark::State& state) {
    const auto s = sweep_of(state);
    for (auto _ : state) benchmark::DoNotOptimize(est::cramer_rao(s, {0.1, 0.42, 0.002}));
}
void BM_suite_no_bootstrap(benchmark::State& state) {
    const auto s = sweep_of(state);
    est::SuiteOptions o;
    o.bootstrap.replicates = 0;
    for (auto _ : state) benchmark::DoNotOptimize(est::analyze_channel(s, o));
}
void BM_suite_bootstrap_200(benchmark::State& state) {
    const auto s = sweep_of(state);
    for (auto _ : state) benchmark::DoNotOptimize(est::analyze_channel(s, {}));
}

}  // namespace

BENCHMARK(BM_prepare_sweep)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_bare_sine_fit)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_sine_fit)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_harmonic_fit)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_analytical_fit)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_differential)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_reciprocal_differential)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_cramer_rao)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_suite_no_bootstrap)->Arg(201)->Arg(2001)->Arg(20001);
BENCHMARK(BM_suite_bootstrap_200)->Arg(201)->Arg(2001)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
