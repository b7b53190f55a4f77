// The operator prompt waiting on a manual fixture, and the inclinometer's
// latest reading at it: written by the fixture's listener, read by
// GET /api/v1/prompt. Its lock is its own.
#pragma once

#include <cstdint>
#include <optional>
#include <utility>

#include "tiltbench/core/mutex.hpp"
#include "tiltbench/drivers/prompt.hpp"

namespace tiltbench::daemon {

class PromptSlot {
public:
    void open(const drv::Prompt& p) {
        core::Lock lock(mu_);
        prompt_ = p;
    }
    void reading(double angle_deg) {
        core::Lock lock(mu_);
        angle_deg_ = angle_deg;
    }
    void close(std::uint64_t id) {
        core::Lock lock(mu_);
        if (prompt_ && prompt_->id == id) prompt_.reset();
    }
    std::optional<std::pair<drv::Prompt, double>> waiting() const {
        core::Lock lock(mu_);
        if (!prompt_) return std::nullopt;
        return std::make_pair(*prompt_, angle_deg_);
    }

private:
    mutable core::Mutex mu_;
    std::optional<drv::Prompt> prompt_ TB_GUARDED_BY(mu_);
    double angle_deg_ TB_GUARDED_BY(mu_) = 0;
};

}  // namespace tiltbench::daemon
