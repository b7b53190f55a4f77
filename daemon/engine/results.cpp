#include "results.hpp"

#include <cmath>
#include <nlohmann/json.hpp>

#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/determination.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/budget.hpp"
#include "tiltbench/estimators/reversal.hpp"

namespace tiltbench::daemon::results {

namespace {

// The reversal of one device, or why there is none.
struct DeviceReversal {
    std::optional<est::Reversal> reversal;
    std::optional<double> dof;  // Welch–Satterthwaite of the two sweeps' (u/2 each)
    std::string error;
    int lo_deg = 0, hi_deg = 0;
};

std::optional<double> residual_dof(const est::Estimate& e) {
    if (e.fit && e.fit->residual_dof > 0) return static_cast<double>(e.fit->residual_dof);
    return std::nullopt;
}

DeviceReversal reversal_of(const Member& m, const std::string& method) {
    DeviceReversal out;
    const Partner& p = *m.partner;
    const bool here_lo = m.orientation_deg < p.orientation_deg;
    out.lo_deg = here_lo ? m.orientation_deg : p.orientation_deg;
    out.hi_deg = here_lo ? p.orientation_deg : m.orientation_deg;
    const auto* mine = m.analysis.find(method);
    if (!mine || !mine->ok()) {
        out.error = "no reversal: this sweep's " + method + " failed" + (mine ? ": " + mine->error : std::string());
        return out;
    }
    if (!p.misalignment_deg || !p.uncertainty_deg) {
        out.error = strformat("no reversal: the partner sweep %lld's %s failed", static_cast<long long>(p.sweep_id),
                              method.c_str()) +
                    (p.error.empty() ? "" : ": " + p.error);
        return out;
    }
    const double e_lo = here_lo ? mine->misalignment_deg : *p.misalignment_deg;
    const double u_lo = here_lo ? mine->uncertainty_deg : *p.uncertainty_deg;
    const double e_hi = here_lo ? *p.misalignment_deg : mine->misalignment_deg;
    const double u_hi = here_lo ? *p.uncertainty_deg : mine->uncertainty_deg;
    const double a_mine = mine->fit ? mine->fit->angle_uncertainty_deg.value_or(0.0) : 0.0;
    const double a_partner = p.angle_uncertainty_deg.value_or(0.0);
    out.reversal = est::combine_reversal(e_lo, u_lo, e_hi, u_hi, here_lo ? a_mine : a_partner, here_lo ? a_partner : a_mine);
    const auto mine_dof = residual_dof(*mine);
    if (mine_dof && p.dof) out.dof = est::welch_satterthwaite({{u_lo / 2, here_lo ? mine_dof : p.dof}, {u_hi / 2, here_lo ? p.dof : mine_dof}});
    return out;
}

std::string pair_text(const est::PairOffset& p, std::size_t devices) {
    if (p.dof == 0) return "one device: its offset is untested";
    return strformat("chi2 = %.2f on %d dof, p = %.3g over %zu devices", p.chi2, p.dof, p.p_value, devices);
}

// Subtract the fixture's offset f from an estimate: E' = E − f, u' = √(u² + u_f²).
void apply_offset(db::EstimateRow& r, const db::FixtureOffset& f) {
    if (!r.ok || !r.misalignment_deg) return;
    auto j = nlohmann::json::parse(r.result_json);
    j["unapplied_misalignment_deg"] = *r.misalignment_deg;
    if (r.uncertainty_deg) j["unapplied_uncertainty_deg"] = *r.uncertainty_deg;
    r.misalignment_deg = *r.misalignment_deg - f.offset_deg;
    if (r.uncertainty_deg) r.uncertainty_deg = std::hypot(*r.uncertainty_deg, f.uncertainty_deg);
    r.fixture_offset_id = f.id;
    r.fixture_offset_deg = f.offset_deg;
    r.result_json = json_text(j);
}

db::Verdict judge_value(const config::SpecLimit& limit, const std::string& estimator, const db::EstimateRow* row,
                        const std::string& missing, std::optional<double> expanded_u_deg) {
    db::Verdict v{false, limit.max_abs_misalignment_deg, estimator, std::nullopt, "", limit.verdict_rule, expanded_u_deg};
    if (!row || !row->ok || !row->misalignment_deg) {
        v.reason = missing;
        return v;
    }
    if (row->informative && !*row->informative) {
        v.reason = estimator + " is uninformative on this sweep (its u(E) is no better than a guess over its zone)";
        return v;
    }
    if (row->has_flag("pair_inconsistent")) {
        v.reason = "the reversal pair is inconsistent: sweep the pair again";
        return v;
    }
    v.misalignment_deg = row->misalignment_deg;
    const double e = std::fabs(*row->misalignment_deg);
    if (limit.verdict_rule == "guard_band") {
        // Pass only when the whole 95 % interval is inside the limit (ISO 14253-1's conformance zone).
        const double u = expanded_u_deg.value_or(0.0);
        v.pass = e + u <= limit.max_abs_misalignment_deg;
        if (!v.pass && e <= limit.max_abs_misalignment_deg)
            v.reason = strformat("|E| is inside the limit, |E| + U (U = %.4f deg) is not", u);
    } else {
        v.pass = e <= limit.max_abs_misalignment_deg;
    }
    return v;
}

}  // namespace

nlohmann::json budget_json(const BudgetInputs& b, const Inputs& in, double* expanded_u_deg) {
    std::vector<est::BudgetTerm> terms;
    terms.push_back({b.reversal ? "reversal of two fits (type A)" : "fit (type A)", 'A', b.type_a_u_deg, 1.0, b.type_a_dof,
                     b.type_a_dof ? strformat("residuals, %.0f degrees of freedom", *b.type_a_dof)
                                  : std::string("bootstrap (degrees of freedom taken as infinite)")});
    const auto& inc = in.inclinometer;
    if (inc.calibration_u_deg > 0)
        terms.push_back({"inclinometer calibration", 'B', inc.calibration_u_deg / inc.calibration_k, b.reversal ? 0.0 : 1.0,
                         std::nullopt,
                         strformat("certificate U = %g deg, k = %g%s", inc.calibration_u_deg, inc.calibration_k,
                                   b.reversal ? "; a zero error, the same at both orientations: it cancels in a reversal" : "")});
    // Resolution: a reading's rounding. Where the readings' noise dithers it (a stated noise of at least half a
    // step) the rounding is random from reading to reading and its scatter is in the type-A term; in a reversal
    // what is not random is a shift common to both orientations, and cancels. Else it is a term of its own.
    if (inc.resolution_deg > 0) {
        const bool dithered = inc.noise_deg >= inc.resolution_deg / 2;
        const double c = b.reversal || dithered ? 0.0 : 1.0;
        terms.push_back({"inclinometer resolution", 'B', inc.resolution_deg / std::sqrt(12.0), c, std::nullopt,
                         strformat("resolution %g deg / sqrt(12), rectangular%s", inc.resolution_deg,
                                   dithered ? strformat("; the stated reading noise %g deg dithers it: its scatter is in "
                                                        "the type-A term", inc.noise_deg).c_str()
                                   : b.reversal ? "; in a reversal its random part is in the type-A term and a common "
                                                  "shift cancels"
                                                : "")});
    }
    if (b.applied_offset)
        terms.push_back({"fixture offset (applied)", 'B', b.applied_offset->uncertainty_deg, 1.0, std::nullopt,
                         strformat("reversal pair, runs %lld+%lld", static_cast<long long>(b.applied_offset->partner_run_id.value_or(0)),
                                   static_cast<long long>(b.applied_offset->run_id.value_or(0)))});
    if (b.unmeasured_offset_bound_deg && *b.unmeasured_offset_bound_deg > 0)
        terms.push_back({"fixture offset (unmeasured)", 'B', *b.unmeasured_offset_bound_deg / std::sqrt(3.0), 1.0, std::nullopt,
                         strformat("not subtracted (%s): bound %g deg (fixture_offset.bound_deg) / sqrt(3), rectangular; "
                                   "a consistent reversal pair measures it",
                                   in.offset_not_applied.empty() ? "none measured" : in.offset_not_applied.c_str(),
                                   *b.unmeasured_offset_bound_deg)});
    if (b.nonlinearity && b.nonlinearity->term_deg > 0) terms.push_back(nonlinearity_term(*b.nonlinearity));
    if (in.limit && in.limit->stackup_rss_deg)
        terms.push_back({"mounting stack-up", 'B', *in.limit->stackup_rss_deg / std::sqrt(3.0), 1.0, std::nullopt,
                         strformat("the part's layers, RSS %.4f deg / sqrt(3), rectangular", *in.limit->stackup_rss_deg)});
    const auto budget = est::combine_budget(std::move(terms));
    if (expanded_u_deg) *expanded_u_deg = budget.expanded_u_deg;
    return daemon::budget_json(budget);
}

bool knocked(const db::PointRow& point, double vibration_limit_deg) {
    return vibration_limit_deg > 0 && point.angle_std_deg > vibration_limit_deg;
}

RetakeReason retake_reason(const db::PointRow& first, double vibration_limit_deg) {
    return knocked(first, vibration_limit_deg) ? RetakeReason::vibration : RetakeReason::outlier;
}

const char* retake_reason_name(RetakeReason r) { return r == RetakeReason::vibration ? "vibration" : "outlier"; }

db::EstimateRow estimate_row(const est::Estimate& e, const est::ChannelAnalysis& a, const std::vector<RetakenPoint>& retaken) {
    db::EstimateRow r;
    r.estimator = e.estimator;
    r.ok = e.ok();
    if (e.ok()) r.misalignment_deg = e.misalignment_deg;
    if (e.ok() && std::isfinite(e.uncertainty_deg)) r.uncertainty_deg = e.uncertainty_deg;
    if (e.ok() && e.offset_v && std::isfinite(*e.offset_v)) r.offset_v = e.offset_v;
    if (e.ok() && e.sensitivity_v_per_g && std::isfinite(*e.sensitivity_v_per_g)) r.sensitivity_v_per_g = e.sensitivity_v_per_g;
    if (e.ok()) r.informative = e.informative();
    if (e.ok() && !e.informative()) r.flags = "uninformative";
    auto j = estimate_json(e);
    j["noise_v"] = a.noise_v;
    j["crb_deg"] = a.crb.crb_deg;
    if (!a.outliers.empty()) j["outliers"] = outliers_json(a.outliers);
    if (!retaken.empty()) {
        nlohmann::json rows = nlohmann::json::array();
        for (const auto& p : retaken) {
            const bool knock = p.reason == RetakeReason::vibration;
            rows.push_back(
                {{"target_deg", p.target_deg},
                 {"first", {{"seq", p.first_seq}, {"angle_deg", p.first_angle_deg}, {"output_v", p.first_output_v}}},
                 {"second", {{"seq", p.second_seq}, {"angle_deg", p.second_angle_deg}, {"output_v", p.second_output_v}}},
                 {"cause", retake_reason_name(p.reason)},
                 {"reason", knock ? strformat("vibration: its angle readings scattered by %.3f deg while it was sampled, "
                                              "beyond the profile's vibration_limit_deg: taken again once, settled afresh; "
                                              "the second reading is used",
                                              p.first_angle_std_deg)
                                  : std::string("an outlier of its sweep (studentised residual beyond the threshold): taken "
                                                "again once, settled afresh; the second reading is used")}});
            j["notes"].push_back(
                knock ? strformat("the point at %+.2f deg was taken again (vibration: its angle readings scattered by %.3f "
                                  "deg); the second reading is used, both are in the record",
                                  p.target_deg, p.first_angle_std_deg)
                      : strformat("the point at %+.2f deg was taken again (an outlier: %.5f V, then %.5f V); the second "
                                  "reading is used, both are in the record",
                                  p.target_deg, p.first_output_v, p.second_output_v));
        }
        j["retaken"] = rows;
    }
    r.result_json = json_text(j);
    return r;
}

namespace {

// The reversal estimate of member i from its pair of sweeps, with the pair's
// offset test and, when the pair disagrees, where the device stands in it.
db::EstimateRow reversal_row(const Inputs& in, std::size_t i, const std::vector<DeviceReversal>& revs,
                             const std::optional<est::PairOffset>& pair, const determination::PairStanding& standing,
                             const std::vector<std::size_t>& offset_of, const std::vector<est::Reversal>& offsets) {
    const Member& m = in.members[i];
    const auto& r = revs[i];
    db::EstimateRow row;
    row.estimator = est::kReversal;
    nlohmann::json j = {{"of", in.method},
                        {"partner_sweep_id", m.partner->sweep_id},
                        {"orientations_deg", {r.lo_deg, r.hi_deg}}};
    if (r.reversal) {
        row.ok = true;
        row.misalignment_deg = r.reversal->device_misalignment_deg;
        row.uncertainty_deg = r.reversal->device_uncertainty_deg;
        row.informative = true;
        j["ok"] = true;
        j["misalignment_deg"] = r.reversal->device_misalignment_deg;
        j["uncertainty_deg"] = r.reversal->device_uncertainty_deg;
        j["device_fixture_offset_deg"] = r.reversal->fixture_offset_deg;
        j["device_fixture_uncertainty_deg"] = r.reversal->fixture_uncertainty_deg;
        j["device_fixture_shared_u_deg"] = r.reversal->fixture_shared_u_deg;
        j["pair"] = {{"fixture_offset_deg", pair->fixture_offset_deg},
                     {"fixture_uncertainty_deg", pair->fixture_uncertainty_deg},
                     {"shared_u_deg", pair->shared_u_deg},
                     {"devices", offsets.size()},
                     {"chi2", pair->chi2},
                     {"dof", pair->dof},
                     {"p_value", pair->p_value},
                     {"consistent", pair->consistent}};
        std::vector<std::string> notes;
        if (!pair->consistent) {
            // Where this device stands in the pair (determination::pair_standing): its z, whether it is a suspect.
            const std::size_t k = offset_of[i];
            nlohmann::json suspects = nlohmann::json::array();
            for (std::size_t o = 0; o < in.members.size(); ++o)
                if (revs[o].reversal && standing.suspect[offset_of[o]]) suspects.push_back(in.members[o].serial);
            j["pair_standing"] = {{"z", standing.z[k]},
                                  {"suspect", static_cast<bool>(standing.suspect[k])},
                                  {"rest_consistent", standing.rest_consistent},
                                  {"suspects", suspects},
                                  {"test", pair_text(*pair, offsets.size())}};
            if (standing.rest)
                j["pair_standing"]["without_suspects"] = {{"fixture_offset_deg", standing.rest->fixture_offset_deg},
                                                          {"chi2", standing.rest->chi2},
                                                          {"dof", standing.rest->dof},
                                                          {"p_value", standing.rest->p_value}};
            row.flags = "pair_inconsistent";
            notes.push_back("the pair's devices disagree on the fixture offset (" + pair_text(*pair, offsets.size()) +
                            "): a device was mis-mounted or moved between the runs; this result judges no "
                            "verdict and the offset is not the fixture's");
        } else {
            notes.push_back("pair consistent (" + pair_text(*pair, offsets.size()) + ")");
        }
        j["notes"] = notes;
    } else {
        row.ok = false;
        j["ok"] = false;
        j["error"] = r.error;
    }
    row.result_json = json_text(j);
    return row;
}

}  // namespace

Outputs judge(const Inputs& in) {
    Outputs out;
    // Every device's reversal first: the pair's offset judges them all.
    std::vector<DeviceReversal> revs(in.members.size());
    std::vector<est::Reversal> offsets;
    for (std::size_t i = 0; i < in.members.size(); ++i) {
        if (!in.members[i].partner) continue;
        revs[i] = reversal_of(in.members[i], in.method);
        if (revs[i].reversal) offsets.push_back(*revs[i].reversal);
    }
    std::optional<est::PairOffset> pair;
    determination::PairStanding standing;
    std::vector<std::size_t> offset_of(in.members.size(), 0);  // members[i]'s index in offsets
    for (std::size_t i = 0, k = 0; i < in.members.size(); ++i)
        if (revs[i].reversal) offset_of[i] = k++;
    if (!offsets.empty()) {
        pair = est::pair_fixture_offset(offsets);
        standing = determination::pair_standing(offsets);
        db::FixtureOffset f;
        f.fixture_id = in.fixture_id;
        f.offset_deg = pair->fixture_offset_deg;
        f.uncertainty_deg = pair->fixture_uncertainty_deg;
        f.run_id = in.run_id;
        f.partner_run_id = in.partner_run_id;
        f.devices = static_cast<int>(offsets.size());
        if (pair->dof > 0) {
            f.chi2 = pair->chi2;
            f.dof = pair->dof;
            f.p_value = pair->p_value;
            f.consistent = pair->consistent;  // one device: untested (NULL)
        }
        out.pair_offset = f;
    }
    const bool paired = in.partner_run_id.has_value();
    for (std::size_t i = 0; i < in.members.size(); ++i) {
        const Member& m = in.members[i];
        db::Store::SweepCompletion c;
        c.sweep_id = m.sweep_id;
        for (const auto& e : m.analysis.estimates) {
            c.estimates.push_back(estimate_row(e, m.analysis, m.retaken));
            if (!paired && in.applied_offset) apply_offset(c.estimates.back(), *in.applied_offset);
            if (!paired && !in.applied_offset && !in.offset_not_applied.empty()) {
                auto j = nlohmann::json::parse(c.estimates.back().result_json);
                j["fixture_offset_not_applied"] = in.offset_not_applied;
                c.estimates.back().result_json = json_text(j);
            }
        }
        if (m.partner) c.estimates.push_back(reversal_row(in, i, revs, pair, standing, offset_of, offsets));
        // The judged result: its budget goes with it, and a guard band uses its U.
        const auto judging = m.partner ? est::Judging{} : est::judging_estimate(m.analysis, in.method);
        const std::string judged_name = m.partner ? std::string(est::kReversal)
                                        : judging.estimate ? judging.estimate->estimator : in.method;
        db::EstimateRow* judged = nullptr;
        if (m.partner || judging.estimate)
            for (auto& r : c.estimates)
                if (r.estimator == judged_name) judged = &r;
        std::optional<double> expanded;
        if (judged && judged->ok && judged->uncertainty_deg) {
            BudgetInputs b;
            b.reversal = m.partner.has_value();
            if (b.reversal) {
                b.type_a_u_deg = *judged->uncertainty_deg;
                b.type_a_dof = revs[i].dof;
            } else {
                const auto* e = judging.estimate;
                b.type_a_u_deg = e->uncertainty_deg;
                b.type_a_dof = residual_dof(*e);
                b.nonlinearity = e->nonlinearity;
                if (judged->fixture_offset_id) b.applied_offset = in.applied_offset;
                else b.unmeasured_offset_bound_deg = in.unmeasured_offset_bound_deg;
            }
            double u = 0;
            auto j = nlohmann::json::parse(judged->result_json);
            j["budget"] = budget_json(b, in, &u);
            if (!judging.note.empty()) j["judged_in_place_of"] = {{"estimator", in.method}, {"why", judging.note}};
            judged->result_json = json_text(j);
            expanded = u;
        }
        if (in.limit) {
            if (m.partner) {
                c.verdict = judge_value(*in.limit, est::kReversal, judged, revs[i].error, expanded);
            } else if (!judging.estimate) {
                c.verdict = judge_value(*in.limit, in.method, nullptr,
                                        judging.note.empty() ? in.method + " did not run" : judging.note, expanded);
            } else {
                const auto* e = m.analysis.find(judged_name);
                c.verdict = judge_value(*in.limit, judged_name, judged,
                                        judged_name + (e ? " failed: " + e->error : std::string(" did not run")), expanded);
            }
        }
        out.judged_by.push_back(judged_name);
        out.judging_notes.push_back(judging.note);
        out.sweeps.push_back(std::move(c));
    }
    return out;
}

}  // namespace tiltbench::daemon::results
