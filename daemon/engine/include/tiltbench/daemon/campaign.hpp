// Campaigns: one set of devices swept at several orientations on the plate —
// 0/180 and 90/270 reversal pairs, all four for the misalignment vector
// (docs/metrology.md) — with the operator remounting the devices between
// runs.
//
// The runner starts each run with the partner it needs (the campaign's run
// 180° away, once it is completed) and between runs asks the operator to
// remount through the same prompts as a manual fixture (kind "remount":
// GET /api/v1/prompts/current, POST /api/v1/prompts/{id} done | abort). The
// record is append-only (db::CampaignRow: its runs in step order, one end).
// A stop cuts a campaign off as it cuts off a run: interrupted, and
// resume() continues it — the run it was in from its last committed point,
// then the remount prompt for the next step, and on.
//
//   state: running (a run of it in progress), remount (waiting for the
//   operator), interrupted (no runner: resume continues it), completed,
//   aborted, failed.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/drivers/prompt.hpp"

namespace tiltbench::daemon {

struct CampaignRequest {
    SweepRequest sweep;                // devices, lot, part, profile, operator, verdict; orientation and partner are the campaign's
    std::vector<int> orientations_deg;  // the sweep order: each of 0/90/180/270 at most once, with its opposite
};

struct CampaignStatus {
    db::CampaignRow record;
    std::string state;
    int step = 0;  // the step in progress or next (= orientations when done)
    std::optional<drv::Prompt> prompt;
};

// "0 90 180 270" and the like: refused with the reason unless each is one of
// 0/90/180/270, none twice, and each has its opposite (a pair) in the list.
std::string campaign_orientations_problem(const std::vector<int>& orientations_deg);

class Campaigns {
public:
    // listener: where remount prompts are published (the API). The engine
    // keeps its own calls one at a time.
    Campaigns(Engine& engine, db::Store& store, drv::PromptListener* listener);
    ~Campaigns();
    Campaigns(const Campaigns&) = delete;
    Campaigns& operator=(const Campaigns&) = delete;

    // Check the request, start its first run and record the campaign; the
    // runner goes on from there. EngineError: bad_request (with the reason),
    // busy (a run or another campaign in progress).
    std::int64_t start(const CampaignRequest& request);
    // Continue a campaign a stop cut off. EngineError: not_found, bad_request
    // (it has ended), busy.
    void resume(std::int64_t campaign_id);
    // End it: the run in progress is aborted (every point kept), an open
    // remount prompt closed. EngineError not_paused when it has ended.
    void abort(std::int64_t campaign_id, const std::string& reason);
    CampaignStatus status(std::int64_t campaign_id);
    // The campaign being run (its runner is alive), if any.
    std::optional<std::int64_t> active() const;
    // The remount prompt waiting, if any, and the operator's answer to it;
    // false when `prompt_id` is not the one waiting.
    std::optional<drv::Prompt> prompt() const;  // none once answered, while the runner closes it
    bool answer(std::uint64_t prompt_id, bool done);
    // Whether `prompt_id` is this runner's remount prompt (answered or not): an answer to it is the
    // campaign's to take or refuse.
    bool holds_prompt(std::uint64_t prompt_id) const;
    // Block until no campaign is being run (or timeout); true if so.
    bool wait_idle(double timeout_s);
    // The service stops: the runner lets go (the campaign stays interrupted).
    void stop();

private:
    void begin_runner(std::int64_t id, int step, std::optional<std::int64_t> running_run);
    void run_steps(std::int64_t id, int step, std::optional<std::int64_t> running_run);
    enum class Remount { done, aborted, stopped };
    Remount ask_remount(const db::CampaignRow& c, int step);
    std::optional<State> wait_for_run(std::int64_t run_id);
    void finish(std::int64_t id, const std::string& state, const std::string& reason);
    CampaignRequest request_of(const db::CampaignRow& c) const;

    Engine& engine_;
    db::Store& store_;
    drv::PromptListener* listener_;

    mutable std::mutex store_mu_;  // store_ (the runner's thread and the API's)
    mutable std::mutex mu_;  // everything below
    std::condition_variable cv_;
    std::optional<std::int64_t> active_;
    std::optional<drv::Prompt> prompt_;
    std::optional<bool> answer_;  // the operator's word on prompt_: done (true) or abort
    bool stop_ = false, abort_requested_ = false;
    std::string abort_reason_;
    std::thread runner_;
};

}  // namespace tiltbench::daemon
