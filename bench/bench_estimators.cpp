// Every estimator on 201 and 2001 points (paper conditions, σ = 2 mV), the
// derivative methods with and without the bootstrap, and the whole suite.
// Target (issue 2): the suite without bootstrap on 201 points under 50 µs.
//
//   build/bench/bench_estimators --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include "synth.hpp"
#include "tiltbench/estimators/analytical_fit.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/estimators/reciprocal_differential.hpp"
#include "tiltbench/estimators/sine_fit.hpp"
#include "tiltbench/estimators/suite.hpp"

using namespace tiltbench;

namespace {

// 201 points: 1 deg steps over -110..+90; 2001 points: 0.1 deg steps.
est::Sweep sweep_of(benchmark::State& state) {
    const double step = state.range(0) == 201 ? 1.0 : 0.1;
    return synth::prepared(synth::synth_channel(synth::paper_sensor(0.42), -110, 90, step, 0.002, 42));
}
const est::BootstrapOptions kNoBootstrap{0, 1};

void BM_prepare_sweep(benchmark::State& state) {
    const double step = state.range(0) == 201 ? 1.0 : 0.1;
    const auto c = synth::synth_channel(synth::paper_sensor(0.42), -110, 90, step, 0.002, 42);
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

BENCHMARK(BM_prepare_sweep)->Arg(201)->Arg(2001);
BENCHMARK(BM_sine_fit)->Arg(201)->Arg(2001);
BENCHMARK(BM_harmonic_fit)->Arg(201)->Arg(2001);
BENCHMARK(BM_analytical_fit)->Arg(201)->Arg(2001);
BENCHMARK(BM_differential)->Arg(201)->Arg(2001);
BENCHMARK(BM_reciprocal_differential)->Arg(201)->Arg(2001);
BENCHMARK(BM_cramer_rao)->Arg(201)->Arg(2001);
BENCHMARK(BM_suite_no_bootstrap)->Arg(201)->Arg(2001);
BENCHMARK(BM_suite_bootstrap_200)->Arg(201)->Arg(2001)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
