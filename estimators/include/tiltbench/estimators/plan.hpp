// Planned sweeps: the shortest sweep whose sine_fit u(E) meets a target.
//
// sine_fit reaches the Cramér–Rao bound (efficiency ≈ 1, crb.hpp), so for a
// sweep of N points from A to B in steps Δ, each the mean of m samples of
// noise σ, u(E) ≈ crb(angles, σ/√m). Each point costs the station's time
//     t(point) = t_fixed + m · t_sample
// (t_fixed: moving one step and settling; t_sample: one sample), so the
// sweep takes N · t(point). The planner tries every step of a list and every
// m = 1, 2, 4, … up to max_samples, keeps those that meet the target, and
// returns the fastest (ties: fewer samples, then coarser steps). On an arc
// where a 2nd harmonic would bias sine_fit by more than its u (ArcDesign),
// the part is judged by harmonic_fit: the plan predicts that u, and offers
// the symmetric -180..0 deg sweep beside it.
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
    std::string judged_by = "sine_fit";  // harmonic_fit where the arc lets a 2nd harmonic bias sine_fit (ArcDesign)
};

// What an arc's design makes of a 2nd-order nonlinearity (docs/metrology.md,
// "Nonlinearity"), for unweighted points of unit noise: sine_fit's u(E)
// (the bound) and harmonic_fit's, sine_fit's bias per unit K2 (g) and the u
// of the fitted K2. The nonlinearity term's part from u(K2) is |g| u(K2),
// and like u(E) it scales with the noise: their ratio is the arc's alone.
// Above 1, sine_fit's term exceeds its u whatever the noise and the device,
// and a part judged by sine_fit is judged by harmonic_fit instead.
struct ArcDesign {
    double sine_u_deg = 0, harmonic_u_deg = 0;  // per unit noise, V
    double k2_sensitivity_deg_per_k2 = 0;
    double k2_u_per_g = 0;                      // per unit noise
    double nonlinearity_ratio = 0;              // |g| u(K2) / sine u(E)
    bool ok = false;                            // the arc separates the harmonics
};
ArcDesign arc_design(const std::vector<double>& angles_deg, double sensitivity_v_per_g, double misalignment_deg);

struct Plan {
    std::optional<PlanCandidate> best;  // unset: no candidate meets the target
    // The requested arc's design (of the best candidate's step, else the finest), and, when it makes sine_fit give
    // way to harmonic_fit, the fastest sweep symmetric about -90 deg (-180..0) that meets the target with sine_fit.
    ArcDesign design;
    std::optional<PlanCandidate> symmetric;
    std::vector<PlanCandidate> fastest_per_step;  // for each step, its fewest samples meeting the target
    std::string error;                  // when the request itself is unusable
};

Plan plan_sweep(const PlanRequest& request);

// The angles of a candidate: from, from + Δ, … up to `to` (and `to` itself).
std::vector<double> plan_angles(double from_deg, double to_deg, double step_deg);

}  // namespace tiltbench::est
