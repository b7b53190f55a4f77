// Planned sweeps: the shortest sweep whose sine_fit u(E) meets a target.
//
// sine_fit reaches the Cramér–Rao bound (efficiency ≈ 1, crb.hpp), so for a
// sweep of N points from A to B in steps Δ, each the mean of m samples of
// noise σ, u(E) ≈ crb(angles, σ/√m). Each point costs the station's time
//     t(point) = t_fixed + m · t_sample
// (t_fixed: moving one step and settling; t_sample: one sample), so the
// sweep takes N · t(point). The planner tries every step of a list and every
// m = 1, 2, 4, … up to max_samples, keeps those that meet the target, and
// returns the fastest (ties: fewer samples, then coarser steps).
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace tiltbench::est {

struct PlanRequest {
    double target_u_deg = 0.1;
    double noise_v = 0.002;  // σ of one sample
    double sensitivity_v_per_g = 0.1;
    double misalignment_deg = 0.0;  // the E expected (the bound barely depends on it)
    double from_deg = -110.0, to_deg = 90.0;
    double point_fixed_s = 3.0;  // moving one step and settling
    double sample_s = 0.02;      // one sample
    std::vector<double> steps_deg = {10, 5, 2, 1, 0.5, 0.2, 0.1};
    int max_samples = 1024;
};

struct PlanCandidate {
    double step_deg = 0;
    int points = 0, samples_per_point = 0;
    double predicted_u_deg = 0, duration_s = 0;
};

struct Plan {
    std::optional<PlanCandidate> best;  // unset: no candidate meets the target
    std::vector<PlanCandidate> fastest_per_step;  // for each step, its fewest samples meeting the target
    std::string error;                  // when the request itself is unusable
};

Plan plan_sweep(const PlanRequest& request);

// The angles of a candidate: from, from + Δ, … up to `to` (and `to` itself).
std::vector<double> plan_angles(double from_deg, double to_deg, double step_deg);

}  // namespace tiltbench::est
