// The store at lab scale: 100 lots of 1,000 devices, 100,000 devices each
// swept twice in its lot (a retest each), 200,000 sweeps with 1,000,000
// estimates, and 10,000 sweeps of 200 points each. Times device history
// (target: median under 1 ms), lot statistics with the robust statistics for
// a 1,000-device lot (under 30 ms), a page of the runs list (under 2 ms), a
// part's trend over its 100 lots, and point inserts in the commit-per-point
// mode the sweep engine uses.
//
//   build/bench/bench_store --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>

#include "tiltbench/db/store.hpp"

using namespace tiltbench::db;

namespace {

constexpr int kLots = 100, kDevices = 100000, kSweepsPerDevice = 2, kPointSweeps = 10000, kPointsPerSweep = 200;
const char* const kEstimators[] = {"sine_fit", "harmonic_fit", "analytical_fit", "differential", "reciprocal_differential"};
const std::string kPath = "/tmp/tiltbench-bench-store.db";

std::string day(int d) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "2026-%02d-%02dT08:00:00.000Z", 1 + (d / 28) % 12, 1 + d % 28);
    return buf;
}

RunInfo run_info(std::int64_t station, std::int64_t lot, const std::string& when) {
    RunInfo r;
    r.station_id = station;
    r.lot_id = lot;
    r.part_number = "ACC-100";
    r.operator_name = "bench";
    r.profile = "paper";
    r.software_version = "bench";
    r.started_utc = when;
    return r;
}

// A sweep's determination as the engine makes one: pass or fail at 1 deg.
Determination determination(std::int64_t device, std::int64_t lot, std::int64_t run, std::int64_t sweep, double e) {
    Determination d;
    d.device_id = device;
    d.lot_id = lot;
    d.run_id = run;
    d.part_number = "ACC-100";
    d.state = std::fabs(e) <= 1.0 ? DeterminationState::pass : DeterminationState::fail;
    d.value_deg = e;
    d.u_deg = 0.02;
    d.limit_deg = 1.0;
    d.rule = "simple";
    d.estimator = "sine_fit";
    d.sweep_ids = {sweep};
    d.sweep_id = sweep;
    return d;
}

