#include "tiltbench/daemon/campaign.hpp"
#include "tiltbench/daemon/determination.hpp"

#include <algorithm>
#include <chrono>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/core/format.hpp"

namespace tiltbench::daemon {

using nlohmann::json;

std::string campaign_orientations_problem(const std::vector<int>& o) {
    if (o.size() < 2) return "a campaign sweeps at least one reversal pair: give 0,180 or 90,270 or 0,90,180,270";
    for (std::size_t i = 0; i < o.size(); ++i) {
        if (o[i] != 0 && o[i] != 90 && o[i] != 180 && o[i] != 270)
            return "orientation " + std::to_string(o[i]) + " is not 0, 90, 180 or 270";
        if (std::count(o.begin(), o.end(), o[i]) > 1) return "orientation " + std::to_string(o[i]) + " is given twice";
        if (std::find(o.begin(), o.end(), (o[i] + 180) % 360) == o.end())
            return "orientation " + std::to_string(o[i]) + " has no partner: a campaign sweeps reversal pairs, so " +
                   std::to_string((o[i] + 180) % 360) + " must be in it too";
    }
    return "";
}

namespace {

json request_json(const CampaignRequest& rq) {
    const auto& s = rq.sweep;
    return {{"devices", s.devices},      {"slots", s.slots},     {"lot", s.lot},  {"part_number", s.part_number},
            {"profile", s.profile},      {"operator", s.operator_name}, {"verdict", s.verdict},
            {"calibration_override", s.calibration_override}, {"started_by", s.started_by},
            {"customer", s.customer}, {"received_date", s.received_date}, {"item_condition", s.item_condition}};
}

std::string devices_text(const std::vector<std::string>& devices) {
    std::string out;
    for (const auto& d : devices)
        if (!d.empty()) out += (out.empty() ? "" : ", ") + d;
    return out;
}

}  // namespace

Campaigns::Campaigns(Engine& engine, db::Store& store, drv::PromptListener* listener)
    : engine_(engine), store_(store), listener_(listener) {}

Campaigns::~Campaigns() { stop(); }

CampaignRequest Campaigns::request_of(const db::CampaignRow& c) const {
    CampaignRequest rq;
    rq.orientations_deg = c.orientations_deg;
    const auto j = json::parse(c.request_json);
    rq.sweep.devices = j.at("devices").get<std::vector<std::string>>();
    rq.sweep.slots = j.value("slots", std::vector<std::string>{});  // none before slots were explicit: slot order
    rq.sweep.lot = j.at("lot").get<std::string>();
    rq.sweep.part_number = j.at("part_number").get<std::string>();
    rq.sweep.profile = j.value("profile", "");
    rq.sweep.operator_name = j.value("operator", "");
    rq.sweep.verdict = j.value("verdict", true);
    rq.sweep.calibration_override = j.value("calibration_override", "");
    rq.sweep.started_by = j.value("started_by", "");
    rq.sweep.customer = j.value("customer", "");
    rq.sweep.received_date = j.value("received_date", "");
    rq.sweep.item_condition = j.value("item_condition", "");
    return rq;
}

std::int64_t Campaigns::start(const CampaignRequest& rq) {
    if (const auto problem = campaign_orientations_problem(rq.orientations_deg); !problem.empty())
        throw EngineError(EngineError::Code::bad_request, problem);
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (active_) throw EngineError(EngineError::Code::busy, "campaign " + std::to_string(*active_) + " is in progress");
    }
    auto first = rq.sweep;
    first.orientation_deg = rq.orientations_deg.front();
    first.partner_run.reset();
    first.campaign = SweepRequest::CampaignStep{std::nullopt, rq.orientations_deg, 0, {}};
    std::int64_t id = 0;
    {
        engine_.check_request(first);  // refused before anything is stored
        const auto run = engine_.start(first);
        try {
            std::lock_guard<std::mutex> lock(store_mu_);
            store_.transaction("record a campaign", [&] {
                id = store_.create_campaign(store_.ensure_station(store_.run(run).station), rq.orientations_deg,
                                            json_text(request_json(rq)));
                store_.add_campaign_run(id, 0, run);
            });
        } catch (...) {
            try {
                engine_.abort("the campaign could not be recorded");
            } catch (const EngineError&) {
            }
            throw;
        }
        begin_runner(id, 0, run);
    }
    spdlog::info("campaign {} started: {} at {} deg in turn", id, devices_text(rq.sweep.devices),
                 [&] {
                     std::string s;
                     for (int o : rq.orientations_deg) s += (s.empty() ? "" : ", ") + std::to_string(o);
                     return s;
                 }());
    return id;
}

