// The operator fixture: a manual tilt plate. move_to() publishes a prompt
// ("Tilt to -92.0 deg and hold") to the listener the daemon provides;
// wait_in_position() completes when the inclinometer reads within tolerance
// and stays stable for the settle time, or when the operator confirms. It
// can be cancelled (Io's token), aborted by the operator, or stopped. One
// prompt at a time: a new move supersedes the open one.
#pragma once

#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>

#include "tiltbench/drivers/device.hpp"

namespace tiltbench::drv {

// What the operator is asked: "tilt" (a manual fixture's point: tilt to
// target_deg and hold) or "remount" (a campaign between runs: turn the
// devices to orientation_deg on the plate, then answer done).
struct Prompt {
    std::uint64_t id = 0;
    std::string text;
    double target_deg = 0.0;
    double tolerance_deg = 0.5;
    double settle_s = 2.0;
    std::string kind = "tilt";
    std::optional<int> orientation_deg;  // remount: where the devices go
};

// Prompt ids are unique in the process, whoever asks (fixture or campaign).
std::uint64_t next_prompt_id();

class PromptListener {
public:
    virtual ~PromptListener() = default;
    virtual void prompt_opened(const Prompt& p) = 0;
    // Each inclinometer reading while the operator tilts (for "now -91.4 deg").
    virtual void prompt_reading(std::uint64_t id, double angle_deg, bool within_tolerance) = 0;
    // outcome: settled, confirmed, aborted, cancelled, superseded, stopped, timeout
    virtual void prompt_closed(std::uint64_t id, const std::string& outcome) = 0;
};

struct PromptSettings {
    double tolerance_deg = 0.5;
    double settle_s = 2.0;
    double stability_deg = 0.05;  // max standard deviation of the readings over the settle time
    double poll_interval_s = 0.1; // between readings when there is no inclinometer rate to follow
};

class PromptFixture final : public Fixture {
public:
    explicit PromptFixture(PromptSettings s) : s_(s) {}
    // The daemon wires these after building the bench.
    void attach(Inclinometer* inclinometer, PromptListener* listener);
    // A simulated operator's hand: called with each prompt's target once it
    // is published, and on stop (config "simulated_operator", sim bench only).
    void set_simulated_operator(std::function<void(double)> tilt_to, std::function<void()> stop) {
        hand_ = std::move(tilt_to);
        hand_stop_ = std::move(stop);
    }

    void open(const Io&) override { open_ = true; }
    void close() override { open_ = false; }
    bool is_open() const override { return open_; }
    DeviceInfo describe() const override { return {"prompt", "", "operator", "", "", "manual"}; }

    void move_to(double angle_deg, const Io& io) override;
    void wait_in_position(const Io& io) override;
    void stop(const Io& io) override;
    FixtureStatus status(const Io& io) override;
    std::optional<double> speed_deg_per_s() const override { return 0.0; }  // the operator's hand: no motion timeout

    // From the operator (any thread). False when `id` is not the open prompt;
    // confirm also when it is answered already (a second "done" is no second point).
    bool confirm(std::uint64_t id);
    bool abort(std::uint64_t id);
    std::optional<Prompt> current() const;

private:
    enum class Answer { none, confirmed, aborted, stopped };
    void finish(std::uint64_t id, const std::string& outcome);

    PromptSettings s_;
    Inclinometer* incl_ = nullptr;
    PromptListener* listener_ = nullptr;
    bool open_ = false;
    mutable std::mutex mu_;
    std::optional<Prompt> prompt_;
    Answer answer_ = Answer::none;
    std::function<void(double)> hand_;
    std::function<void()> hand_stop_;
};

}  // namespace tiltbench::drv
