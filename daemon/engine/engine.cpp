#include "tiltbench/drivers/prompt.hpp"
#include "tiltbench/daemon/engine.hpp"

#include "tiltbench/estimators/format.hpp"
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <nlohmann/json.hpp>

#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/estimators/reversal.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::daemon {

namespace {
constexpr int kRetries = 3;                 // attempts of a point after the first
constexpr double kFirstBackoffS = 0.5;      // doubled each retry
constexpr double kOpenTimeoutS = 5.0;

bool active(State s) {
    return s == State::preflight || s == State::moving || s == State::settling || s == State::sampling ||
           s == State::analysing || s == State::paused;
}
}  // namespace

const char* to_string(State s) {
    switch (s) {
        case State::idle: return "idle";
        case State::preflight: return "preflight";
        case State::moving: return "moving";
        case State::settling: return "settling";
        case State::sampling: return "sampling";
        case State::analysing: return "analysing";
        case State::paused: return "paused";
        case State::completed: return "completed";
        case State::failed: return "failed";
        case State::aborted: return "aborted";
        case State::interrupted: return "interrupted";
    }
    return "?";
}

Bench Bench::build(const config::Station& s, drv::Clock& clock, std::vector<std::string>& errors) {
    Bench b;
    b.ctx = std::make_unique<drv::BuildContext>(drv::BuildContext{clock, s.presets_dir, {}});
    b.fixture = drv::build<drv::Fixture>(drv::Role::fixture, s.fixture, "drivers.fixture", *b.ctx, errors);
    b.inclinometer = drv::build<drv::Inclinometer>(drv::Role::inclinometer, s.inclinometer, "drivers.inclinometer", *b.ctx, errors);
    b.accelerometer = drv::build<drv::Accelerometer>(drv::Role::accelerometer, s.accelerometer, "drivers.accelerometer", *b.ctx, errors);
    // A manual fixture settles on the inclinometer even before a listener (the REST API) is attached.
    if (auto* f = dynamic_cast<drv::PromptFixture*>(b.fixture.get()); f && b.inclinometer) f->attach(b.inclinometer.get(), nullptr);
    return b;
}

struct Engine::Run {
    std::int64_t id = 0;
    const config::Profile* profile = nullptr;
    std::vector<std::int64_t> sweeps;  // one per DUT slot used
    std::vector<std::string> devices;
    std::string part_number;
    std::optional<std::int64_t> partner_run;
    int next_seq = 0;
};

Engine::Engine(const config::Station& station, Bench& bench, db::Store& store, drv::Clock& clock, std::string version)
    : station_(station), bench_(bench), store_(store), clock_(clock), version_(std::move(version)) {
    thread_ = std::thread([this] { thread_main(); });
}

Engine::~Engine() { shutdown(); }

void Engine::on_progress(std::function<void(const Progress&)> f) {
    std::lock_guard<std::mutex> lock(mu_);
    listener_ = std::move(f);
}

Progress Engine::progress() const {
    std::lock_guard<std::mutex> lock(mu_);
    Progress p = progress_;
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
        std::lock_guard<std::mutex> lock(mu_);
        f = listener_;
        p = progress_;
        p.now_s = clock_.now_s();
    }
    if (f) f(p);
    cv_.notify_all();
}

void Engine::set_state(State s, const std::string& reason) {
    {
        std::lock_guard<std::mutex> lock(mu_);
        progress_.state = s;
        if (!reason.empty() || !active(s)) progress_.reason = reason;
    }
    publish();
}

