// The engine's last step: a run's estimates, verdicts and (for a reversal
// pair) its fixture offset, from the stored points, committed in one
// transaction (results.hpp decides what; this reads and stores).
#include "tiltbench/daemon/analysis.hpp"
#include <spdlog/spdlog.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "results.hpp"
#include "tiltbench/daemon/determination.hpp"
#include "gravity.hpp"
#include "run.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::daemon {

namespace {

// A stored judged estimate (a sweep's judging method, or a pair's reversal) as evidence: its value, the
// budget's combined u, U and k, and for a pair where it stands (results::judge's "pair_standing").
determination::Evidence evidence_of(const db::EstimateRow* r, const std::string& name, const db::SweepRow& sweep) {
    determination::Evidence e;
    e.sweep_id = sweep.id;
    e.sweeps = {sweep.id};
    if (sweep.partner_sweep_id) e.sweeps = {*sweep.partner_sweep_id, sweep.id};
    e.orientation_deg = sweep.orientation_deg;
    e.estimator = name;
    if (!r) {
        e.error = name + " did not run";
        return e;
    }
    const auto j = nlohmann::json::parse(r->result_json, nullptr, false);
    const auto num = [](const nlohmann::json& o, const char* k) -> std::optional<double> {
        if (o.is_object() && o.contains(k) && o[k].is_number()) return o[k].get<double>();
        return std::nullopt;
    };
    if (r->ok && r->misalignment_deg) e.value_deg = r->misalignment_deg;
    else e.error = name + " failed" + (j.is_object() && j.contains("error") && j["error"].is_string() ? ": " + j["error"].get<std::string>() : "");
    e.informative = r->informative.value_or(true);
    e.pair_inconsistent = r->has_flag("pair_inconsistent");
    if (j.is_object() && j.contains("orientations_deg") && j["orientations_deg"].is_array() && !j["orientations_deg"].empty())
        e.orientation_deg = j["orientations_deg"][0].get<int>();
    const nlohmann::json budget = j.is_object() && j.contains("budget") ? j["budget"] : nlohmann::json();
    e.u_deg = num(budget, "combined_u_deg").value_or(r->uncertainty_deg.value_or(0.0));
    e.k = num(budget, "coverage_factor").value_or(2.0);
    e.expanded_u_deg = num(budget, "expanded_u_deg").value_or(e.k * e.u_deg);
    if (j.is_object() && j.contains("pair_standing")) {
        const auto& p = j["pair_standing"];
        e.z = num(p, "z");
        e.suspect = p.value("suspect", false);
        e.rest_consistent = p.value("rest_consistent", false);
        e.pair_text = p.value("test", "");
        for (const auto& s : p.value("suspects", nlohmann::json::array()))
            if (s.is_string()) e.suspects.push_back(s.get<std::string>());
    }
    return e;
}

const db::EstimateRow* find_row(const std::vector<db::EstimateRow>& rows, const std::string& name) {
    for (const auto& r : rows)
        if (r.estimator == name) return &r;
    return nullptr;
}

}  // namespace

