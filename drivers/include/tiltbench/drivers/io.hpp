// Time, deadlines and cancellation passed into every driver I/O call.
// Time is injectable: the simulated bench runs on a VirtualClock, so tests
// run whole sweeps without sleeping.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

namespace tiltbench::drv {

// Cooperative cancellation: copies share one flag; nothing is ever killed.
class CancelToken {
public:
    CancelToken() : flag_(std::make_shared<std::atomic<bool>>(false)) {}
    void cancel() const { flag_->store(true); }
    bool cancelled() const { return flag_->load(); }

private:
    std::shared_ptr<std::atomic<bool>> flag_;
};

class Clock {
public:
    virtual ~Clock() = default;
    virtual double now_s() const = 0;  // monotonic seconds
    // Sleep until t (or until cancelled); returns false when cancelled.
    virtual bool sleep_until_s(double t_s, const CancelToken& cancel) = 0;
};

// The steady clock of the machine; sleeps in short slices to notice cancellation.
class SteadyClock final : public Clock {
public:
    double now_s() const override;
    bool sleep_until_s(double t_s, const CancelToken& cancel) override;
};

// Virtual time: sleeping advances the clock at once.
class VirtualClock final : public Clock {
public:
    explicit VirtualClock(double start_s = 0.0) : now_(start_s) {}
    double now_s() const override;
    bool sleep_until_s(double t_s, const CancelToken& cancel) override;
    void advance_s(double dt_s);

private:
    mutable std::mutex mu_;
    double now_;
};

// What every I/O call takes: the clock, an absolute deadline, a cancel token.
// A request-latency histogram (Prometheus buckets, cumulative), filled by a
// link's every transaction and read by GET /metrics: one per Modbus bus.
// The clock is the Io's (virtual in virtual time).
class LatencyHistogram {
public:
    static constexpr double kBucketsS[] = {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5};
    static constexpr std::size_t kBuckets = sizeof(kBucketsS) / sizeof(kBucketsS[0]);
    struct Counts {
        std::uint64_t le[kBuckets] = {};  // requests that took at most kBucketsS[i]
        std::uint64_t count = 0, failed = 0;
        double sum_s = 0;
    };
    void observe(double seconds, bool ok) {
        std::lock_guard<std::mutex> lock(mu_);
        for (std::size_t i = 0; i < kBuckets; ++i)
            if (seconds <= kBucketsS[i]) ++c_.le[i];
        ++c_.count;
        if (!ok) ++c_.failed;
        c_.sum_s += seconds;
    }
    Counts snapshot() const {  // consistent: no bucket above the count
        std::lock_guard<std::mutex> lock(mu_);
        return c_;
    }

private:
    mutable std::mutex mu_;
    Counts c_;
};

struct Io {
    Clock& clock;
    double deadline_s;
    CancelToken cancel;

    static Io within(Clock& clock, double timeout_s, CancelToken cancel = {}) {
        return {clock, clock.now_s() + timeout_s, std::move(cancel)};
    }
    double remaining_s() const { return deadline_s - clock.now_s(); }
    bool expired() const { return remaining_s() <= 0.0; }
    // Throws DriverError(cancelled) or (timeout) naming `device` and `what`.
    void check(const std::string& device, const std::string& what) const;
    // Pace reads of an instrument that updates every `period_s`: wait for the
    // next sample after `last_s` (updated), or throw timeout if it comes after
    // the deadline. Returns the sample's time.
    double next_sample(double& last_s, double period_s, const std::string& device) const;
};

}  // namespace tiltbench::drv