std::vector<std::string> Engine::preflight() {
    std::vector<std::string> errors;
    const auto io = [&] { return drv::Io::within(clock_, kOpenTimeoutS); };
    drv::Device* devices[] = {bench_.fixture.get(), bench_.inclinometer.get(), bench_.accelerometer.get()};
    for (drv::Device* d : devices) {
        if (!d) {
            errors.push_back("a device of the bench was not built");
            continue;
        }
        try {
            d->open(io());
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
        std::lock_guard<std::mutex> lock(mu_);
        progress_ = Progress{};
        progress_.state = State::preflight;
        progress_.run_id = id;
        progress_.sweep_ids = run->sweeps;
        progress_.devices = run->devices;
        progress_.profile = run->profile->name;
        progress_.points_total = static_cast<int>(run->profile->angles_deg.size());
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

std::int64_t Engine::start(const SweepRequest& rq) {
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (active(progress_.state) || work_)
            throw EngineError(EngineError::Code::busy, "run " + std::to_string(progress_.run_id) + " is " + to_string(progress_.state));
    }
    const std::string profile_name = rq.profile.empty() ? station_.default_profile : rq.profile;
    const auto* profile = station_.profile(profile_name);
    if (!profile) throw EngineError(EngineError::Code::bad_request, "no profile '" + profile_name + "'");
    if (rq.devices.empty() || rq.devices.size() > station_.duts.size())
        throw EngineError(EngineError::Code::bad_request, "give 1 to " + std::to_string(station_.duts.size()) +
                                                              " devices (one per DUT slot), not " + std::to_string(rq.devices.size()));
    for (std::size_t i = 0; i < rq.devices.size(); ++i)
        for (std::size_t j = 0; j < i; ++j)
            if (rq.devices[i] == rq.devices[j])
                throw EngineError(EngineError::Code::bad_request, "device '" + rq.devices[i] + "' is listed twice");
    if (rq.lot.empty() || rq.part_number.empty())
        throw EngineError(EngineError::Code::bad_request, "a sweep needs a lot and a part number");
    if (rq.orientation_deg != 0 && rq.orientation_deg != 90 && rq.orientation_deg != 180 && rq.orientation_deg != 270)
        throw EngineError(EngineError::Code::bad_request, "orientation must be 0, 90, 180 or 270");
    auto run = std::make_unique<Run>();
    run->profile = profile;
    run->devices = rq.devices;
    run->part_number = rq.part_number;
    run->partner_run = rq.partner_run;
    try {
        if (rq.partner_run) store_.sweeps_of_run(*rq.partner_run);  // must exist
        const auto station = store_.ensure_station(station_.name);
        const auto fixture = store_.ensure_fixture(station, station_.fixture_name);
        const auto lot = store_.ensure_lot(rq.lot, rq.part_number);
        std::vector<std::int64_t> device_ids;
        for (const auto& serial : rq.devices) device_ids.push_back(store_.ensure_device(serial, lot, rq.part_number));
        db::RunInfo info{station, fixture, rq.operator_name, profile_name, json_text(station_.effective), version_, ""};
        run->id = store_.begin_run(info);
        for (std::size_t i = 0; i < device_ids.size(); ++i)
            run->sweeps.push_back(store_.begin_sweep({run->id, device_ids[i], station_.duts[i].slot, rq.orientation_deg,
                                                      std::nullopt, ""}));
    } catch (const db::NotFound& e) {
        throw EngineError(EngineError::Code::not_found, e.what());
    } catch (const db::StoreError& e) {
        throw EngineError(EngineError::Code::bad_request, e.what());
    }
    return hand_over(std::move(run));
}

std::int64_t Engine::resume_interrupted(std::int64_t run_id) {
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (active(progress_.state) || work_) throw EngineError(EngineError::Code::busy, "another run is in progress");
    }
    auto run = std::make_unique<Run>();
    run->id = run_id;
    std::vector<db::SweepRow> rows;
    try {
        rows = store_.sweeps_of_run(run_id);
    } catch (const db::NotFound& e) {
        throw EngineError(EngineError::Code::not_found, e.what());
    }
    for (const auto& r : rows) {
        if (r.status != "interrupted")
            throw EngineError(EngineError::Code::bad_request, "sweep " + std::to_string(r.id) + " of run " + std::to_string(run_id) +
                                                                  " is " + r.status + ", not interrupted");
        run->sweeps.push_back(r.id);
        run->devices.push_back(r.serial);
    }
    run->profile = station_.profile(rows.front().profile);
    if (!run->profile)
        throw EngineError(EngineError::Code::bad_request, "run " + std::to_string(run_id) + " used profile '" +
                                                              rows.front().profile + "', which this config does not have");
    run->part_number = rows.front().part_number;
    int next = static_cast<int>(run->profile->angles_deg.size());
    for (const auto& r : rows) next = std::min(next, store_.last_point_seq(r.id) + 1);
    run->next_seq = next;
    for (const auto& r : rows) store_.resume_sweep(r.id);
    return hand_over(std::move(run));
}

void Engine::pause() {
    std::lock_guard<std::mutex> lock(mu_);
    if (!active(progress_.state)) throw EngineError(EngineError::Code::not_paused, "no run in progress");
    pause_requested_ = true;
}

void Engine::resume() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (progress_.state != State::paused) throw EngineError(EngineError::Code::not_paused, "the run is not paused");
        pause_requested_ = false;
        work_ = true;
    }
    cv_.notify_all();
}