// Each analysed device's determination (determination.hpp): this run's evidence, and what its plan
// needs from before (a campaign's other pair, the lot's other-axis pair, the previous decided value).
std::vector<db::Determination> Engine::determinations_of(const results::Outputs& judged) {
    const Run& run = *run_;
    std::vector<db::Determination> out;
    const auto* limit = run.judged ? station_.limit(run.part_number) : nullptr;
    const auto& camp = run.campaign;
    std::vector<int> waiting;
    if (camp)
        for (std::size_t k = static_cast<std::size_t>(camp->step) + 1; k < camp->orientations_deg.size(); ++k)
            waiting.push_back(camp->orientations_deg[k]);
    const auto campaign_id = camp ? (camp->campaign_id ? camp->campaign_id : store_.campaign_of_run(run.id)) : std::nullopt;
    for (std::size_t k = 0; k < judged.sweeps.size(); ++k) {
        const auto& c = judged.sweeps[k];
        const auto sweep = store_.sweep(c.sweep_id);
        if (sweep.lot.empty()) continue;  // a run of schema 3 without a lot: no lot to judge it in
        determination::Inputs in;
        in.device_id = sweep.device_id;
        in.lot_id = store_.lot_id(sweep.lot);
        in.run_id = run.id;
        in.part_number = run.part_number;
        in.limit = limit;
        in.waiting_deg = waiting;
        in.campaign_id = campaign_id;
        const bool paired = sweep.partner_sweep_id.has_value();
        const std::string& by = judged.judged_by[k];
        auto here = evidence_of(find_row(c.estimates, by), by, sweep);
        if (!here.value_deg && !judged.judging_notes[k].empty()) here.error = judged.judging_notes[k];
        (paired ? in.pair : in.single) = here;
        // The other axis's pair: a campaign's own (its earlier runs), else, for a two-axis part, the lot's latest.
        const auto other_axis = [&](const db::SweepRow& s) {
            return s.partner_sweep_id && s.status == db::SweepStatus::completed && s.orientation_deg % 180 != sweep.orientation_deg % 180;
        };
        if (camp) {
            for (auto r : camp->earlier_runs)
                for (const auto& s : store_.sweeps_of_run(r)) {
                    if (s.device_id != sweep.device_id) continue;
                    in.campaign_sweeps.push_back(s.id);
                    if (paired && other_axis(s)) in.other_pair = evidence_of(find_row(store_.estimates(s.id), est::kReversal), est::kReversal, s);
                }
            in.campaign_sweeps.push_back(sweep.id);
        } else if (paired && limit && limit->plan == config::Plan::two_axis) {
            for (const auto& r : store_.device_reversals(sweep.serial)) {
                const auto s = store_.sweep(r.sweep_id);
                if (s.lot != sweep.lot || !other_axis(s)) continue;
                in.other_pair = evidence_of(find_row(store_.estimates(s.id), est::kReversal), est::kReversal, s);
                break;  // newest first
            }
        }
        auto d = determination::determine(in);
        if (db::decided(d.state) && d.value_deg) {  // a retest far from the device's history is put to review
            if (const auto prev = store_.latest_decided(sweep.device_id, d.quantity)) {
                in.previous = prev;
                d = determination::determine(in);
            }
        }
        out.push_back(std::move(d));
    }
    return out;
}

// The no-verdict determination of a sweep whose data cannot be analysed (none for a run of schema 3 without a lot).
std::optional<db::Determination> Engine::unanalysable_determination(std::int64_t sweep_id, const results::Inputs& run_in,
                                                                    const std::string& why) {
    const auto sweep = store_.sweep(sweep_id);
    if (sweep.lot.empty()) return std::nullopt;
    determination::Inputs in;
    in.device_id = sweep.device_id;
    in.lot_id = store_.lot_id(sweep.lot);
    in.run_id = run_->id;
    in.part_number = run_->part_number;
    in.limit = run_in.limit;
    determination::Evidence e;
    e.sweep_id = sweep_id;
    e.sweeps = {sweep_id};
    e.orientation_deg = sweep.orientation_deg;
    e.estimator = run_in.method.empty() ? std::string(est::kSineFit) : run_in.method;
    e.error = why;
    in.single = e;
    return determination::unanalysable(in, why);
}

Engine::Step Engine::analyse() {
    set_state(State::analysing);
    Run& run = *run_;
    std::string inconsistent;
    const auto step =
        with_retries("the analysis of run " + std::to_string(run.id), [&] { inconsistent = analyse_members(); });
    if (step != Step::done) return step;  // paused: resume analyses what is left
    if (!inconsistent.empty()) {
        run.gravity_resumed = true;  // the operator has the numbers: a resume stores the analysis as measured
        spdlog::warn("run {}: gravity consistency: {}", run.id, inconsistent);
        set_state(State::paused, "gravity consistency: " + inconsistent +
                                     "; resume stores the analysis as measured, abort discards the run");
        return Step::halted;
    }
    bool any_failed = false;
    for (const auto& m : run.members) any_failed = any_failed || m.failed;
    set_state(any_failed ? State::failed : State::completed, any_failed ? "a sweep could not be analysed" : "");
    return Step::done;
}

