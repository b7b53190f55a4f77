// What the engine's files share of a driver call (internal): the retry
// and motion constants, a call that turns whatever a driver throws into a
// DriverError naming it, and what a fault says and who made it.
#pragma once

#include <exception>
#include <string>
#include <utility>

#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/drivers/error.hpp"

namespace tiltbench::daemon::calls {

inline constexpr int kRetries = 3;                 // attempts of a point after the first
inline constexpr double kFirstBackoffS = 0.5;      // doubled each retry
inline constexpr int kStallRetries = 1;            // a stalled fixture is tried once more, then the run pauses
// A move of d deg at v deg/s must be in position within its motion timeout
// kMotionMargin·d/v + kMotionAllowanceS (the ramps, the drive's in-position
// check, a status poll), however long point_timeout_s is.
inline constexpr double kMotionMargin = 1.5;
inline constexpr double kMotionAllowanceS = 5.0;
inline constexpr double kOpenTimeoutS = 5.0;

inline bool active(State s) {
    return s == State::preflight || s == State::moving || s == State::settling || s == State::sampling ||
           s == State::analysing || s == State::paused || s == State::aborting;
}

// What one failed attempt says, whatever was thrown.
inline std::string fault_text(const std::exception_ptr& ep) {
    try {
        std::rethrow_exception(ep);
    } catch (const drv::DriverError& e) {
        return e.what();
    } catch (const db::StoreError& e) {
        return std::string("the database refused: ") + e.what();
    } catch (const std::exception& e) {
        return std::string("unexpected error: ") + e.what();
    } catch (...) {
        return "unexpected error of an unknown type";
    }
}

// Who failed and how, for the fault counters: (device, kind).
inline std::pair<std::string, std::string> fault_source(const std::exception_ptr& ep) {
    try {
        std::rethrow_exception(ep);
    } catch (const drv::DriverError& e) {
        return {e.device(), drv::to_string(e.kind())};
    } catch (const db::StoreError&) {
        return {"database", "storage"};
    } catch (...) {
        return {"engine", "unexpected"};
    }
}

// What a driver said, without the "device: " its message begins with.
inline std::string without_device(const drv::DriverError& e) {
    const std::string what = e.what(), prefix = e.device() + ": ";
    return what.rfind(prefix, 0) == 0 ? what.substr(prefix.size()) : what;
}

// A driver call: whatever it throws that is not a DriverError (a bug in the
// driver, std::bad_alloc, ...) becomes one that names the device, so that it
// is a fault like any other (device.hpp states the rule).
template <class F>
auto on(drv::Device& d, F&& f) -> decltype(f()) {
    try {
        return f();
    } catch (const drv::DriverError&) {
        throw;
    } catch (const std::exception& e) {
        throw drv::DriverError(drv::ErrorKind::unexpected, d.name(), std::string("unexpected error in the driver: ") + e.what());
    } catch (...) {
        throw drv::DriverError(drv::ErrorKind::unexpected, d.name(), "unexpected error of an unknown type in the driver");
    }
}

}  // namespace tiltbench::daemon::calls