void Engine::abort(const std::string& reason) {
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (!active(progress_.state) && !work_) throw EngineError(EngineError::Code::not_paused, "no run in progress");
        abort_requested_ = true;
        abort_reason_ = reason;
        work_ = true;
        cancel_.cancel();
    }
    cv_.notify_all();
}

void Engine::shutdown() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (shutdown_ && !thread_.joinable()) return;
        shutdown_ = true;
        cancel_.cancel();
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
}

bool Engine::wait_idle(double timeout_s) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
        return !work_ && progress_.state != State::preflight && progress_.state != State::moving &&
               progress_.state != State::settling && progress_.state != State::sampling && progress_.state != State::analysing;
    });
}

void Engine::thread_main() {
    for (;;) {
        {
            std::unique_lock<std::mutex> lock(mu_);
            while (!work_ && !shutdown_) {
                beat();
                cv_.wait_for(lock, std::chrono::milliseconds(500));
            }
            if (shutdown_) break;
        }
        sweep_run();
        {
            std::lock_guard<std::mutex> lock(mu_);
            work_ = false;
        }
        cv_.notify_all();
    }
    // Stopping with a run in progress: it is interrupted, resumable later.
    std::vector<std::int64_t> sweeps;
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (run_ && active(progress_.state)) sweeps = run_->sweeps;
        if (!sweeps.empty()) progress_.state = State::interrupted;
    }
    for (auto id : sweeps) {
        try {
            store_.set_status(id, db::SweepStatus::interrupted, "the service stopped during the sweep");
        } catch (const db::StoreError&) {
        }
    }
    cv_.notify_all();
}

void Engine::sweep_run() {
    Run& run = *run_;
    const auto& angles = run.profile->angles_deg;
    for (int seq = run.next_seq; seq < static_cast<int>(angles.size()); ++seq) {
        bool pause = false, abort = false, stop = false;
        std::string reason;
        {
            std::lock_guard<std::mutex> lock(mu_);
            pause = pause_requested_;
            abort = abort_requested_;
            stop = shutdown_;
            reason = abort_reason_;
        }
        if (stop) return;
        if (abort) {
            try {
                bench_.fixture->stop(drv::Io::within(clock_, kOpenTimeoutS));
            } catch (const drv::DriverError&) {
            }
            for (auto id : run.sweeps) store_.set_status(id, db::SweepStatus::aborted, reason);
            set_state(State::aborted, reason);
            return;
        }
        if (pause) {
            run.next_seq = seq;
            set_state(State::paused, "paused by the operator");
            return;  // resume() sets work_ again
        }
        run.next_seq = seq;
        const auto result = take_point(seq);
        if (result == PointResult::stop_requested) {
            --seq;  // back to the top: abort or shutdown is handled there, this point again otherwise
            continue;
        }
        if (result == PointResult::halted) return;  // paused on a fault, or failed
        run.next_seq = seq + 1;
    }
    analyse();
}

