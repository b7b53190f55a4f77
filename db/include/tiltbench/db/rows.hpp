// The records' rows and their errors: the plain types the station's Store
// and the lab database (records.hpp) both read and write. No I/O here.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace tiltbench::db {


// Every failure names what was being done and SQLite's reason
// ("insert points of sweep 42: database or disk is full").
class StoreError : public std::runtime_error {
public:
    StoreError(const std::string& what, int sqlite_code = 0, bool disk_full = false)
        : std::runtime_error(what), code_(sqlite_code), disk_full_(disk_full) {}
    int sqlite_code() const { return code_; }  // extended result code, 0 for input errors
    // A fault of the storage (busy or locked, full, I/O, read-only, damaged),
    // not of the data: the same write may succeed later.
    bool is_storage_fault() const;
    // The file's disk (or its quota, or max_page_count) is full: SQLITE_FULL,
    // or an I/O error with ENOSPC/EDQUOT or under 1 MiB free beside the
    // file. The message then says "disk full" and the bytes free.
    bool disk_full() const { return disk_full_; }

private:
    int code_;
    bool disk_full_;
};

// An id, serial or lot name that is not in the database.
class NotFound : public StoreError {
public:
    using StoreError::StoreError;
};

// The file fails SQLite's integrity check: refused at open, nothing written.
class Damaged : public StoreError {
public:
    using StoreError::StoreError;
};

inline constexpr int kLatestSchema = 14;
inline constexpr std::size_t kMaxTextBytes = 256;  // serials, lot and station names

enum class SweepStatus { running, completed, aborted, failed, interrupted };
const char* to_string(SweepStatus s);
std::optional<SweepStatus> sweep_status(std::string_view text);  // the stored word back

struct OpenOptions {
    int schema_version = kLatestSchema;  // migrate up to this (tests make old databases)
    bool read_only = false;
    int busy_timeout_ms = 5000;
    // true: synchronous=FULL, a commit survives power loss. false: OFF, for
    // bulk loads only (a crash of the machine may lose recent commits).
    bool durable = true;
    // With durable: false takes synchronous=NORMAL, WAL's commit without its
    // fsync (safe from corruption; a power cut may lose the last commits),
    // for writes that a loss only repeats: a publisher's place and kept
    // messages (lost, it sends those events again under their ids).
    bool fsync_each_commit = true;
    // PRAGMA quick_check before anything is written: a damaged file is
    // refused (Damaged) and left as it was. O(size of the file).
    bool check = true;
    // Used by one thread at a time (a pooled reader): SQLite's own locking of
    // the connection is left out (SQLITE_OPEN_NOMUTEX).
    bool one_thread = false;
    // Another connection beside the service's (the replicator): sweeps found
    // running are the service's own, left as they are.
    bool mark_interrupted = true;
};

// ---- replication (schema 7; the outbox is in db/migrations/007_outbox.sql) ----
// A table the stations send to the lab database: the columns that make a
// row's key and the ones that may change (a sweep's status); the lab
// database keeps one row per station and key, with the station's columns.
struct ReplicatedTable {
    std::string name;
    std::vector<std::string> key, changing;
};
// Every replicated table, parents before children (each row's key is in
// the outbox; lot_latest is an index, rebuilt from the sweeps, not sent).
const std::vector<ReplicatedTable>& replicated_tables();
// The outbox's oldest entries, with their rows as they are now, all read
// in one snapshot. Values as text: integers in decimal, reals with 17
// significant digits (exact), NULL as nullopt.
struct OutboxBatch {
    std::int64_t last_seq = 0;  // send, then outbox_sent(last_seq)
    std::int64_t entries = 0;   // outbox entries it covers (an entry of a row changed twice shares its row)
    // A column's declared type on the station (and so on the lab: bigint,
    // double precision, text); an untyped column is text.
    enum class ColumnType { integer, real, text };
    struct Table {
        const ReplicatedTable* spec = nullptr;
        std::vector<std::string> columns;  // as the station's schema has them (PRAGMA table_info)
        std::vector<ColumnType> types;     // one per column
        std::vector<std::vector<std::optional<std::string>>> rows;  // in columns order
    };
    std::vector<Table> tables;  // in replicated_tables() order, only those with rows
    std::size_t rows() const {
        std::size_t n = 0;
        for (const auto& t : tables) n += t.rows.size();
        return n;
    }
};
struct OutboxLag {
    std::int64_t rows = 0;                  // entries not yet sent
    std::optional<double> oldest_queued_s;  // Unix time of the oldest; none when empty
};

