// Internal to the engine: what a run's analysis stores, from its estimates.
// A pure function of its inputs (no I/O, no clock): the engine reads the
// points and the partner's estimates, this decides, the store commits it all
// in one transaction.
//
// Per device: every method's estimate, then for a reversal pair the device's
// E = (E_lo − E_hi)/2 from the judging method of both sweeps (lo: the 0 or
// 90 deg sweep), and its verdict. Per pair: one fixture offset, the
// generalised least-squares mean of the devices' offsets (E_lo + E_hi)/2
// (their errors share the angle readings' part), with the chi-squared test of
// their agreement (est::pair_fixture_offset). An inconsistent pair is stored
// flagged, never becomes the fixture's offset, and its devices' reversal
// results are flagged "pair_inconsistent" and judge no verdict.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "tiltbench/config/config.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::daemon::results {

// The same device in the partner run: its judging-method estimate.
struct Partner {
    std::int64_t sweep_id = 0;
    int orientation_deg = 0;
    std::optional<double> misalignment_deg, uncertainty_deg;  // unset: that estimate failed
    std::optional<double> dof;                                // its residual degrees of freedom, when it has them
    std::optional<double> angle_uncertainty_deg;              // the part of u from the angle readings, when known
    std::string error;                                        // why, when it failed
};

// A point the engine took again (an outlier of its sweep): both readings, of which the analysis used the second.
// Why a point was taken again (Engine::retake_points): its angle readings
// while it was sampled scattered beyond the profile's vibration_limit_deg (a
// knock), else it was an outlier of its sweep. One rule, from the first reading.
enum class RetakeReason { outlier, vibration };
bool knocked(const db::PointRow& point, double vibration_limit_deg);  // 0: never
RetakeReason retake_reason(const db::PointRow& first, double vibration_limit_deg);
const char* retake_reason_name(RetakeReason r);  // "outlier", "vibration": /metrics labels, the record

struct RetakenPoint {
    RetakeReason reason = RetakeReason::outlier;
    double first_angle_std_deg = 0;
    double target_deg = 0;
    int first_seq = 0, second_seq = 0;
    double first_angle_deg = 0, first_output_v = 0, second_angle_deg = 0, second_output_v = 0;
};

struct Member {
    std::int64_t sweep_id = 0;
    std::string serial;
    int orientation_deg = 0;
    est::ChannelAnalysis analysis;
    std::optional<Partner> partner;
    std::vector<RetakenPoint> retaken;
};

struct Inputs {
    std::vector<Member> members;
    const config::SpecLimit* limit = nullptr;  // null: the run is not judged
    config::Identity inclinometer;             // its certificate's U, k and resolution: type-B terms
    std::string method = "sine_fit";           // whose estimates the verdict (and a reversal) use
    std::int64_t run_id = 0, fixture_id = 0;
    std::optional<std::int64_t> partner_run_id;
    // A single-orientation run on a station that applies the fixture offset:
    // the offset subtracted from every estimate, or why none was.
    std::optional<db::FixtureOffset> applied_offset;
    std::string offset_not_applied;
    // None applied to a single sweep: the offset it still holds, bounded by this (fixture_offset.bound_deg),
    // a rectangular type-B term of its budget.
    std::optional<double> unmeasured_offset_bound_deg;
};

struct Outputs {
    std::vector<db::Store::SweepCompletion> sweeps;
    // Per sweep: the estimate its verdict used (est::judging_estimate: the method, harmonic_fit in its place,
    // or the reversal), and why another than the method, or why none (empty when the method judged as it is).
    std::vector<std::string> judged_by, judging_notes;
    std::optional<db::FixtureOffset> pair_offset;
};

Outputs judge(const Inputs& in);

// The GUM budget of a device's judged result (docs/metrology.md): the fit's
// type-A u, the inclinometer's calibration (a zero error: it cancels in a
// reversal) and resolution, the fixture offset when applied, the part's
// mounting stack-up, a linear fit's nonlinearity term.
struct BudgetInputs {
    double type_a_u_deg = 0;
    std::optional<double> type_a_dof;
    bool reversal = false;
    std::optional<db::FixtureOffset> applied_offset;
    std::optional<double> unmeasured_offset_bound_deg;  // a single sweep with no offset applied
    std::optional<est::Nonlinearity> nonlinearity;      // a linear fit's bias from the 2nd harmonic on this arc
};
nlohmann::json budget_json(const BudgetInputs& b, const Inputs& in, double* expanded_u_deg);

// The stored row of one estimate (the fixture offset not applied).
// With the points taken again, when there were any (each estimate records them and why).
db::EstimateRow estimate_row(const est::Estimate& e, const est::ChannelAnalysis& a, const std::vector<RetakenPoint>& retaken = {});

}  // namespace tiltbench::daemon::results