void Campaigns::resume(std::int64_t id) {
    db::CampaignRow c;
    {
        std::lock_guard<std::mutex> lock(store_mu_);
        c = store_.campaign(id);  // NotFound
    }
    if (c.end_state) throw EngineError(EngineError::Code::bad_request, "campaign " + std::to_string(id) + " is " + *c.end_state);
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (active_) throw EngineError(EngineError::Code::busy, "campaign " + std::to_string(*active_) + " is in progress");
    }
    const int steps = static_cast<int>(c.run_ids.size());
    std::optional<std::int64_t> running;
    int next = steps;
    if (steps > 0) {
        const auto last = c.run_ids.back();
        std::string state;
        {
            std::lock_guard<std::mutex> lock(store_mu_);
            state = stored_run_state(store_.sweeps_of_run(last));
        }
        if (state == "interrupted") {
            engine_.resume_interrupted(last);
            running = last;
            next = steps - 1;
        } else if (state != "completed") {
            finish(id, state == "failed" ? "failed" : "aborted", "its run " + std::to_string(last) + " is " + state);
            throw EngineError(EngineError::Code::bad_request,
                              "campaign " + std::to_string(id) + " cannot go on: its run " + std::to_string(last) + " is " + state);
        }
    }
    spdlog::info("campaign {} resumed at step {} of {}", id, next + 1, c.orientations_deg.size());
    begin_runner(id, next, running);
}

void Campaigns::begin_runner(std::int64_t id, int step, std::optional<std::int64_t> running_run) {
    if (runner_.joinable()) runner_.join();  // the last one has finished (active_ was clear)
    {
        std::lock_guard<std::mutex> lock(mu_);
        active_ = id;
        stop_ = false;
        abort_requested_ = false;
        abort_reason_.clear();
    }
    runner_ = std::thread([this, id, step, running_run] {
        try {
            run_steps(id, step, running_run);
        } catch (const std::exception& e) {  // the store refused, or a bug: the campaign stays resumable
            spdlog::error("campaign {} stopped: {}; `tiltbench campaign resume {}` continues it", id, e.what(), id);
        }
        std::lock_guard<std::mutex> lock(mu_);
        active_.reset();
        cv_.notify_all();
    });
}

// From `step` on: the run in progress (when resumed into it), then for each
// next step the remount prompt and its run, until the last completes.
void Campaigns::run_steps(std::int64_t id, int step, std::optional<std::int64_t> running_run) {
    db::CampaignRow c;
    {
        std::lock_guard<std::mutex> lock(store_mu_);
        c = store_.campaign(id);
    }
    const auto rq = request_of(c);
    const int steps = static_cast<int>(c.orientations_deg.size());
    for (; step < steps; ++step) {
        std::int64_t run = 0;
        if (running_run) {
            run = *running_run;
            running_run.reset();
        } else {
            if (step > 0) {
                const auto r = ask_remount(c, step);
                if (r == Remount::stopped) return;
                if (r == Remount::aborted) {
                    std::lock_guard<std::mutex> lock(mu_);
                    abort_requested_ = true;
                    if (abort_reason_.empty()) abort_reason_ = "aborted by the operator at the remount prompt";
                }
            }
            {
                std::unique_lock<std::mutex> lock(mu_);
                if (abort_requested_) {
                    const auto why = abort_reason_;
                    lock.unlock();
                    finish(id, "aborted", why);
                    return;
                }
            }
            auto sweep = rq.sweep;
            sweep.orientation_deg = c.orientations_deg[step];
            for (int j = 0; j < step && j < static_cast<int>(c.run_ids.size()); ++j)
                if (c.orientations_deg[j] == (sweep.orientation_deg + 180) % 360) sweep.partner_run = c.run_ids[j];
            sweep.campaign = SweepRequest::CampaignStep{id, c.orientations_deg, step,
                                                        std::vector<std::int64_t>(c.run_ids.begin(),
                                                                  c.run_ids.begin() + std::min<std::ptrdiff_t>(step, static_cast<std::ptrdiff_t>(c.run_ids.size())))};
            try {
                run = engine_.start(sweep);
                std::lock_guard<std::mutex> lock(store_mu_);
                store_.add_campaign_run(id, step, run);
            } catch (const EngineError& e) {
                finish(id, "failed", strformat("step %d (%d deg) could not start: %s", step + 1, sweep.orientation_deg, e.what()));
                return;
            }
            c.run_ids.push_back(run);
        }
        const auto end = wait_for_run(run);
        if (!end || *end == State::interrupted) return;  // a stop: the campaign is interrupted, resume continues it
        if (*end != State::completed) {
            const auto p = engine_.progress();
            finish(id, *end == State::failed ? "failed" : "aborted",
                   strformat("run %lld (step %d, %d deg) %s: %s", static_cast<long long>(run), step + 1,
                             c.orientations_deg[step], to_string(*end), p.reason.c_str()));
            return;
        }
    }
    finish(id, "completed", "");
}

std::optional<State> Campaigns::wait_for_run(std::int64_t run_id) {
    for (;;) {
        if (const auto s = engine_.wait_run_end(run_id, 0.2)) return s;
        std::lock_guard<std::mutex> lock(mu_);
        if (stop_) return std::nullopt;
    }
}

