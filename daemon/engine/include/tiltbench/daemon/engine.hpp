// The sweep engine: an explicit state machine that drives the fixture,
// waits for the inclinometer to settle, samples every channel, commits each
// point, and at the end runs every estimator on every DUT and stores the
// estimates and the verdict.
//
//   idle → preflight → (moving → settling → sampling)* → analysing → completed
//   paused, failed, aborted, interrupted on the side; aborting while the
//   database refuses an abort (a full disk): kept, written once it takes it.
//
// Pause completes the current point; resume continues from the last
// committed point, also after a restart (interrupted runs).
//
// A run can always be finished. Every fault — anything a driver throws, any
// refusal of the storage (busy, locked, full, I/O, read-only) — is retried
// with backoff; if it persists the run pauses with the reason (logged), and
// resume tries again once it is cleared. Analysis is idempotent: a sweep
// whose points are all in but whose estimates are not (a crash, a full disk
// while analysing) is analysed again by resume, by analyse_run(), and at
// start-up. Only a fault the engine cannot attribute (a bug) fails the run,
// caught at the top of the engine thread: the service keeps answering.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <iterator>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "tiltbench/config/config.hpp"
#include "tiltbench/core/mutex.hpp"
#include "tiltbench/db/run_state.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/drivers/registry.hpp"

namespace tiltbench::est {
struct Sweep;  // estimators/sweep.hpp
}

namespace tiltbench::daemon {

namespace results {
struct Partner;  // engine/results.hpp
struct Outputs;
struct Inputs;
}

enum class State { idle, preflight, moving, settling, sampling, analysing, paused, aborting, completed, failed, aborted, interrupted };
inline constexpr State kStates[] = {State::idle,    State::preflight, State::moving,    State::settling,
                                    State::sampling, State::analysing, State::paused,    State::aborting,
                                    State::completed, State::failed,   State::aborted,   State::interrupted};
const char* to_string(State s);
// A run in this state has ended: completed, failed, aborted or interrupted.
constexpr bool ended(State s) {
    return s == State::completed || s == State::failed || s == State::aborted || s == State::interrupted;
}

// The devices of a station, built from its config.
struct Bench {
    std::unique_ptr<drv::BuildContext> ctx;
    std::unique_ptr<drv::Fixture> fixture;
    std::unique_ptr<drv::Inclinometer> inclinometer;
    std::unique_ptr<drv::Accelerometer> accelerometer;
    std::unique_ptr<drv::EnvironmentSensor> environment;  // none unless the config names one
    static Bench build(const config::Station& station, drv::Clock& clock, std::vector<std::string>& errors);
};

struct SweepRequest {
    // The serials. With `slots` empty, in the station's DUT slot order, "" leaving a slot empty
    // (the REST array form); else devices[i] sits in the slot named slots[i] (the object form).
    std::vector<std::string> devices;
    std::string lot, part_number, profile, operator_name;
    int orientation_deg = 0;
    std::optional<std::int64_t> partner_run;  // the run of the same devices turned 180°
    // false: sweep a part with no spec limit, with no verdict (recorded on the run).
    bool verdict = true;
    // Why the run may go ahead with an instrument's calibration overdue ('' refuses it).
    std::string calibration_override;
    // A campaign's run (Campaigns sets it): the campaign's orientations in sweep order, this run's step
    // and the runs of the steps before. Its devices' determinations wait for the campaign's last run.
    struct CampaignStep {
        std::optional<std::int64_t> campaign_id;  // none for the first step (recorded just after it starts)
        std::vector<int> orientations_deg;
        int step = 0;
        std::vector<std::int64_t> earlier_runs;
    };
    std::optional<CampaignStep> campaign{};
    std::vector<std::string> slots{};  // see devices
    std::string started_by{};          // the user whose request it is (the API's; recorded on the run)
    // Whom the items are measured for and how they came in (their certificates say it): the
    // customer, the date received (YYYY-MM-DD) and the items' condition on receipt. '': not given.
    std::string customer{}, received_date{}, item_condition{};
};

class EngineError : public std::runtime_error {
public:
    enum class Code { busy, bad_request, not_found, not_paused, unavailable /* the storage refused */ };
    EngineError(Code c, const std::string& what) : std::runtime_error(what), code_(c) {}
    Code code() const { return code_; }

private:
    Code code_;
};

// The reason of a pause the operator asked for (any other pause is a fault's).
inline constexpr const char* kPausedByOperator = "paused by the operator";

struct Progress {
    State state = State::idle;
    std::int64_t run_id = 0;
    std::vector<std::int64_t> sweep_ids;
    std::vector<std::string> devices;
    std::string profile;
    int point = 0;         // points committed
    int points_total = 0;
    double target_deg = 0, angle_deg = 0;
    std::string reason;    // why paused / failed / aborted
    double started_s = 0, now_s = 0;
};

// What the engine has done since the service started, for GET /metrics:
// counters only grow (Prometheus counters), the settle times are a histogram
// (seconds on the engine's clock from in position to settled).
struct EngineMetrics {
    std::uint64_t points_taken = 0;
    std::uint64_t points_retaken_outlier = 0;    // taken again: an outlier of its sweep (Engine::retake_points)
    std::uint64_t points_retaken_vibration = 0;  // taken again: knocked while sampled (Engine::retake_points)
    std::map<std::string, std::uint64_t> runs_ended;  // by final state: completed, failed, aborted, interrupted
    // Faults of an attempt (each retried one counts): (device, kind) -> count; the
    // database is device "database", kind "storage"; a non-driver error "engine", "unexpected".
    std::map<std::pair<std::string, std::string>, std::uint64_t> faults;
    static constexpr double kSettleBucketsS[] = {0.1, 0.25, 0.5, 1, 2, 5, 10, 20, 60};
    std::uint64_t settle_buckets[std::size(kSettleBucketsS)] = {};  // cumulative counts: settled within le
    std::uint64_t settle_count = 0;
    double settle_sum_s = 0;
};

// The state of a stored run that this station's engine is not running: the
// records' one rule (db/run_state.hpp), where "running" means no engine holds
// it any more, so interrupted (the next open marks its sweeps so). The live
// engine's state wins while it runs the run. The lab's service, which has no
// engine, says the rule's word as it is.
std::string stored_run_state(const std::vector<db::SweepRow>& sweeps);
std::string station_run_state(db::RunState stored);

class Engine {
public:
    Engine(const config::Station& station, Bench& bench, db::Store& store, drv::Clock& clock, std::string software_version);
    ~Engine();
    Engine(const Engine&) = delete;
    Engine& operator=(const Engine&) = delete;

