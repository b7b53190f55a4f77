// One point of a sweep (engine.hpp): its attempts with their retries, the
// move with its motion timeout, the settling and the sampling.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <thread>

#include "calls.hpp"
#include "results.hpp"
#include "run.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/daemon/log.hpp"
#include "tiltbench/drivers/settle.hpp"

namespace tiltbench::daemon {

using namespace calls;

// Runs `attempt` up to 1 + kRetries times (1 + kStallRetries once the
// fixture stalled). Any exception is a fault of that attempt (a device, the
// storage, a driver's bug): retried after a doubling backoff, then the run
// pauses with the reason, and resume starts again here.
Engine::Step Engine::with_retries(const std::string& what, const std::function<void()>& attempt) {
    std::string last_error;
    std::pair<std::string, std::string> source;  // device, kind of the last fault
    double backoff = kFirstBackoffS;
    int retries = kRetries;
    int k = 0;
    for (; k <= retries; ++k) {
        try {
            attempt();
            return Step::done;
        } catch (...) {
            last_error = fault_text(std::current_exception());
            source = fault_source(std::current_exception());
            core::Lock lock(mu_);
            ++metrics_.faults[source];
        }
        if (source.second == drv::to_string(drv::ErrorKind::stalled)) retries = std::min(retries, kStallRetries);
        {
            core::Lock lock(mu_);
            if (abort_requested_ || shutdown_) return Step::stop_requested;  // the attempt in progress is dropped
            if (k < retries) progress_.reason = last_error + strformat(" (retry %d of %d)", k + 1, retries);
        }
        if (k < retries) {
            const log::Scope scope({run_->id, source.first, ""});  // journald: DEVICE of the fault
            spdlog::warn("run {}: {}: {} (retry {} of {} in {:.1f} s)", run_->id, what, last_error, k + 1, retries, backoff);
            clock_.sleep_until_s(clock_.now_s() + backoff, cancel_);
            backoff *= 2;
        }
    }
    set_state(State::paused, what + strformat(" failed %d times: ", k) + last_error);
    return Step::halted;
}

Engine::Step Engine::take_point(int seq, double target) {
    const Run& run = *run_;
    const double timeout_s = station_.profile(run.profile_name)->point_timeout_s;
    {
        core::Lock lock(mu_);
        progress_.target_deg = target;
    }
    return with_retries(strformat("point %d at %+.2f deg", seq, target), [&] {
        const drv::Io io{clock_, clock_.now_s() + timeout_s, cancel_};
        set_state(State::moving);
        move_to_target(target, io);
        // Also after an operator's Enter at a prompt: the point is taken
        // where the hand came to rest, not while it still moves.
        set_state(State::settling);
        const double settle_from_s = clock_.now_s();
        settle(target, io);
        {
            const double took_s = clock_.now_s() - settle_from_s;
            core::Lock lock(mu_);
            ++metrics_.settle_count;
            metrics_.settle_sum_s += took_s;
            for (std::size_t b = 0; b < std::size(EngineMetrics::kSettleBucketsS); ++b)
                metrics_.settle_buckets[b] += took_s <= EngineMetrics::kSettleBucketsS[b];
        }
        set_state(State::sampling);
        const auto rows = sample_point(seq, target, io);
        store_.add_points(rows);  // the checkpoint
        {
            core::Lock lock(mu_);
            progress_.point = std::min(seq + 1, run.points_total);  // a point taken again is not one more of the plan
            progress_.angle_deg = rows.front().angle_deg;
            ++metrics_.points_taken;
        }
        publish();
    });
}

// After the last point, before the analysis: a point that was knocked while
// it was sampled (its angle readings scattered beyond the profile's
// vibration_limit_deg) or is an outlier of its sweep (est::find_outliers on
// the stored points, as the analysis sees them) is taken again, once, settled
// afresh, for every device of the run. Both readings stay in the record; the
// analysis uses the later one of a target and says why (channel_from_points,
// analyse.cpp; results::retake_reason). Idempotent: what to take again comes
// from the stored points, so a resume after a fault here takes only what is
// still missing.
Engine::Step Engine::retake_points(bool devices_ready) {
    Run& run = *run_;
    const double limit = vibration_limit_deg(run.profile_name);
    std::vector<std::pair<double, results::RetakeReason>> targets;
    auto add = [&](double target, results::RetakeReason why) {
        for (const auto& t : targets)
            if (t.first == target) return false;
        targets.emplace_back(target, why);
        return true;
    };
    int next_seq = run.points_total;
    for (const auto& m : run.members) {
        const auto pts = store_.points(m.sweep);
        std::map<double, int> taken;  // times each target was taken
        for (const auto& p : pts) {
            next_seq = std::max(next_seq, p.seq + 1);
            ++taken[p.target_deg];
        }
        for (const auto& p : pts)
            if (taken[p.target_deg] == 1 && results::knocked(p, limit) && add(p.target_deg, results::RetakeReason::vibration))
                spdlog::info("run {}: the point at {:+.2f} deg was knocked (angle readings scattered by {:.3f} deg, limit "
                             "{:.3f}): taking it again",
                             run.id, p.target_deg, p.angle_std_deg, limit);
        const auto prepared = est::prepare_sweep(channel_from_points(pts, station_.duts[m.dut].nominal_phase_deg,
                                                                 station_.inclinometer_identity.noise_deg));
        if (!prepared.sweep) continue;  // the analysis says why
        for (const auto& o : est::find_outliers(*prepared.sweep, est::SuiteOptions{}.outlier_threshold))
            for (const auto& p : pts)
                if (p.angle_deg == o.angle_deg && taken[p.target_deg] == 1 && add(p.target_deg, results::RetakeReason::outlier))
                    spdlog::info("run {}: {}'s point at {:+.2f} deg is an outlier (studentised residual {:+.1f}): taking it again",
                                 run.id, m.serial, p.target_deg, o.studentised);
    }
    if (targets.empty()) return Step::done;
    if (!devices_ready && !run_preflight()) return Step::halted;
    for (const auto& [target, why] : targets) {
        const auto step = take_point(next_seq++, target);
        if (step != Step::done) return step;
        core::Lock lock(mu_);
        ++(why == results::RetakeReason::vibration ? metrics_.points_retaken_vibration : metrics_.points_retaken_outlier);
    }
    return Step::done;
}

// How long a move to the target may take: from where the fixture says it is
// (else its last target, else the farthest of the profile's angles and 0),
// at the profile's move speed or else the fixture's own. None: a fixture
// moved by hand, or a speed nobody states.
std::optional<Engine::MotionLimit> Engine::motion_limit(double target_deg) {
    auto& f = *bench_.fixture;
    const auto& profile = *station_.profile(run_->profile_name);
    const auto own = f.speed_deg_per_s();
    if (own && *own <= 0.0) return std::nullopt;
    MotionLimit m;
    m.speed_from = profile.move_speed_deg_per_s ? "the profile's move_speed_deg_per_s" : "the fixture's speed";
    m.speed_deg_per_s = profile.move_speed_deg_per_s ? *profile.move_speed_deg_per_s : own.value_or(0.0);
    if (!(m.speed_deg_per_s > 0.0)) return std::nullopt;
    std::optional<double> from = last_target_deg_;
    try {
        if (const auto at = on(f, [&] { return f.status(drv::Io::within(clock_, kOpenTimeoutS, cancel_)); }).position_deg)
            from = *at;
    } catch (const drv::DriverError&) {
        // The move itself says what is wrong with the fixture; the distance is bounded below.
    }
    if (from) {
        m.distance_deg = std::fabs(target_deg - *from);
    } else {
        m.distance_deg = std::fabs(target_deg);
        for (const double a : profile.angles_deg) m.distance_deg = std::max(m.distance_deg, std::fabs(target_deg - a));
    }
    m.timeout_s = kMotionMargin * m.distance_deg / m.speed_deg_per_s + kMotionAllowanceS;
    return m;
}

// A move, in position within its motion timeout (motion_limit) or the
// fixture stalled (ErrorKind::stalled): a stuck stage pauses the run within
// two motion timeouts, not four point timeouts.
void Engine::move_to_target(double target_deg, const drv::Io& io) {
    auto& f = *bench_.fixture;
    const auto limit = motion_limit(target_deg);
    on(f, [&] { f.move_to(target_deg, io); });
    last_target_deg_ = target_deg;
    if (!limit) return on(f, [&] { f.wait_in_position(io); });
    const drv::Io motion_io{clock_, std::min(io.deadline_s, clock_.now_s() + limit->timeout_s), io.cancel};
    try {
        on(f, [&] { f.wait_in_position(motion_io); });
    } catch (const drv::DriverError& e) {
        if (e.kind() != drv::ErrorKind::timeout || motion_io.deadline_s >= io.deadline_s || io.cancel.cancelled()) throw;
        last_target_deg_.reset();  // where it stopped is not known
        throw drv::DriverError(drv::ErrorKind::stalled, f.name(),
                               strformat("stalled: not in position at %+.2f deg within its motion timeout of %.1f s "
                                         "(%.1f deg at %.1f deg/s, %s: %.1f x %.1f s + %.0f s) [%s]",
                                         target_deg, limit->timeout_s, limit->distance_deg, limit->speed_deg_per_s,
                                         limit->speed_from, kMotionMargin, limit->distance_deg / limit->speed_deg_per_s,
                                         kMotionAllowanceS, without_device(e).c_str()));
    }
}

// Settled: a window of readings whose standard deviation is within the
// profile's deviation and whose least-squares drift is within its rate
// (drivers/settle.hpp).
void Engine::settle(double target_deg, const drv::Io& io) {
    const auto& st = station_.profile(run_->profile_name)->settle;
    auto& incl = *bench_.inclinometer;
    const drv::Io settle_io{clock_, std::min(io.deadline_s, clock_.now_s() + st.timeout_s), io.cancel};
    drv::SettleWindow w(st.window_s);
    double spread = 0, drift = 0;
    for (;;) {
        if (settle_io.expired())
            throw drv::DriverError(drv::ErrorKind::timeout, incl.name(),
                                   strformat("did not settle at %+.2f deg within %.1f s (deviation %.3f deg, drift %.3f deg/s)",
                                             target_deg, st.timeout_s, spread, drift));
        const auto t = on(incl, [&] { return incl.read(settle_io); });
        beat();
        {
            core::Lock lock(mu_);
            progress_.angle_deg = t.angle_deg;
        }
        w.add(t.time_s, t.angle_deg);
        if (!w.spans() || w.size() < 3) continue;
        spread = w.deviation();
        drift = w.drift_per_s();
        if (spread <= st.max_deviation_deg && drift <= st.max_drift_deg_per_s) return;
    }
}

// Every channel and the inclinometer, N times each: one row per DUT.
std::vector<db::PointRow> Engine::sample_point(int seq, double target_deg, const drv::Io& io) {
    auto& acc = *bench_.accelerometer;
    auto& incl = *bench_.inclinometer;
    const std::size_t nch = acc.channel_count();
    std::vector<double> sum(nch, 0), sum_sq(nch, 0);
    double a_sum = 0, a_sq = 0;
    const int n = station_.profile(run_->profile_name)->samples_per_point;
    for (int k = 0; k < n; ++k) {
        beat();
        const auto s = on(acc, [&] { return acc.read(io); });
        if (s.volts.size() < nch)
            throw drv::DriverError(drv::ErrorKind::protocol, acc.name(),
                                   strformat("read %zu channel(s), %zu expected", s.volts.size(), nch));
        for (std::size_t c = 0; c < nch; ++c) {
            sum[c] += s.volts[c];
            sum_sq[c] += s.volts[c] * s.volts[c];
        }
        const double a = on(incl, [&] { return incl.read(io).angle_deg; });
        a_sum += a;
        a_sq += a * a;
    }
    auto stddev = [n](double s1, double s2) { return n > 1 ? std::sqrt(std::max(0.0, (s2 - s1 * s1 / n) / (n - 1))) : 0.0; };
    // The room, once per point: a configured sensor is an instrument of the run (its faults are the run's).
    std::optional<drv::EnvironmentSample> room;
    if (auto* env = bench_.environment.get()) room = on(*env, [&] { return env->read(io); });
    std::vector<db::PointRow> rows;
    for (const auto& m : run_->members) {
        const std::size_t c = station_.duts[m.dut].channel;
        if (c >= nch)
            throw drv::DriverError(drv::ErrorKind::configuration, acc.name(),
                                   strformat("DUT slot %s reads channel %zu of %zu", station_.duts[m.dut].slot.c_str(), c, nch));
        rows.push_back({m.sweep, seq, target_deg, a_sum / n, stddev(a_sum, a_sq), sum[c] / n, stddev(sum[c], sum_sq[c]), n, "",
                        room ? std::optional<double>(room->temperature_c) : std::nullopt, room ? room->humidity_pct : std::nullopt});
    }
    return rows;
}

}  // namespace tiltbench::daemon
