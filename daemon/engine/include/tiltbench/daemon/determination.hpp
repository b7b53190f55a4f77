// A device's determination: the judgement of its measurement plan (a single
// sweep, a reversal pair, a two-axis campaign) against its part's limit.
// Pure functions of what they are given (no I/O, no clock): the engine
// gathers a device's evidence from the run it analyses and the records
// before it, `determine` decides, the store keeps the result
// (db::Determination, db/migrations/008_determinations.sql).
//
// The decision rules (ISO/IEC 17025 7.8.6, ILAC-G8:09/2019), for a value v
// with standard uncertainty u, expanded U = k·u, and the limit L on |v|:
//   simple       pass when |v| ≤ L, else fail;
//   guard_band   pass when |v| + U ≤ L, fail when |v| − U > L, and between
//                the two no verdict: the result is within U of the limit.
// A pass states its probability of a false accept under a normal model,
//   PFA = P(|X| > L),  X ~ N(v, u²) = Φ((−L − v)/u) + 1 − Φ((L − v)/u)
// (one-sided, 1 − Φ((L − v)/u), for a magnitude, which is never negative).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "tiltbench/config/config.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/estimators/reversal.hpp"

namespace tiltbench::daemon::determination {

// A retest further than this many combined standard uncertainties from the
// device's previous decided value is put to review: √(u² + u_prev²).
inline constexpr double kRetestSigmas = 3.0;
// A device of an inconsistent pair is a suspect when, without it (and any
// worse one), the others agree; at most this share of a pair's devices.
inline constexpr double kMaxSuspectShare = 0.5;

struct Decision {
    db::DeterminationState state = db::DeterminationState::no_verdict;
    std::string reason;
    std::optional<double> false_accept_probability;  // for a pass
};

// The part's rule ("simple" or "guard_band") applied to v, u, U against L.
Decision decide(double value_deg, double u_deg, double expanded_u_deg, double limit_deg, const std::string& rule,
                bool one_sided = false);
// P(|X| > L) for X ~ N(v, u²), or P(X > L) when one_sided.
double probability_outside(double value_deg, double u_deg, double limit_deg, bool one_sided = false);

// Where each device of an inconsistent reversal pair stands: its
// standardised residual from the pair's common offset f̄,
//     zᵢ = (fᵢ − f̄) / √(uᵢ² − u(f̄)²)      (var(fᵢ − f̄) = Σᵢᵢ − u(f̄)² for the GLS mean),
// and the suspects: the worst device (largest |z|) taken out, again, while
// the rest disagree, up to kMaxSuspectShare of the pair. When the rest then
// agree, only the suspects lose their verdict; when no such few explain it,
// none keeps one (`rest_consistent` false, the worst named).
struct PairStanding {
    std::vector<double> z;
    std::vector<bool> suspect;
    bool rest_consistent = true;      // the pair without its suspects agrees (true too for a consistent pair)
    std::optional<est::PairOffset> rest;  // the offset without the suspects, when there are any
};
PairStanding pair_standing(const std::vector<est::Reversal>& devices);

// One judged result as stored: a single sweep's estimate of the judging
// method, or a pair's reversal, with its budget's combined u, U and k.
struct Evidence {
    std::int64_t sweep_id = 0;          // the sweep holding it
    std::vector<std::int64_t> sweeps;   // the sweeps it is made of, in the order swept
    int orientation_deg = 0;            // single: as swept; a pair: the lower of its two (0 or 90)
    std::string estimator;              // "sine_fit", "reversal", ...
    std::optional<double> value_deg;    // as stored (a single sweep sees E_ψ + f, less the offset applied)
    double u_deg = 0, expanded_u_deg = 0, k = 2;
    std::string error;                  // why there is no value
    bool informative = true;
    bool pair_inconsistent = false;
    bool suspect = false, rest_consistent = true;  // the pair's standing (results::judge stores it)
    std::optional<double> z;
    std::string pair_text;              // the pair's test, for a reason ("chi2 = 41.2 on 7 dof, p = 1e-06")
    std::vector<std::string> suspects;  // the pair's suspects by serial
};

// Everything a device's determination is decided from.
struct Inputs {
    std::int64_t device_id = 0, lot_id = 0, run_id = 0;
    std::string part_number;
    const config::SpecLimit* limit = nullptr;  // null: swept without a verdict
    // This run's result for the device: its sweep alone (no partner), or the
    // pair it completed; for a two-axis plan the other axis's pair too.
    std::optional<Evidence> single, pair, other_pair;
    // A campaign still going: the orientations left to sweep; its id.
    std::vector<int> waiting_deg;
    std::optional<std::int64_t> campaign_id;
    std::vector<std::int64_t> campaign_sweeps;  // the campaign's sweeps of the device so far
    // The device's previous decided determination of the same quantity: a
    // retest far from it is put to review.
    std::optional<db::Determination> previous;
};

// The determination (its id, supersedes and decided time left to the store).
db::Determination determine(const Inputs& in);

// What the part's limit judges, as the store names it.
db::Quantity stored_quantity(config::Quantity q);

// An engineer's answer to a determination in review: accept judges its
// value by the rule, reject leaves it without a verdict (measure again).
// Both supersede it; the note and who answered go in its detail.
db::Determination reviewed(const db::Determination& d, bool accept, const std::string& note, const std::string& who);

// A sweep whose data cannot be analysed (a dead or saturated output, too
// few points): no verdict for its device, never silence: the lot lists it
// unjudged, `why` in its reason. in.single's sweep is the one.
db::Determination unanalysable(const Inputs& in, const std::string& why);

// A pending determination whose plan will not be finished (its campaign
// aborted or failed): no verdict, `why` and "start the plan again" as its
// reason; it supersedes the pending one.
db::Determination abandoned(const db::Determination& pending, const std::string& why);

}  // namespace tiltbench::daemon::determination