    // Connect every driver and report all failures at once (empty: ready).
    std::vector<std::string> preflight();
    // Begin a run (returns its id); the engine thread sweeps it.
    std::int64_t start(const SweepRequest& request);
    // What start() checks of a request before it stores anything (profile,
    // devices, lot and part, orientation, spec limit, calibrations due);
    // EngineError (bad_request) naming the problem. Its profile.
    const config::Profile* check_request(const SweepRequest& request) const;
    // Continue a run left interrupted (the service stopped during it): its
    // interrupted sweeps from their last committed point (its completed ones
    // stay as they are), then their analysis.
    std::int64_t resume_interrupted(std::int64_t run_id);
    // Analyse again the sweeps of a run whose points are all in but whose
    // estimates are not (interrupted, or failed before its estimates were
    // stored). No fixture moves. EngineError when there is none such.
    std::int64_t analyse_run(std::int64_t run_id);
    // Runs whose points are all in and whose analysis a stop cut off: what
    // start-up finishes.
    std::vector<std::int64_t> runs_awaiting_analysis();
    void pause();
    void resume();
    void abort(const std::string& reason = "aborted by the operator");
    // SIGTERM: drop the point in progress, mark the run interrupted, stop.
    void shutdown();
    Progress progress() const;
    State state() const;  // progress().state, without copying the rest
    // Why the station is not idle ("run 12 is sampling", a paused run too), or "" when no run is in progress.
    std::string busy_reason() const;
    // A config reload's claim on an idle engine: "" and no start is taken
    // until reopen() (the reload's end), else why not. Atomic with start():
    // a start in flight finishes first, then counts as busy.
    std::string close_for_reload();
    void reopen();
    EngineMetrics metrics() const;
    // Block until the run is no longer moving/settling/sampling/analysing (or timeout); true if so.
    bool wait_idle(double timeout_s);
    // Block until run `run_id` has ended (completed, failed, aborted or
    // interrupted; a paused run has not) or timeout: its state, or none.
    std::optional<State> wait_run_end(std::int64_t run_id, double timeout_s);
    // Monotonic time (steady clock, s) of the engine loop's last sign of life:
    // the service pings the systemd watchdog only while this is fresh.
    double heartbeat_s() const { return heartbeat_s_.load(); }
    // Called on every state change and committed point (from the engine thread).
    void on_progress(std::function<void(const Progress&)> f);

private:
    struct Run;
    enum class Step { done, stop_requested, halted };
    std::unique_ptr<Run> continuation(std::int64_t run_id, bool analyse_only);
    std::int64_t hand_over(std::unique_ptr<Run> run);
    std::string unknown_part(const std::string& part) const;
    // Each device of a request with its DUT slot (an index into station_.duts), in slot order; EngineError
    // (bad_request) naming every unknown slot, a slot given twice, a serial given twice or none at all.
    struct Placed {
        std::size_t dut = 0;
        std::string serial;
    };
    std::vector<Placed> placed(const SweepRequest& rq) const;
    std::map<std::string, std::int64_t> reversal_partners(std::int64_t partner_run, const SweepRequest& rq,
                                                          const std::vector<Placed>& devices);
    std::string overdue_calibrations(const std::string& today) const;
    void thread_main();
    void sweep_run();
    bool run_preflight();
    void finish_aborted(const std::string& reason);
    bool write_abort();  // the abort kept in abort_pending_, into the store: true once it is there
    void fail_run(const std::string& reason);
    Step with_retries(const std::string& what, const std::function<void()>& attempt);
    Step take_point(int seq, double target_deg);
    Step retake_points(bool devices_ready);
    double vibration_limit_deg(const std::string& profile_name) const;
    void move_to_target(double target_deg, const drv::Io& io);
    struct MotionLimit {
        double timeout_s = 0, distance_deg = 0, speed_deg_per_s = 0;
        const char* speed_from = "";  // "the profile" or "the fixture"
    };
    std::optional<MotionLimit> motion_limit(double target_deg);
    void settle(double target_deg, const drv::Io& io);
    std::vector<db::PointRow> sample_point(int seq, double target_deg, const drv::Io& io);
    Step analyse();
    std::string analyse_members();  // "": stored; else why it paused (gravity_inconsistency) and nothing was
    std::string gravity_inconsistency(const results::Inputs& in, const std::vector<est::Sweep>& swept);
    results::Partner partner_estimate(std::int64_t partner_sweep, const std::string& method);
    std::vector<db::Determination> determinations_of(const results::Outputs& judged);
    std::optional<db::Determination> unanalysable_determination(std::int64_t sweep_id, const results::Inputs& run_in,
                                                                const std::string& why);
    void set_state(State s, const std::string& reason = "");
    void publish();