Engine::PointResult Engine::take_point(int seq) {
    Run& run = *run_;
    const auto& prof = *run.profile;
    const double target = prof.angles_deg[static_cast<std::size_t>(seq)];
    {
        std::lock_guard<std::mutex> lock(mu_);
        progress_.target_deg = target;
    }
    std::string last_error;
    double backoff = kFirstBackoffS;
    for (int attempt = 0; attempt <= kRetries; ++attempt) {
        drv::Io io{clock_, clock_.now_s() + prof.point_timeout_s, cancel_};
        try {
            set_state(State::moving);
            bench_.fixture->move_to(target, io);
            bench_.fixture->wait_in_position(io);

            // Settle: a window of readings within the deviation, drifting less than the rate.
            set_state(State::settling);
            const auto& st = prof.settle;
            drv::Io settle_io{clock_, std::min(io.deadline_s, clock_.now_s() + st.timeout_s), cancel_};
            std::deque<std::pair<double, double>> w;
            double spread = 0, drift = 0;
            for (;;) {
                if (settle_io.expired()) {
                    std::string buf;
                    buf = strformat("did not settle at %+.2f deg within %.1f s (deviation %.3f deg, drift %.3f deg/s)",
                                  target, st.timeout_s, spread, drift);
                    throw drv::DriverError(drv::ErrorKind::timeout, bench_.inclinometer->name(), buf);
                }
                const auto t = bench_.inclinometer->read(settle_io);
                beat();
                {
                    std::lock_guard<std::mutex> lock(mu_);
                    progress_.angle_deg = t.angle_deg;
                }
                w.emplace_back(t.time_s, t.angle_deg);
                // Keep the shortest tail that still spans the window.
                while (w.size() > 2 && w[1].first <= t.time_s - st.window_s) w.pop_front();
                if (w.back().first - w.front().first < st.window_s || w.size() < 3) continue;
                // Standard deviation and least-squares slope over the window. (Not the
                // range: the range of many readings grows with their number.)
                double mt = 0, ma = 0;
                for (const auto& [ti, ai] : w) {
                    mt += ti / static_cast<double>(w.size());
                    ma += ai / static_cast<double>(w.size());
                }
                double sxy = 0, sxx = 0, saa = 0;
                for (const auto& [ti, ai] : w) {
                    sxy += (ti - mt) * (ai - ma);
                    sxx += (ti - mt) * (ti - mt);
                    saa += (ai - ma) * (ai - ma);
                }
                spread = std::sqrt(saa / static_cast<double>(w.size() - 1));
                drift = sxx > 0 ? std::fabs(sxy / sxx) : 0.0;
                if (spread <= st.max_deviation_deg && drift <= st.max_drift_deg_per_s) break;
            }

            // Sample every channel and the inclinometer, N times each.
            set_state(State::sampling);
            const std::size_t nch = bench_.accelerometer->channel_count();
            std::vector<double> sum(nch, 0), sum_sq(nch, 0);
            double a_sum = 0, a_sq = 0;
            const int n = prof.samples_per_point;
            for (int k = 0; k < n; ++k) {
                beat();
                const auto s = bench_.accelerometer->read(io);
                for (std::size_t c = 0; c < nch && c < s.volts.size(); ++c) {
                    sum[c] += s.volts[c];
                    sum_sq[c] += s.volts[c] * s.volts[c];
                }
                const double a = bench_.inclinometer->read(io).angle_deg;
                a_sum += a;
                a_sq += a * a;
            }
            auto stddev = [n](double s1, double s2) {
                return n > 1 ? std::sqrt(std::max(0.0, (s2 - s1 * s1 / n) / (n - 1))) : 0.0;
            };
            std::vector<db::PointRow> rows;
            for (std::size_t i = 0; i < run.sweeps.size(); ++i) {
                const std::size_t c = station_.duts[i].channel;
                rows.push_back({run.sweeps[i], seq, target, a_sum / n, stddev(a_sum, a_sq), sum[c] / n,
                                stddev(sum[c], sum_sq[c]), n, ""});
            }
            store_.add_points(rows);  // the checkpoint
            {
                std::lock_guard<std::mutex> lock(mu_);
                progress_.point = seq + 1;
                progress_.angle_deg = a_sum / n;
            }
            publish();
            return PointResult::committed;
        } catch (const drv::DriverError& e) {
            bool stopping;
            {
                std::lock_guard<std::mutex> lock(mu_);
                stopping = abort_requested_ || shutdown_;
            }
            if (stopping) return PointResult::stop_requested;  // the point in progress is dropped
            last_error = e.what();
            if (attempt < kRetries) {
                std::string buf;
                buf = strformat(" (retry %d of %d)", attempt + 1, kRetries);
                {
                    std::lock_guard<std::mutex> lock(mu_);
                    progress_.reason = last_error + buf;
                }
                clock_.sleep_until_s(clock_.now_s() + backoff, cancel_);
                backoff *= 2;
            }
        } catch (const db::StoreError& e) {
            for (auto id : run.sweeps) {
                try {
                    store_.set_status(id, db::SweepStatus::failed, e.what());
                } catch (const db::StoreError&) {
                }
            }
            set_state(State::failed, std::string("the database refused point ") + std::to_string(seq) + ": " + e.what());
            return PointResult::halted;
        }
    }
    std::string buf;
    buf = strformat("point %d at %+.2f deg failed %d times: ", seq, target, kRetries + 1);
    set_state(State::paused, buf + last_error);
    return PointResult::halted;
}