Campaigns::Remount Campaigns::ask_remount(const db::CampaignRow& c, int step) {
    drv::Prompt p;
    p.id = drv::next_prompt_id();
    p.kind = "remount";
    p.orientation_deg = c.orientations_deg[step];
    p.target_deg = 0.0;
    p.tolerance_deg = 0.0;
    p.settle_s = 0.0;
    p.text = strformat("Remount %s at %d deg on the plate (campaign %lld, step %d of %zu), then answer done",
                       devices_text(request_of(c).sweep.devices).c_str(), c.orientations_deg[step],
                       static_cast<long long>(c.id), step + 1, c.orientations_deg.size());
    {
        std::lock_guard<std::mutex> lock(mu_);
        prompt_ = p;
        answer_.reset();
    }
    if (listener_) listener_->prompt_opened(p);
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return answer_.has_value() || stop_ || abort_requested_; });
    const Remount r = stop_ ? Remount::stopped : (answer_.value_or(false) ? Remount::done : Remount::aborted);
    prompt_.reset();
    lock.unlock();
    if (listener_)
        listener_->prompt_closed(p.id, r == Remount::done ? "confirmed" : r == Remount::stopped ? "stopped" : "aborted");
    return r;
}

void Campaigns::finish(std::int64_t id, const std::string& state, const std::string& reason) {
    {
        std::lock_guard<std::mutex> lock(store_mu_);
        store_.end_campaign(id, state, reason);
        // A campaign that will not be finished leaves no device waiting: each one's pending step (its
        // latest in the lot) becomes no verdict, saying why.
        if (state != "completed") {
            const auto why = strformat("campaign %lld %s (%s)", static_cast<long long>(id), state.c_str(), reason.c_str());
            for (const auto run : store_.campaign(id).run_ids)
                for (const auto& d : store_.run_determinations(run)) {
                    if (d.state != db::DeterminationState::pending) continue;
                    const auto latest = store_.latest_determination(d.device_id, d.lot_id);
                    if (latest && latest->id == d.id) store_.add_determination(determination::abandoned(d, why));
                }
        }
    }
    if (state == "completed")
        spdlog::info("campaign {} completed", id);
    else
        spdlog::warn("campaign {} {}: {}", id, state, reason);
}

void Campaigns::abort(std::int64_t id, const std::string& reason) {
    db::CampaignRow c;
    {
        std::lock_guard<std::mutex> lock(store_mu_);
        c = store_.campaign(id);  // NotFound
    }
    if (c.end_state) throw EngineError(EngineError::Code::not_paused, "campaign " + std::to_string(id) + " is " + *c.end_state);
    bool running = false;
    {
        std::lock_guard<std::mutex> lock(mu_);
        running = active_ == id;
        if (running) {
            abort_requested_ = true;
            abort_reason_ = reason;
        }
    }
    cv_.notify_all();
    if (!running) {  // interrupted: nothing runs it, so it ends here
        finish(id, "aborted", reason);
        return;
    }
    if (!c.run_ids.empty()) {
        try {
            engine_.abort(reason);  // the run in progress, if it is still going
        } catch (const EngineError&) {
        }
    }
}

CampaignStatus Campaigns::status(std::int64_t id) {
    CampaignStatus s;
    {
        std::lock_guard<std::mutex> lock(store_mu_);
        s.record = store_.campaign(id);
    }
    const int done = static_cast<int>(s.record.run_ids.size());
    std::lock_guard<std::mutex> lock(mu_);
    if (s.record.end_state) {
        s.state = *s.record.end_state;
        s.step = *s.record.end_state == "completed" ? static_cast<int>(s.record.orientations_deg.size()) : std::max(done - 1, 0);
    } else if (active_ == id) {
        s.prompt = prompt_;
        s.state = prompt_ ? "remount" : "running";
        s.step = prompt_ ? done : std::max(done - 1, 0);
    } else {
        s.state = "interrupted";
        s.step = std::max(done - 1, 0);
    }
    return s;
}

std::optional<std::int64_t> Campaigns::active() const {
    std::lock_guard<std::mutex> lock(mu_);
    return active_;
}

std::optional<drv::Prompt> Campaigns::prompt() const {
    std::lock_guard<std::mutex> lock(mu_);
    // Answered, it waits no more, though the runner has not closed it yet: a page or a script that looks
    // again in between must not be shown it (and answer it twice).
    if (answer_) return std::nullopt;
    return prompt_;
}

bool Campaigns::holds_prompt(std::uint64_t prompt_id) const {
    std::lock_guard<std::mutex> lock(mu_);
    return prompt_ && prompt_->id == prompt_id;
}

bool Campaigns::answer(std::uint64_t prompt_id, bool done) {
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (!prompt_ || prompt_->id != prompt_id || answer_) return false;
        answer_ = done;
        if (!done && abort_reason_.empty()) abort_reason_ = "aborted by the operator at prompt " + std::to_string(prompt_id);
    }
    cv_.notify_all();
    return true;
}

bool Campaigns::wait_idle(double timeout_s) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return !active_; });
}

void Campaigns::stop() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        stop_ = true;
    }
    cv_.notify_all();
    if (runner_.joinable()) runner_.join();
}

}  // namespace tiltbench::daemon