    const config::Station& station_;
    Bench& bench_;
    db::Store& store_;
    drv::Clock& clock_;
    std::string version_;

    // start, resume_interrupted, analyse_run: one at a time. They write
    // through store_ from the caller's thread while no run is in progress
    // (each refuses when one is), so the engine thread is not in it then.
    core::Mutex calls_mu_;
    // What the engine thread and the callers share (the rest is the engine
    // thread's, or handed over under it: run_).
    mutable core::Mutex mu_;
    core::Condition cv_;
    Progress progress_ TB_GUARDED_BY(mu_);
    // A run being started: stored, not yet handed to the engine thread. Its
    // progress reads "preflight", never the stored rule's "interrupted" (a
    // running run with no engine on it).
    std::int64_t starting_run_ TB_GUARDED_BY(mu_) = 0;
    bool starting() const TB_REQUIRES(mu_) { return starting_run_ && progress_.run_id != starting_run_; }
    bool closed_ TB_GUARDED_BY(mu_) = false;  // close_for_reload(): starts are refused
    EngineMetrics metrics_ TB_GUARDED_BY(mu_);
    std::unique_ptr<Run> run_;
    bool pause_requested_ TB_GUARDED_BY(mu_) = false;
    bool abort_requested_ TB_GUARDED_BY(mu_) = false;
    bool shutdown_ TB_GUARDED_BY(mu_) = false;
    bool work_ TB_GUARDED_BY(mu_) = false;
    std::string abort_reason_ TB_GUARDED_BY(mu_);
    // An abort the database refused (a full disk): its reason and time, written
    // by write_abort() from the engine thread's idle loop until it takes it.
    std::optional<std::string> abort_pending_;
    std::string abort_utc_;
    std::optional<double> last_target_deg_;  // the fixture's last commanded target (engine thread)
    drv::CancelToken cancel_;
    std::function<void(const Progress&)> listener_ TB_GUARDED_BY(mu_);
    std::atomic<double> heartbeat_s_{0.0};
    void beat();
    std::thread thread_;
};

}  // namespace tiltbench::daemon
