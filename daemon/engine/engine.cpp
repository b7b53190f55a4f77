#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/db/run_state.hpp"
#include "tiltbench/daemon/log.hpp"

#include "tiltbench/daemon/build_info.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>

#include "calls.hpp"
#include "results.hpp"
#include "run.hpp"
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/prompt.hpp"
#include "tiltbench/drivers/settle.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/reversal.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::daemon {

using namespace calls;

Engine::Engine(const config::Station& station, Bench& bench, db::Store& store, drv::Clock& clock, std::string version)
    : station_(station), bench_(bench), store_(store), clock_(clock), version_(std::move(version)) {
    thread_ = std::thread([this] { thread_main(); });
}

Engine::~Engine() { shutdown(); }

std::string Engine::close_for_reload() {
    core::Lock calls(calls_mu_);  // after any start in flight: its run is then the engine's
    core::Lock lock(mu_);
    if (active(progress_.state)) return "run " + std::to_string(progress_.run_id) + " is " + to_string(progress_.state);
    if (work_) return "a run is starting";
    closed_ = true;
    return {};
}

void Engine::reopen() {
    core::Lock lock(mu_);
    closed_ = false;
}

void Engine::on_progress(std::function<void(const Progress&)> f) {
    core::Lock lock(mu_);
    listener_ = std::move(f);
}

EngineMetrics Engine::metrics() const {
    core::Lock lock(mu_);
    return metrics_;
}

State Engine::state() const {
    core::Lock lock(mu_);
    return starting() ? State::preflight : progress_.state;
}

std::string Engine::busy_reason() const {
    core::Lock lock(mu_);
    if (active(progress_.state)) return "run " + std::to_string(progress_.run_id) + " is " + to_string(progress_.state);
    if (work_) return "a run is starting";
    return {};
}

Progress Engine::progress() const {
    core::Lock lock(mu_);
    Progress p = progress_;
    if (starting()) {
        p = Progress{};
        p.state = State::preflight;
        p.run_id = starting_run_;
    }
    p.now_s = clock_.now_s();
    return p;
}