// The judging method of a sweep in the partner run, as stored.
results::Partner Engine::partner_estimate(std::int64_t partner_sweep, const std::string& method) {
    results::Partner p;
    p.sweep_id = partner_sweep;
    p.orientation_deg = store_.sweep(partner_sweep).orientation_deg;
    p.error = method + " is not stored";
    for (const auto& r : store_.estimates(partner_sweep)) {
        if (r.estimator != method) continue;
        p.error = r.ok ? "" : "it failed";
        if (r.ok && r.misalignment_deg && r.uncertainty_deg) {
            p.misalignment_deg = r.misalignment_deg;
            p.uncertainty_deg = r.uncertainty_deg;
            const auto j = nlohmann::json::parse(r.result_json, nullptr, false);
            // A pair measures the offset: its first run's estimate as measured, before any fixture offset was
            // subtracted from it (that run did not know it would be paired).
            if (j.is_object() && j.contains("unapplied_misalignment_deg") && j["unapplied_misalignment_deg"].is_number()) {
                p.misalignment_deg = j["unapplied_misalignment_deg"].get<double>();
                if (j.contains("unapplied_uncertainty_deg") && j["unapplied_uncertainty_deg"].is_number())
                    p.uncertainty_deg = j["unapplied_uncertainty_deg"].get<double>();
            }
            if (j.is_object() && j.contains("residual_dof") && j["residual_dof"].is_number())
                p.dof = j["residual_dof"].get<double>();
            if (j.is_object() && j.contains("angle_uncertainty_deg") && j["angle_uncertainty_deg"].is_number())
                p.angle_uncertainty_deg = j["angle_uncertainty_deg"].get<double>();
        }
    }
    return p;
}

// The run's profile's vibration limit; 0 (never) for a profile no longer in the config.
double Engine::vibration_limit_deg(const std::string& profile_name) const {
    const auto* p = station_.profile(profile_name);
    return p ? p->settle.vibration_limit_deg : 0.0;
}

