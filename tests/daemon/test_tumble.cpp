// The full-circle tumble against the partial arc, on the simulated bench in
// virtual time: DUTs with second- and third-order nonlinearity (K2, K3)
// swept 200 times over the paper's −110…+90° and 200 times over the tumble
// (−180…+178°). On the partial arc the harmonics leak into the fundamental
// and bias sine_fit by far more than its u; over the full circle they are
// orthogonal to it (∫ sin kθ · sin θ dθ = 0 over 360°) and sine_fit and
// harmonic_fit are unbiased with honest u, and harmonic_fit recovers K2, as
// IEEE 1293's tumble test does.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "engine_fixture.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;
using nlohmann::json;

namespace {

struct Dut {
    const char* serial;
    double e_deg, k2_per_g, k3_per_g2;
};
const Dut kDuts[] = {{"N1", 0.42, 0.005, 0.002}, {"N2", 0.74, 0.010, 0.0}, {"N3", 0.46, -0.005, 0.003}};

config::Station nonlinear_station() {
    auto j = json::parse(config::default_station_json());
    for (int i = 0; i < 3; ++i) {
        auto& d = j["drivers"]["accelerometer"]["duts"][i];
        d["misalignment_deg"] = kDuts[i].e_deg;
        d["k2_per_g"] = kDuts[i].k2_per_g;
        d["k3_per_g2"] = kDuts[i].k3_per_g2;
    }
    auto loaded = config::load_station(j.dump(), "nonlinear");
    if (!loaded.station) throw std::runtime_error(loaded.errors.front());
    return std::move(*loaded.station);
}

struct Tally {
    int n = 0, within_1u = 0;
    double sum = 0, sum_sq = 0;
    void add(double err, double u) {
        ++n;
        sum += err;
        sum_sq += err * err;
        within_1u += std::fabs(err) <= u;
    }
    double mean() const { return sum / n; }
    double se() const { return std::sqrt((sum_sq / n - mean() * mean()) / (n - 1)); }
    double coverage() const { return 100.0 * within_1u / n; }
};

// Per DUT: sine_fit's and harmonic_fit's E errors, harmonic_fit's K2 error.
struct Result {
    Tally sine[3], harmonic[3], k2[3];
};

Result sweep_many(const std::string& profile, int runs) {
    TempDir dir("tiltbench-tumble");
    const auto station = nonlinear_station();
    drv::VirtualClock clock;
    OwnEngine own(station, clock, (dir.path() / "t.db").string(), db::OpenOptions{.durable = false});
    if (!own.engine->preflight().empty()) throw std::runtime_error("preflight failed");
    Result r;
    for (int k = 0; k < runs; ++k) {
        const auto id = own.engine->start({{"N1", "N2", "N3"}, "L-T", "MA-100", profile, "mc", 0, std::nullopt, true, ""});
        if (!own.engine->wait_idle(600.0) || own.engine->progress().state != daemon::State::completed)
            throw std::runtime_error("run " + std::to_string(id) + ": " + own.engine->progress().reason);
        const auto sweeps = own.store.sweeps_of_run(id);
        for (std::size_t i = 0; i < 3; ++i)
            for (const auto& e : own.store.estimates(sweeps[i].id)) {
                if (!e.ok) continue;
                if (e.estimator == "sine_fit") r.sine[i].add(*e.misalignment_deg - kDuts[i].e_deg, *e.uncertainty_deg);
                if (e.estimator == "harmonic_fit") {
                    r.harmonic[i].add(*e.misalignment_deg - kDuts[i].e_deg, *e.uncertainty_deg);
                    const auto j = json::parse(e.result_json);
                    // K2 per the fundamental's amplitude, which K3 raises by 3/4 K3 (harmonic_fit.hpp).
                    r.k2[i].add(j["k2_per_g"].get<double>() - kDuts[i].k2_per_g / (1 + 0.75 * kDuts[i].k3_per_g2), 1e300);
                }
            }
    }
    return r;
}

}  // namespace

TEST(TumbleMonteCarlo, TheFullCircleRemovesThePartialArcsHarmonicBias) {
    constexpr int kRuns = 200;
    const auto arc = sweep_many("paper", kRuns);
    const auto full = sweep_many("tumble", kRuns);
    for (int i = 0; i < 3; ++i) {
        std::printf("%s (K2 %+.3f, K3 %+.3f): partial arc sine_fit bias %+.4f +- %.4f deg; tumble sine_fit %+.4f +- %.4f "
                    "(coverage %.1f %%), harmonic_fit %+.4f +- %.4f (%.1f %%), K2 error %+.5f +- %.5f /g\n",
                    kDuts[i].serial, kDuts[i].k2_per_g, kDuts[i].k3_per_g2, arc.sine[i].mean(), arc.sine[i].se(),
                    full.sine[i].mean(), full.sine[i].se(), full.sine[i].coverage(), full.harmonic[i].mean(),
                    full.harmonic[i].se(), full.harmonic[i].coverage(), full.k2[i].mean(), full.k2[i].se());
        ASSERT_EQ(arc.sine[i].n, kRuns);
        ASSERT_EQ(full.sine[i].n, kRuns);
        ASSERT_EQ(full.harmonic[i].n, kRuns);
        // The partial arc: a bias many standard errors wide, larger than the fit's own scatter.
        EXPECT_GT(std::fabs(arc.sine[i].mean()), 10 * arc.sine[i].se()) << kDuts[i].serial;
        // The tumble: no bias beyond 3.5 standard errors; harmonic_fit's u honest (68 % coverage within 6.6 %,
        // 2 binomial sigmas at n = 200); K2 recovered. sine_fit's u is conservative there (coverage 77-82 %
        // measured): the harmonics it does not model stay in its residuals and raise its noise estimate.
        EXPECT_LT(std::fabs(full.sine[i].mean()), 3.5 * full.sine[i].se()) << kDuts[i].serial;
        EXPECT_LT(std::fabs(full.harmonic[i].mean()), 3.5 * full.harmonic[i].se()) << kDuts[i].serial;
        EXPECT_GT(full.sine[i].coverage(), 68.3 - 6.6) << kDuts[i].serial;
        EXPECT_NEAR(full.harmonic[i].coverage(), 68.3, 6.6) << kDuts[i].serial;
        EXPECT_LT(std::fabs(full.k2[i].mean()), 3.5 * full.k2[i].se()) << kDuts[i].serial;
    }
}
