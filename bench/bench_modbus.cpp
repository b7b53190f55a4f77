// Modbus TCP round trips on loopback against a real tiltbench-sim: reads of
// one point (1 register) and of the WT901C's 13-register block, through the
// drivers (register map, libmodbus, error handling).
//
//   build/bench/bench_modbus --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <nlohmann/json.hpp>

#include "sim_process.hpp"
#include "tiltbench/drivers/registry.hpp"

using namespace tiltbench;
using namespace tiltbench::drv;
using nlohmann::json;

namespace {

testing_support::SimProcess& sim() {
    static testing_support::SimProcess s(TILTBENCH_SIM, {"--tcp-port", "0"});
    return s;
}

json block(int count) {
    json channels = json::array();
    for (int i = 0; i < count; ++i)
        channels.push_back({{"table", "holding"}, {"address", 0x34 + i}, {"type", "i16"}, {"unit", "V"}});
    return {{"type", "modbus_tcp"}, {"host", "127.0.0.1"}, {"port", sim().tcp_port}, {"unit_id", 80}, {"channels", channels}};
}

void read_registers(benchmark::State& state) {
    SteadyClock clock;
    BuildContext ctx{clock, "", {}, {}, {}};
    std::vector<std::string> errors;
    auto dev = build<Accelerometer>(Role::accelerometer, block(static_cast<int>(state.range(0))), "bench", ctx, errors);
    if (!dev) {
        state.SkipWithError(errors.front().c_str());
        return;
    }
    dev->open(Io::within(clock, 2.0));
    for (auto _ : state) benchmark::DoNotOptimize(dev->read(Io::within(clock, 2.0)));
    state.counters["reads_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK(read_registers)->Arg(1)->Arg(13)->UseRealTime()->MinTime(1.0);
BENCHMARK_MAIN();
