// prompt: the operator fixture.
#include "tiltbench/drivers/prompt.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <nlohmann/json.hpp>

#include "../core/factories.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/core/json_reader.hpp"
#include "tiltbench/drivers/settle.hpp"
#include "tiltbench/drivers/sim.hpp"

namespace tiltbench::drv {

void PromptFixture::attach(Inclinometer* inclinometer, PromptListener* listener) {
    std::lock_guard<std::mutex> lock(mu_);
    incl_ = inclinometer;
    listener_ = listener;
}

// Close prompt `id` if it is still the open one, and tell the listener —
// never with mu_ held: the listener may call confirm() or abort() back.
void PromptFixture::finish(std::uint64_t id, const std::string& outcome) {
    PromptListener* listener = nullptr;
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (!prompt_ || prompt_->id != id) return;
        prompt_.reset();
        listener = listener_;
    }
    if (listener) listener->prompt_closed(id, outcome);
}

std::uint64_t next_prompt_id() {
    static std::atomic<std::uint64_t> next{1};
    return next++;
}

void PromptFixture::move_to(double angle_deg, const Io& io) {
    if (!open_) throw DriverError(ErrorKind::disconnected, name(), "not open");
    io.check(name(), "prompt");
    std::optional<std::uint64_t> superseded;
    Prompt p;
    PromptListener* listener = nullptr;
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (prompt_) superseded = prompt_->id;
        p.id = next_prompt_id();
        char text[96];
        std::snprintf(text, sizeof text, "Tilt to %+.1f deg and hold", angle_deg);
        p.text = text;
        p.target_deg = angle_deg;
        p.tolerance_deg = s_.tolerance_deg;
        p.settle_s = s_.settle_s;
        prompt_ = p;
        answer_ = Answer::none;
        listener = listener_;
    }
    if (listener && superseded) listener->prompt_closed(*superseded, "superseded");
    if (listener) listener->prompt_opened(p);
    if (hand_) hand_(angle_deg);
}

void PromptFixture::wait_in_position(const Io& io) {
    Prompt p;
    Inclinometer* incl = nullptr;
    PromptListener* listener = nullptr;
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (!prompt_) return;  // nothing asked
        p = *prompt_;
        incl = incl_;
        listener = listener_;
    }
    auto fail = [&](ErrorKind kind, const std::string& outcome, const std::string& what) {
        finish(p.id, outcome);
        throw DriverError(kind, name(), what);
    };
    char missed[120];
    std::snprintf(missed, sizeof missed, "the operator did not reach %+.1f deg before the deadline", p.target_deg);
    SettleWindow window(p.settle_s);  // the readings within tolerance
    for (;;) {
        Answer answer;
        bool still_open;
        {
            std::lock_guard<std::mutex> lock(mu_);
            answer = answer_;
            still_open = prompt_ && prompt_->id == p.id;
        }
        if (answer == Answer::confirmed) return finish(p.id, "confirmed");
        if (answer == Answer::aborted) fail(ErrorKind::cancelled, "aborted", "the operator aborted the prompt");
        if (answer == Answer::stopped) fail(ErrorKind::cancelled, "stopped", "the fixture was stopped");
        if (!still_open) throw DriverError(ErrorKind::cancelled, name(), "the prompt was superseded");
        if (io.cancel.cancelled()) fail(ErrorKind::cancelled, "cancelled", "waiting for the operator: cancelled");
        if (io.expired()) fail(ErrorKind::timeout, "timeout", missed);
        if (!incl) {  // confirmation only
            io.clock.sleep_until_s(std::min(io.clock.now_s() + s_.poll_interval_s, io.deadline_s), io.cancel);
            continue;
        }
        TiltSample t;
        try {
            t = incl->read(io);
        } catch (const DriverError& e) {
            if (e.kind() == ErrorKind::cancelled) fail(ErrorKind::cancelled, "cancelled", "waiting for the operator: cancelled");
            if (e.kind() == ErrorKind::timeout && io.remaining_s() < 1.0) fail(ErrorKind::timeout, "timeout", missed);
            throw;  // the inclinometer failed: the engine sees its error
        }
        const bool within = std::fabs(t.angle_deg - p.target_deg) <= p.tolerance_deg;
        if (listener) listener->prompt_reading(p.id, t.angle_deg, within);
        if (!within) {
            window.clear();
            continue;
        }
        window.add(t.time_s, t.angle_deg);
        // Held when the readings' standard deviation over the settle time is within stability_deg.
        if (!window.spans() || window.size() < 2 || window.deviation() > s_.stability_deg) continue;
        return finish(p.id, "settled");
    }
}

void PromptFixture::stop(const Io&) {
    std::lock_guard<std::mutex> lock(mu_);
    if (prompt_) answer_ = Answer::stopped;
    if (hand_stop_) hand_stop_();
}

FixtureStatus PromptFixture::status(const Io&) {
    std::lock_guard<std::mutex> lock(mu_);
    FixtureStatus s;
    s.moving = prompt_.has_value();
    s.in_position = !s.moving;
    s.detail = prompt_ ? prompt_->text : "no prompt";
    return s;
}

bool PromptFixture::confirm(std::uint64_t id) {
    std::lock_guard<std::mutex> lock(mu_);
    // Answered already (the engine has not taken the point yet): a second
    // "done" is refused, not taken for a second point.
    if (!prompt_ || prompt_->id != id || answer_ != Answer::none) return false;
    answer_ = Answer::confirmed;
    return true;
}

bool PromptFixture::abort(std::uint64_t id) {
    std::lock_guard<std::mutex> lock(mu_);
    if (!prompt_ || prompt_->id != id) return false;
    answer_ = Answer::aborted;
    return true;
}

std::optional<Prompt> PromptFixture::current() const {
    std::lock_guard<std::mutex> lock(mu_);
    return prompt_;
}

std::unique_ptr<Device> make_prompt_fixture(const nlohmann::json& j, const std::string& path, BuildContext& ctx,
                                            std::vector<std::string>& errors) {
    json::ObjectReader r(j, path, errors);
    r.known("type");
    PromptSettings s;
    s.tolerance_deg = r.number_in("tolerance_deg", false, s.tolerance_deg, 0.001, 45.0);
    s.settle_s = r.number_in("settle_s", false, s.settle_s, 0.0, 600.0);
    s.stability_deg = r.number_in("stability_deg", false, s.stability_deg, 0.0, 45.0);
    s.poll_interval_s = r.number_in("poll_interval_s", false, s.poll_interval_s, 0.001, 10.0);
    // A simulated operator (demos, tests): tilts the simulated world to each
    // prompt's target plus error_deg at slew_deg_per_s, as soon as asked.
    std::optional<std::pair<double, double>> hand;  // slew, error
    if (const auto* op = r.object("simulated_operator", false)) {
        json::ObjectReader o(*op, r.path("simulated_operator"), errors);
        const double slew = o.number_in("slew_deg_per_s", false, 60.0, 0.1, 10000.0);
        const double error = o.number_in("error_deg", false, 0.0, -45.0, 45.0);
        o.reject_unknown();
        hand = {slew, error};
    }
    r.reject_unknown();
    auto f = std::make_unique<PromptFixture>(s);
    if (hand) {
        auto world = sim_world(ctx);
        auto m = world->motion();
        m.slew_deg_per_s = hand->first;
        m.ringing_deg = 0.0;
        world->set_motion(m);
        const double error = hand->second;
        f->set_simulated_operator([world, error](double target_deg) { world->move_to(target_deg + error); },
                                  [world] { world->stop(); });
    }
    return f;
}

}  // namespace tiltbench::drv