Store& filled() {
    static Store s = [] {
        for (const char* ext : {"", "-wal", "-shm"}) std::filesystem::remove(kPath + ext);
        const auto t0 = std::chrono::steady_clock::now();
        auto st = Store::open(kPath, {kLatestSchema, false, 5000, false});
        const auto station = st.ensure_station("bench");
        std::mt19937 rng(1);
        std::normal_distribution<double> e(0.4, 0.3);
        std::vector<std::int64_t> lots;
        for (int l = 0; l < kLots; ++l) lots.push_back(st.ensure_lot("LOT" + std::to_string(l), "ACC-100"));
        int point_sweeps = 0;
        for (int r = 0; r < kDevices * kSweepsPerDevice / 10; ++r) {  // runs of 10 devices
            const int first = (r * 10) % kDevices;
            const auto lot = lots[static_cast<std::size_t>((first / (kDevices / kLots)) % kLots)];
            const auto run = st.begin_run(run_info(station, lot, day(r % 300)));
            for (int k = 0; k < 10; ++k) {
                const int d = first + k;
                const auto dev = st.ensure_device("SN" + std::to_string(d), "ACC-100");
                const auto sweep = st.begin_sweep({run, dev, "ch" + std::to_string(k), 0, std::nullopt, day(r % 300)});
                if (point_sweeps < kPointSweeps) {
                    std::vector<PointRow> pts;
                    for (int p = 0; p < kPointsPerSweep; ++p)
                        pts.push_back({sweep, p, -110.0 + p, -110.0 + p, 0.01, 2.0, 0.002, 16, day(r % 300)});
                    st.add_points(pts);
                    ++point_sweeps;
                }
                std::vector<EstimateRow> est;
                const double v = e(rng);
                for (const char* name : kEstimators) est.push_back({name, true, v, 0.2, R"({"ok":true})", 2.09, 0.1});
                const Verdict verdict{std::fabs(v) <= 1.0, 1.0, "sine_fit", v};
                st.complete_sweeps({{sweep, est, verdict}}, std::nullopt, day(r % 300),
                                   {determination(dev, lot, run, sweep, v)});
            }
        }
        std::printf("filled %s in %.1f s\n", kPath.c_str(),
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        return Store::open(kPath);
    }();
    return s;
}

void device_history(benchmark::State& state) {
    auto& s = filled();
    std::mt19937 rng(2);
    std::uniform_int_distribution<int> pick(0, kDevices - 1);
    for (auto _ : state) benchmark::DoNotOptimize(s.device_history("SN" + std::to_string(pick(rng)), {20, 0}));
}

void lot_statistics(benchmark::State& state) {
    auto& s = filled();
    std::mt19937 rng(3);
    std::uniform_int_distribution<int> pick(0, kLots - 1);
    const std::vector<std::string> all(std::begin(kEstimators), std::end(kEstimators));  // as GET /lots/{lot} asks
    for (auto _ : state) benchmark::DoNotOptimize(s.lot_statistics("LOT" + std::to_string(pick(rng)), all));
}

void run_list_page(benchmark::State& state) {
    auto& s = filled();
    std::mt19937 rng(4);
    std::uniform_int_distribution<int> pick(0, kLots - 1);
    for (auto _ : state) {
        RunFilter f;  // the first page, or one lot's first page
        if (state.range(0)) f.lot = "LOT" + std::to_string(pick(rng));
        benchmark::DoNotOptimize(s.runs(f));
    }
}

void lots_page(benchmark::State& state) {
    auto& s = filled();
    for (auto _ : state) benchmark::DoNotOptimize(s.lots({}));  // the first page: 50 lots of 1,000 devices
}

void part_trend(benchmark::State& state) {
    auto& s = filled();
    for (auto _ : state) benchmark::DoNotOptimize(s.part_trend("ACC-100"));
}

void insert_point_committed(benchmark::State& state) {
    auto& s = filled();
    const auto station = s.ensure_station("bench");
    const auto dev = *s.device_id("SN0");
    const auto run = s.begin_run(run_info(station, s.ensure_lot("LOT0", "ACC-100"), ""));
    const int devices = static_cast<int>(state.range(0));
    std::vector<std::int64_t> sweeps;
    for (int k = 0; k < devices; ++k) sweeps.push_back(s.begin_sweep({run, dev, "ch" + std::to_string(k), 0, std::nullopt, ""}));
    int seq = 0;
    for (auto _ : state) {
        std::vector<PointRow> pts;  // one point of every device of the run: one transaction
        for (auto sw : sweeps) pts.push_back({sw, seq, 0, 0, 0, 2, 0, 16, ""});
        s.add_points(pts);
        ++seq;
    }
    state.SetItemsProcessed(state.iterations() * devices);
}

// The hash chain's cost on a point's commit (issue 31), beside its peer in
// the same run: a fresh durable store at schema 10 (no chain) against one at
// the latest (each point sealed into the chain in its transaction). Arg: 0
// unchained, 1 chained; 8 devices a point, as a full bench commits them.
void insert_point_chain_cost(benchmark::State& state) {
    const bool chained = state.range(0) == 1;
    const std::string path = std::string("/tmp/tiltbench-bench-chain-") + (chained ? "on" : "off") + ".db";
    for (const char* ext : {"", "-wal", "-shm"}) std::filesystem::remove(path + ext);
    OpenOptions o;
    o.schema_version = chained ? kLatestSchema : 10;
    auto s = Store::open(path, o);
    const auto station = s.ensure_station("bench");
    const auto run = s.begin_run(run_info(station, s.ensure_lot("LOT0", "ACC-100"), ""));
    std::vector<std::int64_t> sweeps;
    for (int k = 0; k < 8; ++k) {
        const auto dev = s.ensure_device("SN" + std::to_string(k), "ACC-100");
        sweeps.push_back(s.begin_sweep({run, dev, "ch" + std::to_string(k), 0, std::nullopt, ""}));
    }
    int seq = 0;
    for (auto _ : state) {
        std::vector<PointRow> pts;
        for (auto sw : sweeps) pts.push_back({sw, seq, -110.0 + 0.1 * seq, -110.0 + 0.1 * seq, 0.001, 2.0 + 1e-4 * seq, 1e-4, 16, ""});
        s.add_points(pts);
        ++seq;
    }
    state.SetItemsProcessed(state.iterations() * 8);
    state.SetLabel(chained ? "chained (schema 11)" : "unchained (schema 10)");
}

// The lot summary's cost on a run's completion (schema 14, issue 34),
// beside its peer in the same run: a run of 8 devices completed with their
// determinations into a lot of 1,000 members, on a store at schema 13 (no
// summary) and at the latest. Args: schema (13 or the latest); 0: the 8 are
// new members (their values added to the lot's sums), 1: retests (each
// replaces a member: the lot's moments made again from its 1,000 members).
void run_completion_summary_cost(benchmark::State& state) {
    const int schema = static_cast<int>(state.range(0));
    const bool retests = state.range(1) == 1;
    const std::string path = "/tmp/tiltbench-bench-summary-" + std::to_string(schema) + ".db";
    for (const char* ext : {"", "-wal", "-shm"}) std::filesystem::remove(path + ext);
    OpenOptions o;
    o.schema_version = schema;
    auto s = Store::open(path, o);
    const auto station = s.ensure_station("bench");
    const auto lot = s.ensure_lot("LOT0", "ACC-100");
    std::mt19937 rng(5);
    std::normal_distribution<double> e(0.4, 0.3);
    int serial = 0;
    auto run_of = [&](int devices, bool again) {
        const auto run = s.begin_run(run_info(station, lot, ""));
        std::vector<Store::SweepCompletion> done;
        std::vector<Determination> judged;
        for (int k = 0; k < devices; ++k) {
            const int d = again ? static_cast<int>(rng() % 1000) : serial++;
            const auto dev = s.ensure_device("SN" + std::to_string(d), "ACC-100");
            const auto sweep = s.begin_sweep({run, dev, "ch" + std::to_string(k), 0, std::nullopt, ""});
            const double v = e(rng);
            done.push_back({sweep, {{"sine_fit", true, v, 0.2, "{}", 2.09, 0.1}}, Verdict{std::fabs(v) <= 1.0, 1.0, "sine_fit", v}});
            judged.push_back(determination(dev, lot, run, sweep, v));
        }
        s.complete_sweeps(done, std::nullopt, "", judged);
    };
    for (int i = 0; i < 125; ++i) run_of(8, false);  // the lot's 1,000 members
    for (auto _ : state) run_of(8, retests);
    state.SetItemsProcessed(state.iterations() * 8);
    state.SetLabel(std::string(schema < kLatestSchema ? "no summary (schema 13)" : "summary (schema 14)") +
                   (retests ? ", retests" : ", new members"));
}

}  // namespace

BENCHMARK(run_completion_summary_cost)
    ->Args({13, 0})
    ->Args({kLatestSchema, 0})
    ->Args({13, 1})
    ->Args({kLatestSchema, 1})
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime()
    ->Iterations(300);
BENCHMARK(insert_point_chain_cost)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond)->UseRealTime()->Iterations(2000);
BENCHMARK(device_history)->Unit(benchmark::kMicrosecond);
BENCHMARK(lot_statistics)->Unit(benchmark::kMillisecond);
BENCHMARK(run_list_page)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK(lots_page)->Unit(benchmark::kMillisecond);
BENCHMARK(part_trend)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(insert_point_committed)->Arg(1)->Arg(8)->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK_MAIN();