// An instrument a run depends on: the inclinometer, the fixture.
struct Instrument {
    std::string model, serial;
    std::string calibration_due;  // YYYY-MM-DD, '' when not given
};

// Whom a run's items were measured for and how they came in (ISO/IEC 17025
// 7.8.2.1 e, f; schema 12): the customer, the date the items were received
// (YYYY-MM-DD) and their condition on receipt. '': not given.
struct Receipt {
    std::string customer, received_date, condition;
};

struct RunInfo {
    std::int64_t station_id = 0;
    std::optional<std::int64_t> fixture_id;
    std::int64_t lot_id = 0;  // the run's lot (ensure_lot); its part number is the lot's
    std::string part_number;
    std::string operator_name, profile;
    std::string config_json = "{}";
    std::string software_version, git_commit;
    std::string started_utc;  // empty: now
    std::optional<int> points_planned;  // the profile's number of angles
    bool judged = true;                 // false: started with "verdict": false (no spec limit applied)
    Instrument inclinometer, fixture;
    std::string calibration_override;  // why it ran with an overdue calibration, '' if none was
    std::string started_by;            // the user whose request started it
    Receipt receipt;
};

struct SweepInfo {
    std::int64_t run_id = 0;
    std::int64_t device_id = 0;
    std::string channel;
    int orientation_deg = 0;  // 0, 90, 180, 270
    std::optional<std::int64_t> partner_sweep_id;
    std::string started_utc;  // empty: now
};

struct PointRow {
    std::int64_t sweep_id = 0;
    int seq = 0;
    double target_deg = 0, angle_deg = 0, angle_std_deg = 0;
    double output_v = 0, output_std_v = 0;
    int samples = 0;
    std::string time_utc;  // empty: now
    // The room at this point (schema 12): the environment sensor's one reading; none without one.
    std::optional<double> temperature_c{}, humidity_pct{};
};

struct EstimateRow {
    std::string estimator;
    bool ok = false;
    std::optional<double> misalignment_deg, uncertainty_deg;
    std::string result_json = "{}";
    std::optional<double> offset_v, sensitivity_v_per_g;  // A and B, for the estimators that fit them
    std::optional<bool> informative{};  // false: no better than a uniform guess over its zone; unset: not assessed
    std::string flags{};                // space-separated ("pair_inconsistent")
    // The fixture offset subtracted from misalignment_deg (unset: none applied).
    std::optional<std::int64_t> fixture_offset_id{};
    std::optional<double> fixture_offset_deg{};
    std::vector<std::string> flag_list() const;  // flags, split
    bool has_flag(const std::string& f) const;
};

struct Verdict {
    bool pass = false;
    double limit_deg = 0;
    std::string estimator;
    std::optional<double> misalignment_deg;
    std::string reason{};  // why it has no value to judge, when it has none
    std::string rule{"simple"};                        // "simple" or "guard_band"
    std::optional<double> expanded_uncertainty_deg{};  // U of the result's budget
};

// ---- determinations (schema 8): the unit of judgement --------------------------
// A device's result from a measurement plan: the sweeps it used, the quantity
// judged with u, U and k, the decision rule and a state (008_determinations.sql).
enum class DeterminationKind { single, reversal, two_axis };
enum class DeterminationState { pass, fail, no_verdict, pending, review };
// E: in the tilt plane at 0 deg (E_x); E_y: across it; magnitude √(E_x² + E_y²); max_component max(|E_x|, |E_y|).
enum class Quantity { E, E_y, magnitude, max_component };
const char* to_string(DeterminationKind k);
const char* to_string(DeterminationState s);
const char* to_string(Quantity q);
std::optional<DeterminationKind> determination_kind(std::string_view text);
std::optional<DeterminationState> determination_state(std::string_view text);
std::optional<Quantity> quantity(std::string_view text);
// pass and fail are decided; the other three are not (a lot counts them unjudged).
inline bool decided(DeterminationState s) { return s == DeterminationState::pass || s == DeterminationState::fail; }

