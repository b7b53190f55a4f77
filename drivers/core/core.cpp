#include <algorithm>
#include <chrono>
#include <cmath>
#include <thread>

#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/io.hpp"

namespace tiltbench::drv {

const char* to_string(ErrorKind kind) {
    switch (kind) {
        case ErrorKind::timeout: return "timeout";
        case ErrorKind::disconnected: return "disconnected";
        case ErrorKind::protocol: return "protocol";
        case ErrorKind::device_exception: return "device_exception";
        case ErrorKind::configuration: return "configuration";
        case ErrorKind::cancelled: return "cancelled";
        case ErrorKind::unexpected: return "unexpected";
        case ErrorKind::stalled: return "stalled";
    }
    return "unknown";
}

double SteadyClock::now_s() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

bool SteadyClock::sleep_until_s(double t_s, const CancelToken& cancel) {
    constexpr double kSliceS = 0.01;  // how often a sleep looks at its cancel token
    for (;;) {
        if (cancel.cancelled()) return false;
        const double left = t_s - now_s();
        if (left <= 0.0) return true;
        std::this_thread::sleep_for(std::chrono::duration<double>(std::min(left, kSliceS)));
    }
}

double VirtualClock::now_s() const {
    std::lock_guard<std::mutex> lock(mu_);
    return now_;
}

bool VirtualClock::sleep_until_s(double t_s, const CancelToken& cancel) {
    if (cancel.cancelled()) return false;
    std::lock_guard<std::mutex> lock(mu_);
    if (t_s > now_) now_ = t_s;
    return true;
}

void VirtualClock::advance_s(double dt_s) {
    std::lock_guard<std::mutex> lock(mu_);
    now_ += dt_s;
}

void Io::check(const std::string& device, const std::string& what) const {
    if (cancel.cancelled()) throw DriverError(ErrorKind::cancelled, device, what + ": cancelled");
    if (expired()) throw DriverError(ErrorKind::timeout, device, what + ": deadline passed");
}

double Io::next_sample(double& last_s, double period_s, const std::string& device) const {
    const double next = std::max(clock.now_s(), last_s + period_s);
    if (next > deadline_s) throw DriverError(ErrorKind::timeout, device, "read: no sample before the deadline");
    if (!clock.sleep_until_s(next, cancel)) check(device, "read");
    last_s = next;
    return next;
}

}  // namespace tiltbench::drv