void Engine::beat() {
    heartbeat_s_ = std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void Engine::publish() {
    beat();
    std::function<void(const Progress&)> f;
    Progress p;
    {
        core::Lock lock(mu_);
        f = listener_;
        p = progress_;
        p.now_s = clock_.now_s();
    }
    // A listener that throws (the REST layer's event queue) does not stop the run.
    if (f) {
        try {
            f(p);
        } catch (const std::exception& e) {
            spdlog::error("run {}: a progress listener failed: {}", p.run_id, e.what());
        } catch (...) {
            spdlog::error("run {}: a progress listener failed", p.run_id);
        }
    }
    cv_.notify_all();
}

void Engine::set_state(State s, const std::string& reason) {
    std::int64_t run = 0;
    {
        core::Lock lock(mu_);
        if (ended(s) && progress_.state != s)
            ++metrics_.runs_ended[to_string(s)];
        progress_.state = s;
        if (!reason.empty() || !active(s)) progress_.reason = reason;
        run = progress_.run_id;
    }
    const log::Scope scope({run, "", to_string(s)});
    switch (s) {
        case State::paused: spdlog::warn("run {} paused: {}", run, reason); break;
        case State::failed: spdlog::error("run {} failed: {}", run, reason); break;
        case State::aborted: spdlog::info("run {} aborted: {}", run, reason); break;
        case State::aborting: spdlog::error("run {} aborting: {}", run, reason); break;
        case State::completed: spdlog::info("run {} completed", run); break;
        default: break;
    }
    publish();
}

std::vector<std::string> Engine::preflight() {
    std::vector<std::string> errors;
    std::vector<drv::Device*> devices = {bench_.fixture.get(), bench_.inclinometer.get(), bench_.accelerometer.get()};
    if (station_.environment.is_object()) devices.push_back(bench_.environment.get());  // configured: it must answer too
    for (drv::Device* d : devices) {
        if (!d) {
            errors.push_back("a device of the bench was not built");
            continue;
        }
        try {
            on(*d, [&] { d->open(drv::Io::within(clock_, kOpenTimeoutS)); });
        } catch (const drv::DriverError& e) {
            errors.push_back(e.what());
        }
    }
    return errors;
}

// Give a prepared run to the engine thread.
std::int64_t Engine::hand_over(std::unique_ptr<Run> run) {
    const auto id = run->id;
    {
        core::Lock lock(mu_);
        starting_run_ = 0;
        progress_ = Progress{};
        progress_.state = State::preflight;
        progress_.run_id = id;
        progress_.sweep_ids = run->sweep_ids();
        for (const auto& m : run->members) progress_.devices.push_back(m.serial);
        progress_.profile = run->profile_name;
        progress_.points_total = run->points_total;
        progress_.point = run->next_seq;
        progress_.started_s = clock_.now_s();
        run_ = std::move(run);
        pause_requested_ = abort_requested_ = false;
        cancel_ = drv::CancelToken{};
        work_ = true;
    }
    publish();
    return id;
}

namespace {

// What the run records of an instrument: the config's identity, the model
// from the driver when the config names none.
db::Instrument instrument(const config::Identity& id, const drv::Device* d) {
    db::Instrument out{id.model, id.serial, id.calibration_due};
    if (out.model.empty() && d) {
        const auto info = d->describe();
        out.model = info.make.empty() ? info.model : info.make + " " + info.model;
    }
    return out;
}

}  // namespace

// A reversal partner: a run of the same devices (matched by serial), each
// sweep completed, at an orientation 180 deg away. Its sweeps by serial; a
// partner that is not one is refused with the reason.
std::map<std::string, std::int64_t> Engine::reversal_partners(std::int64_t partner_run, const SweepRequest& rq,
                                                              const std::vector<Placed>& devices) {
    const auto has = [&](const std::string& serial) {
        return std::any_of(devices.begin(), devices.end(), [&](const Placed& p) { return p.serial == serial; });
    };
    const auto rows = store_.sweeps_of_run(partner_run);  // NotFound: no such run
    const std::string name = "run " + std::to_string(partner_run);
    auto refuse = [&](const std::string& why) {
        return EngineError(EngineError::Code::bad_request, name + " cannot be this run's reversal partner: " + why);
    };
    std::map<std::string, std::int64_t> by_serial;
    std::string theirs, missing, extra;
    for (const auto& r : rows) {
        if (std::abs(r.orientation_deg - rq.orientation_deg) != 180)
            throw refuse(strformat("it was swept at %d deg, this run is at %d deg: a reversal pair is 180 deg apart "
                                   "(0 and 180, or 90 and 270)",
                                   r.orientation_deg, rq.orientation_deg));
        if (r.status != db::SweepStatus::completed)
            throw refuse("its sweep " + std::to_string(r.id) + " (" + r.serial + ") is " + db::to_string(r.status) +
                         ": complete it first");
        by_serial[r.serial] = r.id;
        theirs += (theirs.empty() ? "" : " ") + r.serial;
        if (!has(r.serial)) missing += (missing.empty() ? "" : ", ") + r.serial;
    }
    for (const auto& d : devices)
        if (!by_serial.count(d.serial)) extra += (extra.empty() ? "" : ", ") + d.serial;
    if (!missing.empty() || !extra.empty())
        throw refuse("it holds " + theirs + ", and a pair holds the same devices turned 180 deg" +
                     (extra.empty() ? "" : "; not in it: " + extra) + (missing.empty() ? "" : "; not in this run: " + missing));
    return by_serial;
}

std::string Engine::unknown_part(const std::string& part) const {
    std::string known;
    for (const auto& l : station_.limits) {
        char buf[64];
        std::snprintf(buf, sizeof buf, " (|E| <= %.3f deg by ", l.max_abs_misalignment_deg);
        known += (known.empty() ? "" : ", ") + l.part_number + buf + l.estimator + ")";
    }
    return "part number '" + part + "' has no spec limit in this station's config (" +
           (known.empty() ? std::string("it lists none") : "known parts: " + known) +
           "); add it to \"limits\", or start with \"verdict\": false (tiltbench sweep start --no-verdict) to sweep "
           "without a verdict";
}

// "" when no calibration is overdue on `today` (YYYY-MM-DD), else what is.
std::string Engine::overdue_calibrations(const std::string& today) const {
    std::string out;
    const std::pair<const char*, const config::Identity*> ids[] = {{"inclinometer", &station_.inclinometer_identity},
                                                                  {"fixture", &station_.fixture_identity}};
    for (const auto& [role, id] : ids)
        if (!id->calibration_due.empty() && id->calibration_due < today)
            out += (out.empty() ? "" : "; ") + std::string("the ") + role +
                   (id->model.empty() ? "" : " " + id->model) + (id->serial.empty() ? "" : " (serial " + id->serial + ")") +
                   " was due for calibration on " + id->calibration_due;
    return out;
}

std::vector<Engine::Placed> Engine::placed(const SweepRequest& rq) const {
    const auto refuse = [](const std::string& why) { return EngineError(EngineError::Code::bad_request, why); };
    std::string known;
    for (const auto& d : station_.duts) known += (known.empty() ? "" : ", ") + d.slot;
    if (!rq.slots.empty() && rq.slots.size() != rq.devices.size())
        throw refuse("devices: every serial needs its slot");
    std::vector<Placed> out;
    std::string unknown;
    for (std::size_t i = 0; i < rq.devices.size(); ++i) {
        if (rq.devices[i].empty()) continue;  // an empty slot
        std::size_t dut = station_.duts.size();
        if (rq.slots.empty()) {
            dut = i;
        } else {
            for (std::size_t k = 0; k < station_.duts.size(); ++k)
                if (station_.duts[k].slot == rq.slots[i]) dut = k;
            if (dut == station_.duts.size()) {
                unknown += (unknown.empty() ? "'" : ", '") + rq.slots[i] + "'";
                continue;
            }
        }
        if (dut >= station_.duts.size())
            throw refuse("devices: " + std::to_string(rq.devices.size()) + " given in slot order, and this station has " +
                         std::to_string(station_.duts.size()) + " DUT slots (" + known + ")");
        out.push_back({dut, rq.devices[i]});
    }
    if (!unknown.empty())
        throw refuse("devices: no DUT slot " + unknown + " on this station (its slots: " + known + ")");
    if (out.empty()) throw refuse("devices: give at least one device serial (this station's slots: " + known + ")");
    std::sort(out.begin(), out.end(), [](const Placed& a, const Placed& b) { return a.dut < b.dut; });
    for (std::size_t i = 1; i < out.size(); ++i) {
        if (out[i].dut == out[i - 1].dut)
            throw refuse("devices: slot " + station_.duts[out[i].dut].slot + " is given twice");
    }
    for (std::size_t i = 0; i < out.size(); ++i)
        for (std::size_t j = 0; j < i; ++j)
            if (out[i].serial == out[j].serial) throw refuse("device '" + out[i].serial + "' is listed twice");
    return out;
}

const config::Profile* Engine::check_request(const SweepRequest& rq) const {
    const std::string profile_name = rq.profile.empty() ? station_.default_profile : rq.profile;
    const auto* profile = station_.profile(profile_name);
    if (!profile) throw EngineError(EngineError::Code::bad_request, "no profile '" + profile_name + "'");
    placed(rq);
    if (rq.lot.empty() || rq.part_number.empty())
        throw EngineError(EngineError::Code::bad_request, "a sweep needs a lot and a part number");
    if (rq.orientation_deg != 0 && rq.orientation_deg != 90 && rq.orientation_deg != 180 && rq.orientation_deg != 270)
        throw EngineError(EngineError::Code::bad_request, "orientation must be 0, 90, 180 or 270");
    if (rq.verdict && !station_.limit(rq.part_number)) throw EngineError(EngineError::Code::bad_request, unknown_part(rq.part_number));
    const auto overdue = overdue_calibrations(db::utc_now().substr(0, 10));
    if (!overdue.empty() && rq.calibration_override.empty())
        throw EngineError(EngineError::Code::bad_request,
                          overdue + ": recalibrate it and update \"instruments\" in the station config, or start with "
                                    "\"calibration_override\": \"<reason>\" (tiltbench sweep start --calibration-override "
                                    "REASON), which the run and the audit trail record");
    return profile;
}

std::int64_t Engine::start(const SweepRequest& rq) {
    core::Lock calls(calls_mu_);
    {
        core::Lock lock(mu_);
        if (closed_) throw EngineError(EngineError::Code::busy, "the station is reloading its config: start again in a moment");
        if (active(progress_.state) || work_)
            throw EngineError(EngineError::Code::busy, "run " + std::to_string(progress_.run_id) + " is " + to_string(progress_.state));
    }
    const std::string profile_name = rq.profile.empty() ? station_.default_profile : rq.profile;
    const auto* profile = check_request(rq);
    const auto overdue = overdue_calibrations(db::utc_now().substr(0, 10));
    auto run = std::make_unique<Run>();
    run->profile_name = profile_name;
    run->angles_deg = profile->angles_deg;
    run->points_total = static_cast<int>(profile->angles_deg.size());
    run->part_number = rq.part_number;
    run->judged = rq.verdict;
    run->partner_run = rq.partner_run;
    run->orientation_deg = rq.orientation_deg;
    run->campaign = rq.campaign;
    try {
        const auto devices = placed(rq);
        const auto partners =
            rq.partner_run ? reversal_partners(*rq.partner_run, rq, devices) : std::map<std::string, std::int64_t>{};
        // All of it or nothing: a serial refused leaves no lot or run behind.
        store_.transaction("start a run", [&] {
            const auto station = store_.ensure_station(station_.name);
            const auto fixture = store_.ensure_fixture(station, station_.fixture_name);
            std::vector<std::int64_t> device_ids;
            for (const auto& d : devices) device_ids.push_back(store_.ensure_device(d.serial, rq.part_number));
            db::RunInfo info;
            info.station_id = station;
            info.fixture_id = fixture;
            info.lot_id = store_.ensure_lot(rq.lot, rq.part_number);
            info.part_number = rq.part_number;
            info.operator_name = rq.operator_name;
            info.started_by = rq.started_by;
            info.receipt = {rq.customer, rq.received_date, rq.item_condition};
            info.profile = profile_name;
            info.config_json = json_text(station_.effective);
            info.software_version = version_;
            info.git_commit = git_commit();
            info.points_planned = run->points_total;
            info.judged = rq.verdict;
            info.inclinometer = instrument(station_.inclinometer_identity, bench_.inclinometer.get());
            info.fixture = instrument(station_.fixture_identity, bench_.fixture.get());
            if (!overdue.empty()) info.calibration_override = rq.calibration_override;
            run->id = store_.begin_run(info);
            {
                core::Lock lock(mu_);
                starting_run_ = run->id;  // before the commit: no read sees it stored without an engine on it
            }
            for (std::size_t i = 0; i < device_ids.size(); ++i) {
                std::optional<std::int64_t> partner;
                const auto& d = devices[i];
                if (const auto it = partners.find(d.serial); it != partners.end()) partner = it->second;
                run->members.push_back(
                    {store_.begin_sweep({run->id, device_ids[i], station_.duts[d.dut].slot, rq.orientation_deg, partner, ""}),
                     d.serial, d.dut});
            }
        });
    } catch (...) {
        {
            core::Lock lock(mu_);
            starting_run_ = 0;  // rolled back: no such run
        }
        try {
            throw;
        } catch (const db::NotFound& e) {
            throw EngineError(EngineError::Code::not_found, e.what());
        } catch (const db::StoreError& e) {
            if (e.is_storage_fault())
                throw EngineError(EngineError::Code::unavailable, std::string("the database refused the new run: ") + e.what());
            throw EngineError(EngineError::Code::bad_request, e.what());
        }
    }
    const log::Scope scope({run->id, "", ""});
    if (!rq.verdict) spdlog::warn("run {}: part {} swept without a verdict (\"verdict\": false)", run->id, rq.part_number);
    if (!overdue.empty()) spdlog::warn("run {}: {}; overridden: {}", run->id, overdue, rq.calibration_override);
    spdlog::info("run {} started: {} device(s), profile {}, {} points", run->id, run->members.size(), profile_name,
                 run->points_total);
    return hand_over(std::move(run));
}

// The part of a stored run still to do: its interrupted sweeps (and, to
// analyse, those failed before their estimates were stored), from the point
// they all have.
std::unique_ptr<Engine::Run> Engine::continuation(std::int64_t run_id, bool analyse_only) {
    {
        core::Lock lock(mu_);
        if (active(progress_.state) || work_) throw EngineError(EngineError::Code::busy, "another run is in progress");
    }
    const std::string run_name = "run " + std::to_string(run_id);
    auto refuse = [](const std::string& why) { return EngineError(EngineError::Code::bad_request, why); };
    std::vector<db::SweepRow> rows;
    try {
        rows = store_.sweeps_of_run(run_id);
    } catch (const db::NotFound& e) {
        throw EngineError(EngineError::Code::not_found, e.what());
    } catch (const db::StoreError& e) {
        throw EngineError(EngineError::Code::unavailable, e.what());
    }
    auto run = std::make_unique<Run>();
    run->id = run_id;
    run->profile_name = rows.front().profile;
    run->part_number = rows.front().part_number;
    run->judged = rows.front().judged;
    run->orientation_deg = rows.front().orientation_deg;
    if (rows.front().partner_sweep_id) {  // the pair survives a restart
        try {
            run->partner_run = store_.sweep(*rows.front().partner_sweep_id).run_id;
        } catch (const db::StoreError& e) {
            throw EngineError(EngineError::Code::unavailable, e.what());
        }
    }
    try {  // a campaign's run: where in it (its determinations wait for the campaign's last run)
        if (const auto cid = store_.campaign_of_run(run_id)) {
            const auto c = store_.campaign(*cid);
            SweepRequest::CampaignStep step{cid, c.orientations_deg, 0, {}};
            for (std::size_t k = 0; k < c.run_ids.size() && c.run_ids[k] != run_id; ++k) step.earlier_runs.push_back(c.run_ids[k]);
            step.step = static_cast<int>(step.earlier_runs.size());
            run->campaign = step;
        }
    } catch (const db::StoreError& e) {
        throw EngineError(EngineError::Code::unavailable, e.what());
    }
    const auto* profile = station_.profile(run->profile_name);
    const std::optional<int> planned =
        rows.front().points_planned ? rows.front().points_planned
                                    : profile ? std::optional<int>(static_cast<int>(profile->angles_deg.size())) : std::nullopt;
    if (!planned)
        throw refuse(run_name + " used profile '" + run->profile_name +
                     "', which this config does not have, and does not record how many points it planned");
    run->points_total = *planned;
    int next = *planned;
    for (const auto& r : rows) {
        const bool waiting = r.status == db::SweepStatus::interrupted ||
                             (analyse_only && r.status == db::SweepStatus::failed && !r.analysed && r.points >= *planned);
        if (!waiting) {
            if (r.status == db::SweepStatus::completed) continue;  // done: left as it is
            throw refuse("sweep " + std::to_string(r.id) + " of " + run_name + " (" + r.serial + ") is " + db::to_string(r.status) +
                         (r.reason.empty() ? "" : " (" + r.reason + ")") + ": it cannot be " +
                         (analyse_only ? "analysed again" : "resumed"));
        }
        std::size_t dut = station_.duts.size();
        for (std::size_t i = 0; i < station_.duts.size(); ++i)
            if (station_.duts[i].slot == r.channel) dut = i;
        if (dut == station_.duts.size())
            throw refuse("sweep " + std::to_string(r.id) + " was on DUT slot '" + r.channel + "', which this config does not have");
        run->members.push_back({r.id, r.serial, dut});
        next = std::min(next, r.points);
    }
    if (run->members.empty())
        throw EngineError(EngineError::Code::not_paused,
                          run_name + " has nothing to " + (analyse_only ? "analyse" : "resume") + ": it is completed");
    run->next_seq = next;
    if (next < *planned) {
        if (analyse_only)
            throw EngineError(EngineError::Code::not_paused,
                              run_name + " has " + std::to_string(next) + " of its " + std::to_string(*planned) +
                                  " points: resume it (tiltbench sweep resume " + std::to_string(run_id) + ")");
        if (!profile)
            throw refuse(run_name + " used profile '" + run->profile_name + "', which this config does not have");
        if (static_cast<int>(profile->angles_deg.size()) != *planned)
            throw refuse(run_name + " planned " + std::to_string(*planned) + " points, profile '" + run->profile_name +
                         "' now has " + std::to_string(profile->angles_deg.size()) + ": resuming would mix two plans");
        run->angles_deg = profile->angles_deg;
    }
    try {
        for (const auto& m : run->members)
            store_.set_status(m.sweep, db::SweepStatus::running,
                              (next < *planned ? "resumed after point " + std::to_string(next - 1) : std::string("analysing again")));
    } catch (const db::StoreError& e) {
        throw EngineError(EngineError::Code::unavailable, e.what());
    }
    return run;
}

std::int64_t Engine::resume_interrupted(std::int64_t run_id) {
    core::Lock calls(calls_mu_);
    auto run = continuation(run_id, false);
    const log::Scope scope({run_id, "", ""});
    spdlog::info("run {} resumed at point {} of {}", run_id, run->next_seq, run->points_total);
    return hand_over(std::move(run));
}

std::int64_t Engine::analyse_run(std::int64_t run_id) {
    core::Lock calls(calls_mu_);
    auto run = continuation(run_id, true);
    const log::Scope scope({run_id, "", ""});
    spdlog::info("run {}: analysing {} sweep(s) again", run_id, run->members.size());
    return hand_over(std::move(run));
}

std::vector<std::int64_t> Engine::runs_awaiting_analysis() {
    std::vector<std::int64_t> runs, incomplete;
    for (const auto& s : store_.sweeps_with_status(db::SweepStatus::interrupted)) {
        const auto* profile = station_.profile(s.profile);
        const auto planned = s.points_planned ? s.points_planned
                                              : profile ? std::optional<int>(static_cast<int>(profile->angles_deg.size())) : std::nullopt;
        if (!planned || s.points < *planned) incomplete.push_back(s.run_id);
        else if (std::find(runs.begin(), runs.end(), s.run_id) == runs.end()) runs.push_back(s.run_id);
    }
    std::erase_if(runs, [&](std::int64_t r) { return std::find(incomplete.begin(), incomplete.end(), r) != incomplete.end(); });
    return runs;
}

void Engine::pause() {
    core::Lock lock(mu_);
    if (!active(progress_.state)) throw EngineError(EngineError::Code::not_paused, "no run in progress");
    if (progress_.state == State::aborting)
        throw EngineError(EngineError::Code::not_paused, "run " + std::to_string(progress_.run_id) + " is aborting");
    pause_requested_ = true;
}

void Engine::resume() {
    {
        core::Lock lock(mu_);
        if (progress_.state != State::paused) throw EngineError(EngineError::Code::not_paused, "the run is not paused");
        pause_requested_ = false;
        work_ = true;
    }
    cv_.notify_all();
}

void Engine::abort(const std::string& reason) {
    {
        core::Lock lock(mu_);
        if (!active(progress_.state) && !work_) throw EngineError(EngineError::Code::not_paused, "no run in progress");
        if (abort_pending_) return;  // aborting already: the abort is kept until it is written
        abort_requested_ = true;
        abort_reason_ = reason;
        work_ = true;
        cancel_.cancel();
    }
    cv_.notify_all();
}

void Engine::shutdown() {
    {
        core::Lock lock(mu_);
        if (shutdown_ && !thread_.joinable()) return;
        shutdown_ = true;
        cancel_.cancel();
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
}

std::optional<State> Engine::wait_run_end(std::int64_t run_id, double timeout_s) {
    core::UniqueLock lock(mu_);
    const auto over = [&]() TB_REQUIRES(mu_) { return !work_ && progress_.run_id == run_id && ended(progress_.state); };
    if (!cv_.wait_for(mu_, std::chrono::duration<double>(timeout_s), over)) return std::nullopt;
    return progress_.state;
}

bool Engine::wait_idle(double timeout_s) {
    core::UniqueLock lock(mu_);
    return cv_.wait_for(mu_, std::chrono::duration<double>(timeout_s), [&]() TB_REQUIRES(mu_) {
        return !work_ && progress_.state != State::preflight && progress_.state != State::moving &&
               progress_.state != State::settling && progress_.state != State::sampling && progress_.state != State::analysing;
    });
}

void Engine::thread_main() {
    for (;;) {
        std::int64_t run_id = 0;
        {
            core::UniqueLock lock(mu_);
            while (!work_ && !shutdown_) {
                beat();
                cv_.wait_for(mu_, std::chrono::milliseconds(500));
                if (abort_pending_ && !work_ && !shutdown_) {
                    lock.unlock();
                    write_abort();  // the database may take it now
                    lock.lock();
                }
            }
            if (shutdown_) break;
            run_id = run_ ? run_->id : 0;
        }
        // The last line of defence: whatever escapes a run fails that run, not the service.
        const log::Scope scope({run_id, "", ""});  // journald: RUN_ID on every record of the run
        try {
            sweep_run();
        } catch (...) {
            fail_run("internal error: " + fault_text(std::current_exception()));
        }
        {
            core::Lock lock(mu_);
            work_ = false;
        }
        cv_.notify_all();
    }
    // Stopping with a run in progress: it is interrupted, resumable later;
    // an abort still kept is tried once more.
    if (!write_abort()) {
        core::Lock lock(mu_);
        spdlog::error("run {}: the database never took its abort ({}): after the restart it shows as interrupted; "
                      "abort it again then",
                      progress_.run_id, progress_.reason);
    }
    std::vector<std::int64_t> sweeps;
    {
        core::Lock lock(mu_);
        if (run_ && active(progress_.state)) {
            for (const auto& m : run_->members)
                if (!m.analysed && !m.failed && !m.aborted) sweeps.push_back(m.sweep);
            progress_.state = State::interrupted;
        }
    }
    for (auto id : sweeps) {
        try {
            store_.set_status(id, db::SweepStatus::interrupted, "the service stopped during the sweep");
        } catch (const db::StoreError& e) {
            // Still "running" in the file: the next open marks it interrupted.
            spdlog::warn("sweep {}: could not mark it interrupted ({}); the next start will", id, e.what());
        }
    }
    cv_.notify_all();
}

void Engine::fail_run(const std::string& reason) {
    if (run_)
        for (auto& m : run_->members) {
            if (m.analysed || m.failed) continue;
            try {
                store_.set_status(m.sweep, db::SweepStatus::failed, reason);
                m.failed = true;
            } catch (const db::StoreError& e) {
                spdlog::error("sweep {}: could not mark it failed: {}", m.sweep, e.what());
            }
        }
    set_state(State::failed, reason);
}

void Engine::finish_aborted(const std::string& reason) {
    try {
        on(*bench_.fixture, [&] { bench_.fixture->stop(drv::Io::within(clock_, kOpenTimeoutS)); });
    } catch (const drv::DriverError& e) {
        spdlog::warn("run {}: stopping the fixture on abort: {}", run_->id, e.what());
    }
    {
        core::Lock lock(mu_);
        abort_pending_ = reason;
        abort_utc_ = db::utc_now();  // when it was asked, whenever it is written
    }
    write_abort();
}

// The abort into the store, each sweep of the run once. Refused (a full
// disk, a lock): the run is `aborting` with why, and the engine thread's idle
// loop tries again every half second; nothing else starts meanwhile.
bool Engine::write_abort() {
    std::string reason, utc;
    {
        core::Lock lock(mu_);
        if (!abort_pending_) return true;
        reason = *abort_pending_;
        utc = abort_utc_;
    }
    try {
        for (auto& m : run_->members) {
            if (m.analysed || m.failed || m.aborted) continue;
            store_.set_status(m.sweep, db::SweepStatus::aborted, reason, utc);
            m.aborted = true;
        }
    } catch (const db::StoreError& e) {
        bool first = false;
        {
            core::Lock lock(mu_);
            first = progress_.state != State::aborting;
        }
        if (first)
            set_state(State::aborting, std::string(e.disk_full() ? "storage full" : "storage refused") +
                                           ": the abort is kept and written once the database takes it (" + e.what() + ")");
        return false;
    }
    {
        core::Lock lock(mu_);
        abort_pending_.reset();
    }
    set_state(State::aborted, reason);
    return true;
}

// Before the first move of a start and of every resume: each device opened
// with its checks (a preset's "checks"), a drive's latched alarm reset.
// Whatever fails is said at once, and the run pauses before anything moves.
bool Engine::run_preflight() {
    set_state(State::preflight);
    auto problems = preflight();
    if (problems.empty() && bench_.fixture) {
        auto& f = *bench_.fixture;
        try {
            on(f, [&] { f.reset_alarm(drv::Io::within(clock_, kOpenTimeoutS, cancel_)); });
        } catch (const drv::DriverError& e) {
            problems.push_back(e.what());
        }
    }
    if (problems.empty()) return true;
    std::string all;
    for (const auto& p : problems) all += (all.empty() ? "" : "; ") + p;
    set_state(State::paused, "preflight: " + all + "; resume once it is fixed");
    return false;
}

void Engine::sweep_run() {
    Run& run = *run_;
    // A run with only its analysis left moves nothing: it needs no device (unless a point is to be taken again).
    const bool preflighted = run.next_seq < run.points_total;
    // An abort of a paused run ends it as it stands: no device is opened, no
    // drive alarm reset (a device gone would otherwise pause it again).
    {
        std::string reason;
        bool abort = false;
        {
            core::Lock lock(mu_);
            abort = abort_requested_ && progress_.state == State::paused;
            reason = abort_reason_;
        }
        if (abort) return finish_aborted(reason);
    }
    if (preflighted && !run_preflight()) return;
    bench_.accelerometer->mounted_at(run.orientation_deg);  // a simulated board turns its DUTs; a real one ignores it
    // The run's time, its pauses not counted, against the profile's
    // sweep_timeout_s; checked between points (a point has point_timeout_s).
    const double limit_s = station_.profile(run.profile_name)->sweep_timeout_s;
    const double began_s = clock_.now_s(), ran_before_s = run.ran_s;
    const auto ran_s = [&] { return ran_before_s + (clock_.now_s() - began_s); };
    struct Count {  // however this returns, the time run so far is kept
        Run& run;
        const std::function<double()> ran;
        bool reset = false;
        ~Count() { run.ran_s = reset ? 0 : ran(); }
    } count{run, ran_s};
    for (int seq = run.next_seq; seq < run.points_total; ++seq) {
        bool pause = false, abort = false, stop = false;
        std::string reason;
        {
            core::Lock lock(mu_);
            pause = pause_requested_;
            abort = abort_requested_;
            stop = shutdown_;
            reason = abort_reason_;
        }
        if (stop) return;
        if (abort) return finish_aborted(reason);
        run.next_seq = seq;
        if (pause) return set_state(State::paused, kPausedByOperator);  // resume() sets work_ again
        if (const double t = ran_s(); t > limit_s) {
            count.reset = true;  // a resume gives it another sweep_timeout_s
            spdlog::warn("run {}: ran {:.0f} s, over sweep_timeout_s ({:.0f} s): paused", run.id, t, limit_s);
            return set_state(State::paused,
                             strformat("the sweep ran %.0f s, longer than its profile's sweep_timeout_s (%.0f s), with %d of %d "
                                       "points taken; resume gives it another %.0f s",
                                       t, limit_s, seq, run.points_total, limit_s));
        }
        const auto step = take_point(seq, run.angles_deg[static_cast<std::size_t>(seq)]);
        if (step == Step::stop_requested) {
            --seq;  // back to the top: abort or shutdown is handled there, this point again otherwise
            continue;
        }
        if (step == Step::halted) return;  // paused on a fault
        run.next_seq = seq + 1;
    }
    if (retake_points(preflighted) == Step::halted) return;  // paused: resume takes them again
    bool abort = false, stop = false;
    std::string reason;
    {
        core::Lock lock(mu_);
        stop = shutdown_;
        abort = abort_requested_;
        reason = abort_reason_;
    }
    if (stop) return;
    if (abort) return finish_aborted(reason);  // before its analysis: the points stay, unanalysed
    analyse();
}

}  // namespace tiltbench::daemon