struct Determination {
    std::int64_t id = 0;  // given by the store
    std::int64_t device_id = 0, lot_id = 0;
    std::string serial, lot, part_number;  // read back (serial, lot: the device's and lot's names)
    DeterminationKind kind = DeterminationKind::single;
    DeterminationState state = DeterminationState::no_verdict;
    std::string reason;
    Quantity quantity = Quantity::E;
    std::optional<double> value_deg, u_deg, expanded_u_deg, k, limit_deg;
    std::string rule = "simple";  // simple, guard_band; none: not judged against a limit
    std::optional<double> false_accept_probability;
    std::string estimator;
    std::vector<std::int64_t> sweep_ids;  // in the order swept
    std::int64_t sweep_id = 0;            // the sweep holding the judged estimate
    std::int64_t run_id = 0;
    std::optional<std::int64_t> supersedes;  // given by the store: the device's latest in the lot before it
    std::string detail_json = "{}";
    std::string decided_utc;  // empty: now
};

// A sweep with what its run says of it (what a device's history lists).
struct SweepLine {
    std::int64_t id = 0, run_id = 0, device_id = 0;
    std::string serial, channel;
    SweepStatus status = SweepStatus::running;
    std::string reason, started_utc, finished_utc;
    int orientation_deg = 0;
    std::optional<std::int64_t> partner_sweep_id;
    std::string station, operator_name, profile, config_hash, software_version, git_commit;
    std::string lot, part_number;       // the run's ('' for a run of schema 3 whose device had no lot)
    bool judged = true;                 // the run's
    std::optional<int> points_planned;  // the run's (NULL before schema 3)
};

// A sweep, its committed points counted and whether it has estimates.
struct SweepRow : SweepLine {
    int points = 0;         // committed points
    bool analysed = false;  // has estimates
};

// A run's record: who, what, with which instruments and software.
struct RunRow {
    std::int64_t id = 0;
    std::string station, fixture, lot, part_number, operator_name, profile;
    std::string config_json, config_hash, software_version, git_commit, started_utc;
    std::optional<int> points_planned;
    bool judged = true;
    Instrument inclinometer, fixture_instrument;
    std::string calibration_override;
    std::string started_by;  // the user whose request started it ('' before schema 9)
    Receipt receipt;         // '' before schema 12
};

// The device's latest determination that uses a sweep (none: the sweep is
// not judged yet, or never will be): what a list of sweeps shows for it.
struct DeterminationRef {
    std::int64_t id = 0;
    DeterminationState state = DeterminationState::no_verdict;
};

// A device's history lists each sweep's record, not its points.
struct HistoryEntry {
    SweepLine sweep;
    std::vector<EstimateRow> estimates;
    std::optional<Verdict> verdict;
    std::optional<DeterminationRef> determination;
};

struct Page {
    std::int64_t limit = 50;
    std::int64_t offset = 0;
};

struct DateRange {
    std::string from_utc, to_utc;  // inclusive, ISO 8601; empty: open
};

// The runs list, newest first (by id). Empty fields do not filter.
struct RunFilter {
    std::string lot, device, part_number, station;
    std::string state;       // running, interrupted, failed, aborted, completed (stored_run_state's words)
    DateRange range;         // on the run's start
    std::int64_t before_id = 0;  // the cursor: runs older than this id (0: from the newest)
    std::int64_t limit = 50;
};

struct RunSummary {
    std::int64_t id = 0;
    std::string started_utc, station, lot, part_number, profile, operator_name;
    std::string state;  // from its sweeps, as stored_run_state derives it
    int orientation_deg = 0;
    bool judged = true;
    struct Member {
        std::int64_t sweep_id = 0;
        std::string serial, channel;
        SweepStatus status = SweepStatus::running;
        std::optional<Verdict> verdict;
        std::optional<DeterminationRef> determination;
    };
    std::vector<Member> sweeps;
};

