// The SVG figures of a 2001-point sweep (0.1 deg steps): the target is under
// 5 ms to render (the analysis it draws on is timed apart: the daemon runs it
// for any plot of a stored sweep).
#include <benchmark/benchmark.h>

#include "synth.hpp"
#include "tiltbench/plots/plot.hpp"

using namespace tiltbench;

namespace {

const est::Sweep& sweep() {
    static const auto s = synth::prepared(synth::synth_channel(synth::paper_sensor(0.42), -110, 90, 0.1, 0.002, 5));
    return s;
}
const est::ChannelAnalysis& analysis() {
    static const auto a = est::analyze_channel(sweep());
    return a;
}

void BM_RenderSvg(benchmark::State& state) {
    const auto kind = static_cast<plot::Kind>(state.range(0));
    std::size_t bytes = 0;
    for (auto _ : state) {
        const auto svg = plot::render_svg(plot::sweep_figure(kind, sweep(), analysis(), "MA6-001"));
        bytes = svg.size();
        benchmark::DoNotOptimize(svg.data());
    }
    state.counters["bytes"] = static_cast<double>(bytes);
    state.SetLabel(plot::kKindNames[state.range(0)]);
}
BENCHMARK(BM_RenderSvg)->DenseRange(0, 3)->Unit(benchmark::kMillisecond);

// What a plot of a stored sweep costs in all: the suite on its points, then the figure.
void BM_AnalyseAndRenderFit(benchmark::State& state) {
    for (auto _ : state) {
        const auto a = est::analyze_channel(sweep());
        benchmark::DoNotOptimize(plot::render_svg(plot::sweep_figure(plot::Kind::fit, sweep(), a, "MA6-001")).data());
    }
}
BENCHMARK(BM_AnalyseAndRenderFit)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