void Engine::analyse() {
    Run& run = *run_;
    set_state(State::analysing);
    const auto* limit = station_.limit(run.part_number);
    bool any_failed = false;
    for (std::size_t i = 0; i < run.sweeps.size(); ++i) {
        const auto id = run.sweeps[i];
        try {
            const auto pts = store_.points(id);
            est::Channel ch;
            ch.nominal_phase_deg = station_.duts[i].nominal_phase_deg;
            for (const auto& p : pts) {
                ch.angle_deg.push_back(p.angle_deg);
                ch.output_v.push_back(p.output_v);
                ch.output_std_v.push_back(std::max(p.output_std_v, 1e-12));
                ch.sample_count.push_back(p.samples);
            }
            const auto prepared = est::prepare_sweep(ch);
            if (!prepared.sweep) {
                store_.set_status(id, db::SweepStatus::failed, "the data cannot be analysed: " + prepared.error.message);
                any_failed = true;
                continue;
            }
            const auto a = est::analyze_channel(*prepared.sweep);
            if (a.input_error) {
                store_.set_status(id, db::SweepStatus::failed, "the data cannot be analysed: " + a.input_error->message);
                any_failed = true;
                continue;
            }
            std::vector<db::EstimateRow> rows;
            for (const auto& e : a.estimates) {
                db::EstimateRow r;
                r.estimator = e.estimator;
                r.ok = e.ok;
                if (e.ok) r.misalignment_deg = e.misalignment_deg;
                if (e.ok && std::isfinite(e.uncertainty_deg)) r.uncertainty_deg = e.uncertainty_deg;
                auto j = estimate_json(e);
                j["noise_v"] = a.noise_v;
                j["crb_deg"] = a.crb.crb_deg;
                r.result_json = json_text(j);
                rows.push_back(std::move(r));
            }
            std::optional<db::Verdict> verdict;
            if (limit) {
                const auto* judged = a.find(limit->estimator);
                db::Verdict v{false, limit->max_abs_misalignment_deg, limit->estimator, std::nullopt};
                if (judged && judged->ok) {
                    v.misalignment_deg = judged->misalignment_deg;
                    v.pass = std::fabs(judged->misalignment_deg) <= limit->max_abs_misalignment_deg;
                }
                verdict = v;
            }
            // Reversal: the same device in the partner run, turned 180°.
            if (run.partner_run) {
                const auto here = store_.sweep(id);
                for (const auto& other : store_.sweeps_of_run(*run.partner_run)) {
                    if (other.device_id != here.device_id || other.status != "completed") continue;
                    if (std::abs(other.orientation_deg - here.orientation_deg) != 180) continue;
                    const auto* mine = a.find(est::kSineFit);
                    std::optional<db::EstimateRow> theirs;
                    for (const auto& r : store_.estimates(other.id))
                        if (r.estimator == est::kSineFit && r.ok && r.misalignment_deg && r.uncertainty_deg) theirs = r;
                    if (!mine || !mine->ok || !theirs) break;
                    // E₁ is the 0° (or 90°) orientation.
                    const bool first = here.orientation_deg < other.orientation_deg;
                    const double e1 = first ? mine->misalignment_deg : *theirs->misalignment_deg;
                    const double u1 = first ? mine->uncertainty_deg : *theirs->uncertainty_deg;
                    const double e2 = first ? *theirs->misalignment_deg : mine->misalignment_deg;
                    const double u2 = first ? *theirs->uncertainty_deg : mine->uncertainty_deg;
                    const auto rv = est::combine_reversal(e1, u1, e2, u2);
                    nlohmann::json j = {{"partner_sweep_id", other.id},
                                        {"device_misalignment_deg", rv.device_misalignment_deg},
                                        {"device_uncertainty_deg", rv.device_uncertainty_deg},
                                        {"fixture_offset_deg", rv.fixture_offset_deg},
                                        {"fixture_uncertainty_deg", rv.fixture_uncertainty_deg}};
                    rows.push_back({"reversal", true, rv.device_misalignment_deg, rv.device_uncertainty_deg, json_text(j)});
                    const auto fixture = store_.ensure_fixture(store_.ensure_station(station_.name), station_.fixture_name);
                    store_.record_fixture_offset(fixture, rv.fixture_offset_deg, rv.fixture_uncertainty_deg, id, other.id);
                    break;
                }
            }
            store_.complete_sweep(id, rows, verdict);
        } catch (const db::StoreError& e) {
            any_failed = true;  // complete_sweep marked it failed
        }
    }
    set_state(any_failed ? State::failed : State::completed, any_failed ? "a sweep could not be analysed or stored" : "");
}

}  // namespace tiltbench::daemon