struct DeviceSummary {
    std::string serial, part_number, created_utc;
    int sweeps = 0;
    std::string last_utc, last_lot;  // of its newest sweep
    // Of its newest determination (any lot): its state, and pass or fail when it is decided.
    std::optional<DeterminationState> last_state;
    std::optional<bool> last_pass;
    void set_last(std::optional<DeterminationState> state) {
        last_state = state;
        if (state && decided(*state)) last_pass = *state == DeterminationState::pass;
    }
};

struct LotFilter {
    std::string part_number;
    DateRange range;  // lots with a sweep started in it
    Page page;
};

struct LotSummary {
    std::string name, part_number, created_utc;
    std::string first_utc, last_utc;  // its sweeps' time span ('' when it has none)
    int devices = 0;                  // with a completed sweep in the lot
    int sweeps = 0;
    int judged = 0, passed = 0;       // devices, by the verdict of their latest completed sweep
    std::optional<double> yield;      // passed / judged
};

// Outliers judged with each value's own uncertainty: the standardised
// residual from the lot's robust centre,
//   z_i = (x_i - median) / sqrt(s^2 + u_i^2),  s = MAD / 0.6745,
// flagged beyond kOutlierZ, and only in a lot of kMinOutlierDevices or more:
// the median and MAD of fewer values say too little (of three, one far value
// always stands out by chance as much as by fault). s is the lot's spread as
// a standard deviation (Iglewicz and Hoaglin's modified z-score when every
// u is 0); u_i widens it for a value that is itself uncertain, so a noisy
// sweep of a good device is not called an outlier of the process.
inline constexpr double kOutlierZ = 3.5;
inline constexpr int kMinOutlierDevices = 5;

struct EstimatorStatistics {
    std::string estimator;
    int devices = 0;  // with an ok estimate
    std::optional<double> mean_deg, stddev_deg, mean_abs_deg, median_deg, mad_deg, min_deg, max_deg;
    // The values compared are of one kind: a single sweep's at one orientation
    // (the lot's most common; at 180 deg a sweep reads another quantity), a
    // reversal's of one axis. The members left out for another orientation.
    std::optional<int> orientation_deg;
    int left_out = 0;
    struct Outlier {
        std::string serial;
        std::int64_t sweep_id = 0;
        double misalignment_deg = 0, z = 0;
        double u_deg = 0;  // the value's own standard uncertainty used in z
    };
    std::vector<Outlier> outliers;  // |z| > the threshold
};

// Lot statistics. Policy: a device is in the lot when it has a completed
// sweep there; the lot's numbers use each device's latest completed sweep in
// the lot (and range), its earlier ones are listed as retests.
struct LotStatistics {
    std::string lot, part_number;
    double outlier_z = kOutlierZ;
    int devices = 0;
    std::vector<EstimatorStatistics> estimators;  // in the order asked
    // The determinations' judged values (each decided member's quantity with its u): what the lot is judged on.
    EstimatorStatistics judged_values;
    // Against the spec: the estimator the verdicts judged by and their limit.
    std::string judging_estimator;         // '' when no device was judged
    std::optional<double> limit_deg;       // when every verdict used one limit
    std::vector<double> limits_deg;        // every limit the verdicts used
    int judged = 0, passed = 0;
    std::optional<double> yield;           // passed / judged
    std::optional<double> cpk;             // (limit - |mean|) / (3 sd) of the judging estimator's E
    struct Failure {
        std::string serial;
        std::int64_t sweep_id = 0;
        std::optional<double> misalignment_deg;  // none: the judging estimator failed
    };
    std::vector<Failure> failures;
    struct Retest {
        std::string serial;
        std::int64_t used_sweep_id = 0;
        std::vector<std::int64_t> earlier_sweep_ids;  // newest first
    };
    std::vector<Retest> retests;
    std::vector<std::string> unjudged;  // members without a decided determination (no_verdict, pending, review)
    struct Undecided {
        std::string serial;
        std::int64_t determination_id = 0;
        DeterminationState state = DeterminationState::no_verdict;
        std::string reason;
    };
    std::vector<Undecided> undecided;  // the same, with their determinations' state and reason
};