// Idempotent: a repeat after a fault stores the same (the analysis is a pure
// function of the stored points and the partner's stored estimates).
std::string Engine::analyse_members() {
    Run& run = *run_;
    results::Inputs in;
    in.run_id = run.id;
    in.partner_run_id = run.partner_run;
    in.limit = run.judged ? station_.limit(run.part_number) : nullptr;
    in.inclinometer = station_.inclinometer_identity;
    if (in.limit) in.method = in.limit->estimator;
    std::vector<std::size_t> index;  // members[index[k]] is in.members[k]
    std::vector<est::Sweep> swept;   // in.members[k]'s sweep, as analysed
    for (std::size_t i = 0; i < run.members.size(); ++i) {
        auto& m = run.members[i];
        if (m.analysed || m.failed) continue;
        const auto pts = store_.points(m.sweep);
        const est::Channel ch = channel_from_points(pts, station_.duts[m.dut].nominal_phase_deg, station_.inclinometer_identity.noise_deg);
        const auto fail_data = [&](const std::string& why) {
            store_.set_status(m.sweep, db::SweepStatus::failed, "the data cannot be analysed: " + why);
            if (auto d = unanalysable_determination(m.sweep, in, why)) store_.add_determination(*d);
            m.failed = true;
        };
        const auto prepared = est::prepare_sweep(ch);
        if (!prepared.sweep) {
            fail_data(prepared.error.message);
            continue;
        }
        results::Member rm;
        for (const auto& r : retaken_points(pts)) {
            const auto &a = pts[r.first], &b = pts[r.second];
            rm.retaken.push_back({results::retake_reason(a, vibration_limit_deg(run.profile_name)), a.angle_std_deg, a.target_deg, a.seq, b.seq,
                                  a.angle_deg, a.output_v, b.angle_deg, b.output_v});
        }
        try {
            rm.analysis = est::analyze_channel(*prepared.sweep);
        } catch (const std::exception& e) {  // pure and deterministic: a retry would fail the same
            fail_data(std::string("the analysis threw: ") + e.what());
            continue;
        }
        if (rm.analysis.input_error) {
            fail_data(rm.analysis.input_error->message);
            continue;
        }
        const auto here = store_.sweep(m.sweep);
        rm.sweep_id = m.sweep;
        rm.serial = m.serial;
        rm.orientation_deg = here.orientation_deg;
        if (run.partner_run && here.partner_sweep_id) rm.partner = partner_estimate(*here.partner_sweep_id, in.method);
        in.members.push_back(std::move(rm));
        index.push_back(i);
        swept.push_back(*prepared.sweep);
    }
    if (in.members.empty()) return "";
    if (!run.gravity_resumed)
        if (auto why = gravity_inconsistency(in, swept); !why.empty()) return why;
    // The fixture matters only to a pair (it measures its offset) or when its offset is applied.
    if (run.partner_run || station_.fixture_offset.apply)
        in.fixture_id = store_.ensure_fixture(store_.ensure_station(station_.name), station_.fixture_name);
    if (!run.partner_run && station_.fixture_offset.apply) {
        const auto f = store_.current_fixture_offset(in.fixture_id);
        if (!f)
            in.offset_not_applied = "fixture " + station_.fixture_name + " has no offset measured by a consistent reversal pair";
        else if (f->age_days > station_.fixture_offset.max_age_days)
            in.offset_not_applied = strformat("fixture %s's offset is %.1f days old, more than the %.1f days allowed "
                                                   "(fixture_offset.max_age_days): measure it again with a reversal pair",
                                                   station_.fixture_name.c_str(), f->age_days,
                                                   station_.fixture_offset.max_age_days);
        else
            in.applied_offset = f;
        if (!in.offset_not_applied.empty()) spdlog::warn("run {}: fixture offset not applied: {}", run.id, in.offset_not_applied);
    }
    if (!run.partner_run && !station_.fixture_offset.apply) in.offset_not_applied = "fixture_offset.apply is off";
    if (!run.partner_run && !in.applied_offset) in.unmeasured_offset_bound_deg = station_.fixture_offset.bound_deg;
    const auto out = results::judge(in);
    store_.complete_sweeps(out.sweeps, out.pair_offset, "", determinations_of(out));
    if (out.pair_offset && out.pair_offset->consistent == false)
        spdlog::warn("run {}: the reversal pair with run {} is inconsistent (chi2 {:.2f} on {} dof, p {:.3g}): its fixture "
                     "offset is recorded, flagged, and not used",
                     run.id, *run.partner_run, out.pair_offset->chi2.value_or(0), out.pair_offset->dof.value_or(0),
                     out.pair_offset->p_value.value_or(1));
    for (std::size_t i : index) run.members[i].analysed = true;
    return "";
}

// Each member's sweep against gravity (gravity.hpp): its B against its latest
// previous determination's, and the inclinometer at its two flips. "" when all
// are consistent; else every inconsistency, joined.
std::string Engine::gravity_inconsistency(const results::Inputs& in, const std::vector<est::Sweep>& swept) {
    const Run& run = *run_;
    std::string all;
    const auto add = [&](const std::string& why) {
        if (!why.empty()) all += (all.empty() ? "" : "; ") + why;
    };
    for (std::size_t k = 0; k < in.members.size(); ++k) {
        const auto& m = in.members[k];
        for (const auto& d : store_.device_determinations(m.serial, 20)) {
            if (d.run_id == run.id || d.run_id == 0 || d.sweep_id == 0) continue;
            const auto ref = gravity::reference_from(store_.estimates(d.sweep_id), d.run_id);
            if (!ref.sine && !ref.harmonic) continue;  // it measured no B (a dead output, say)
            add(gravity::sensitivity_check(m.serial, m.analysis, ref, station_.gravity_check));
            break;  // the latest previous one that measured B
        }
        add(gravity::flip_check(m.serial, swept[k], station_.inclinometer_identity, station_.gravity_check));
    }
    return all;
}

}  // namespace tiltbench::daemon
