// The engine's last step: a run's estimates, verdicts and (for a reversal
// pair) its fixture offset, from the stored points, committed in one
// transaction (results.hpp decides what; this reads and stores).
#include "tiltbench/daemon/analysis.hpp"
#include <spdlog/spdlog.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "results.hpp"
#include "run.hpp"
#include "tiltbench/estimators/format.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::daemon {

Engine::Step Engine::analyse() {
    set_state(State::analysing);
    Run& run = *run_;
    const auto step = with_retries("the analysis of run " + std::to_string(run.id), [&] { analyse_members(); });
    if (step != Step::done) return step;  // paused: resume analyses what is left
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
            if (j.is_object() && j.contains("residual_dof") && j["residual_dof"].is_number())
                p.dof = j["residual_dof"].get<double>();
            if (j.is_object() && j.contains("angle_uncertainty_deg") && j["angle_uncertainty_deg"].is_number())
                p.angle_uncertainty_deg = j["angle_uncertainty_deg"].get<double>();
        }
    }
    return p;
}

// Idempotent: a repeat after a fault stores the same (the analysis is a pure
// function of the stored points and the partner's stored estimates).
void Engine::analyse_members() {
    Run& run = *run_;
    results::Inputs in;
    in.run_id = run.id;
    in.partner_run_id = run.partner_run;
    in.limit = run.judged ? station_.limit(run.part_number) : nullptr;
    in.inclinometer = station_.inclinometer_identity;
    if (in.limit) in.method = in.limit->estimator;
    std::vector<std::size_t> index;  // members[index[k]] is in.members[k]
    for (std::size_t i = 0; i < run.members.size(); ++i) {
        auto& m = run.members[i];
        if (m.analysed || m.failed) continue;
        const auto pts = store_.points(m.sweep);
        const est::Channel ch = channel_from_points(pts, station_.duts[m.dut].nominal_phase_deg);
        const auto fail_data = [&](const std::string& why) {
            store_.set_status(m.sweep, db::SweepStatus::failed, "the data cannot be analysed: " + why);
            m.failed = true;
        };
        const auto prepared = est::prepare_sweep(ch);
        if (!prepared.sweep) {
            fail_data(prepared.error.message);
            continue;
        }
        results::Member rm;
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
    }
    if (in.members.empty()) return;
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
    const auto out = results::judge(in);
    store_.complete_sweeps(out.sweeps, out.pair_offset);
    if (out.pair_offset && out.pair_offset->consistent == false)
        spdlog::warn("run {}: the reversal pair with run {} is inconsistent (chi2 {:.2f} on {} dof, p {:.3g}): its fixture "
                     "offset is recorded, flagged, and not used",
                     run.id, *run.partner_run, out.pair_offset->chi2.value_or(0), out.pair_offset->dof.value_or(0),
                     out.pair_offset->p_value.value_or(1));
    for (std::size_t i : index) run.members[i].analysed = true;
}

}  // namespace tiltbench::daemon