// One lot's line of a part's trend (a control chart), lots in time order.
struct LotTrend {
    std::string lot, first_utc, last_utc, estimator;
    std::string quantity = "E";  // what its determinations judged (most of them): E, E_y, magnitude, max_component
    int devices = 0, judged = 0, passed = 0;
    std::optional<double> mean_deg, stddev_deg, yield, cpk, limit_deg;
};

// A lot's export: one row per member, its latest completed sweep.
struct LotDeviceRow {
    std::string serial;
    std::int64_t sweep_id = 0, run_id = 0;
    std::string estimator;
    std::optional<double> misalignment_deg, uncertainty_deg, offset_v, sensitivity_v_per_g;
    std::optional<Verdict> verdict;
    std::string finished_utc, operator_name, station;
    std::optional<Determination> determination;  // the member's (none before schema 8)
    int orientation_deg = 0;                       // of the sweep judged
    std::optional<std::int64_t> partner_sweep_id;  // its reversal partner
    std::string flags;                             // the estimate's, space-separated
};

// A campaign (schema 6): one set of devices swept at several orientations,
// the operator remounting them between runs. Append-only: its runs in step
// order and at most one end; whether it is running or interrupted is the
// service's to say (no end, and a runner or none).
struct CampaignRow {
    std::int64_t id = 0;
    std::string station;
    std::vector<int> orientations_deg;  // the sweep order
    std::string request_json;           // what every run is started with
    std::string created_utc;
    std::vector<std::int64_t> run_ids;  // run_ids[i]: the run of step i (as far as it went)
    std::optional<std::string> end_state;  // completed, aborted, failed
    std::string end_reason, ended_utc;
};

// A fixture's zero offset as a reversal pair measured it: since schema 5 one
// per pair, the weighted mean of its devices' offsets with the chi-squared
// test of their agreement (before, one per device, untested).
struct FixtureOffset {
    std::int64_t id = 0, fixture_id = 0;
    double offset_deg = 0, uncertainty_deg = 0;
    std::string measured_utc;
    std::int64_t sweep_id = 0, partner_sweep_id = 0;  // before schema 5: the device's two sweeps (0: none)
    std::optional<std::int64_t> run_id, partner_run_id;
    int devices = 1;
    std::optional<double> chi2, p_value;
    std::optional<int> dof;
    std::optional<bool> consistent;  // unset: not tested (one device, or before schema 5)
    double age_days = 0;             // read: since measured_utc
};

// One state-changing request and what came of it.
struct AuditEntry {
    std::int64_t id = 0;
    std::string time_utc;  // empty: now
    std::string client;    // address:port of the requester
    std::string action;    // "POST /api/v1/sweeps"
    std::optional<std::int64_t> run_id;
    std::string outcome = "ok";  // ok, refused, failed
    int status = 0;              // the HTTP status answered
    std::string reason;          // the refusal or the override's reason
    std::string detail_json = "{}";
    std::string station;  // the lab's: the station that made it ('' on a station's own)
    std::string user;     // who asked: a user's name, "token-file", or '' (no credentials; before schema 9)
};

struct AuditFilter {
    DateRange range;
    std::optional<std::int64_t> run_id;
    std::int64_t before_id = 0;  // the cursor: entries older than this id
    std::int64_t limit = 100;
};

struct LotMembers;  // lot_statistics.hpp

// A device's reversal result (ok, of a completed sweep): what its misalignment vector is made of.
struct ReversalResult {
    std::int64_t sweep_id = 0, run_id = 0;
    int orientation_deg = 0;  // of the sweep holding it (the pair's second)
    double misalignment_deg = 0, uncertainty_deg = 0;
    std::string flags, started_utc;
};

}  // namespace tiltbench::db
