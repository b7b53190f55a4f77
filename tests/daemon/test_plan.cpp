// The planner against the simulated bench: the sweep `tiltbench plan` picks
// for a target u(E) is run 200 times in virtual time, and the scatter of the
// judging estimator's E about the truth is within 10 % of the u the plan
// predicted (the scatter's own relative standard error over 600 results is
// 3 %). On the paper's arc that estimator is harmonic_fit (a 2nd harmonic
// would bias sine_fit by more than its u): the plan says so and offers the
// symmetric sweep, whose sine_fit bound is below harmonic_fit's.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "engine_fixture.hpp"
#include "tiltbench/estimators/plan.hpp"

using namespace tiltbench;
using namespace tiltbench::testing_support;
using nlohmann::json;

TEST(PlanMonteCarlo, ThePlannedSweepsScatterIsThePredictedU) {
    // The embedded sim bench: B = 0.1 V/g, 2 mV a sample, the paper's range.
    est::PlanRequest rq;
    rq.target_u_deg = 0.1;
    rq.noise_v = 0.002;
    rq.sensitivity_v_per_g = 0.1;
    const auto plan = est::plan_sweep(rq);
    ASSERT_TRUE(plan.best) << plan.error;
    const auto& b = *plan.best;
    EXPECT_LE(b.predicted_u_deg, 0.1);
    EXPECT_EQ(b.judged_by, "harmonic_fit");
    ASSERT_TRUE(plan.design.ok);
    EXPECT_NEAR(plan.design.k2_sensitivity_deg_per_k2, -48.0, 2.0);  // on the 10 deg grid; -52 at 1 deg
    EXPECT_NEAR(est::arc_design(est::plan_angles(-110, 90, 1), 0.1, 0.42).k2_sensitivity_deg_per_k2, -52.0, 2.0);
    EXPECT_GT(plan.design.nonlinearity_ratio, 1.0);
    EXPECT_GT(plan.design.harmonic_u_deg, 2.5 * plan.design.sine_u_deg);
    ASSERT_TRUE(plan.symmetric);
    EXPECT_EQ(plan.symmetric->judged_by, "sine_fit");
    EXPECT_LE(plan.symmetric->predicted_u_deg, 0.1);
    EXPECT_LT(plan.symmetric->duration_s, b.duration_s);
    // Symmetric about -90 deg the design gives a 2nd harmonic no hold on sine_fit.
    const auto sym = est::arc_design(est::plan_angles(-180, 0, 1), 0.1, 0.42);
    ASSERT_TRUE(sym.ok);
    EXPECT_LT(std::fabs(sym.k2_sensitivity_deg_per_k2), 0.5);
    EXPECT_LT(sym.nonlinearity_ratio, 0.05);

    auto j = json::parse(config::default_station_json());
    j["profiles"].push_back({{"name", "planned"},
                             {"ranges", {{{"from_deg", rq.from_deg}, {"to_deg", rq.to_deg}, {"step_deg", b.step_deg}}}},
                             {"settle", {{"window_s", 0.3}, {"max_deviation_deg", 0.1}, {"max_drift_deg_per_s", 0.2}, {"timeout_s", 20}}},
                             {"samples_per_point", b.samples_per_point}});
    auto loaded = config::load_station(j.dump(), "plan");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    const double truth[] = {0.42, 0.74, 0.46};
    TempDir dir("tiltbench-plan");
    drv::VirtualClock clock;
    OwnEngine own(*loaded.station, clock, (dir.path() / "p.db").string(), db::OpenOptions{.durable = false});
    ASSERT_TRUE(own.engine->preflight().empty());
    constexpr int kRuns = 200;
    double sum_sq = 0;
    int n = 0;
    for (int k = 0; k < kRuns; ++k) {
        const auto id = own.engine->start({{"P1", "P2", "P3"}, "L-PLAN", "MA-100", "planned", "mc", 0, std::nullopt, true, ""});
        ASSERT_TRUE(own.engine->wait_idle(600.0));
        ASSERT_EQ(own.engine->progress().state, daemon::State::completed) << own.engine->progress().reason;
        const auto sweeps = own.store.sweeps_of_run(id);
        for (std::size_t i = 0; i < 3; ++i)
            for (const auto& e : own.store.estimates(sweeps[i].id))
                if (e.estimator == b.judged_by) {
                    ASSERT_TRUE(e.ok);
                    sum_sq += std::pow(*e.misalignment_deg - truth[i], 2);
                    ++n;
                }
    }
    const double scatter = std::sqrt(sum_sq / n);
    std::printf("planned %g deg steps, %d samples a point (%d points): predicted u %.4f deg, measured RMS error %.4f deg "
                "over %d results (ratio %.3f)\n",
                b.step_deg, b.samples_per_point, b.points, b.predicted_u_deg, scatter, n, scatter / b.predicted_u_deg);
    EXPECT_NEAR(scatter / b.predicted_u_deg, 1.0, 0.10);
}
