// REST under load, with a sweep running (issue 5's figures): a database of
// 100,000 devices, the real tiltbenchd on loopback running the paper profile
// on the simulated bench in real time, and client threads asking for random
// device histories over keep-alive connections for a fixed time.
// Prints requests/s, latency median and p99, the daemon's idle RSS, and
// whether the sweep kept its deadlines (no retry, no pause). Several rounds
// on the same daemon and database; the medians over the rounds are the figures.
//
//   build/bench/bench_http [seconds=10] [threads=4] [rounds=5]
#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <thread>

#include "daemon_process.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using Clock = std::chrono::steady_clock;

namespace {

constexpr int kDevices = 100000;
const char* const kEstimators[] = {"sine_fit", "harmonic_fit", "analytical_fit", "differential", "reciprocal_differential"};

long rss_kb(int pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/status");
    std::string line;
    while (std::getline(in, line))
        if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
    return -1;
}

}  // namespace

int main(int argc, char** argv) {
    const double seconds = argc > 1 ? std::atof(argv[1]) : 10.0;
    const int threads = argc > 2 ? std::atoi(argv[2]) : 4;
    const int rounds = argc > 3 ? std::max(1, std::atoi(argv[3])) : 5;
    const std::string dir = "/tmp/tiltbench-bench-http";
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    {
        const auto t0 = Clock::now();
        auto s = db::Store::open(dir + "/t.db", {db::kLatestSchema, false, 5000, false});
        const auto st = s.ensure_station("sim-station");
        const auto lot = s.ensure_lot("BENCH", "MA-100");
        std::mt19937 rng(1);
        std::normal_distribution<double> e(0.4, 0.3);
        for (int r = 0; r < kDevices / 10; ++r) {
            const auto run = s.begin_run({st, std::nullopt, "bench", "paper", "{}", "bench", "", std::nullopt});
            for (int k = 0; k < 10; ++k) {
                const auto dev = s.ensure_device("SN" + std::to_string(r * 10 + k), lot, "MA-100");
                const auto sw = s.begin_sweep({run, dev, "A", 0, std::nullopt, ""});
                std::vector<db::EstimateRow> est;
                const double v = e(rng);
                for (const char* n : kEstimators) est.push_back({n, true, v, 0.2, "{}"});
                s.complete_sweep(sw, est, db::Verdict{std::fabs(v) < 1, 1.0, "sine_fit", v});
            }
        }
        std::printf("database: %d devices in %.1f s\n", kDevices, std::chrono::duration<double>(Clock::now() - t0).count());
    }
    testing_support::DaemonProcess d(TILTBENCHD, dir);
    std::this_thread::sleep_for(std::chrono::seconds(1));
    std::printf("tiltbenchd idle RSS: %.1f MB\n", rss_kb(d.pid()) / 1024.0);

    httplib::Client c("127.0.0.1", d.port);
    auto r = c.Post("/api/v1/sweeps", {{"Authorization", "Bearer " + d.token}},
                    R"({"devices":["MA6","MA7","MA8"],"lot":"L1","part_number":"MA-100","profile":"paper"})", "application/json");
    if (!r || r->status != 202) {
        std::printf("could not start a sweep\n");
        return 1;
    }
    const auto run = nlohmann::json::parse(r->body)["id"].get<int>();

    std::vector<double> rates, medians, p99s;
    long total_errors = 0;
    for (int round = 0; round < rounds; ++round) {
        std::atomic<bool> stop{false};
        std::vector<std::vector<double>> lat(static_cast<std::size_t>(threads));
        std::atomic<long> errors{0};
        std::vector<std::thread> pool;
        const auto t0 = Clock::now();
        for (int t = 0; t < threads; ++t)
            pool.emplace_back([&, t] {
                httplib::Client cl("127.0.0.1", d.port);
                cl.set_keep_alive(true);
                cl.set_tcp_nodelay(true);
                std::mt19937 rng(static_cast<unsigned>(round * 100 + t + 7));
                std::uniform_int_distribution<int> pick(0, kDevices - 1);
                while (!stop) {
                    const std::string path = "/api/v1/devices/SN" + std::to_string(pick(rng)) + "/history?limit=20";
                    const auto a = Clock::now();
                    auto res = cl.Get(path.c_str());
                    const auto b = Clock::now();
                    if (!res || res->status != 200) ++errors;
                    lat[static_cast<std::size_t>(t)].push_back(std::chrono::duration<double, std::milli>(b - a).count());
                }
            });
        std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
        stop = true;
        for (auto& th : pool) th.join();
        const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
        std::vector<double> all;
        for (const auto& v : lat) all.insert(all.end(), v.begin(), v.end());
        std::sort(all.begin(), all.end());
        const auto q = [&](double f) { return all.empty() ? 0.0 : all[static_cast<std::size_t>(f * static_cast<double>(all.size() - 1))]; };
        rates.push_back(static_cast<double>(all.size()) / elapsed);
        medians.push_back(q(0.5));
        p99s.push_back(q(0.99));
        total_errors += errors.load();
        std::printf("round %d: %d threads, %.1f s: %zu requests, %.0f requests/s, median %.3f ms, p99 %.3f ms, %ld errors\n",
                    round + 1, threads, elapsed, all.size(), rates.back(), medians.back(), p99s.back(), errors.load());
    }
    const auto median_of = [](std::vector<double> v) {
        std::sort(v.begin(), v.end());
        return v[v.size() / 2];
    };
    std::printf("median of %d rounds: %.0f requests/s (min %.0f), latency median %.3f ms, p99 %.3f ms (max %.3f), %ld errors\n",
                rounds, median_of(rates), *std::min_element(rates.begin(), rates.end()), median_of(medians), median_of(p99s),
                *std::max_element(p99s.begin(), p99s.end()), total_errors);
    const auto j = nlohmann::json::parse(c.Get(("/api/v1/sweeps/" + std::to_string(run)).c_str())->body);
    std::printf("sweep during the load: state %s, point %d of %d, reason '%s'\n", j["state"].get<std::string>().c_str(),
                j["progress"]["point"].get<int>(), j["progress"]["points_total"].get<int>(),
                j["progress"]["reason"].get<std::string>().c_str());
    return 0;
}
