// The SQLite store for lot tracking: every raw point, every estimate, the
// verdict, device history and lot statistics. Knows nothing of drivers or
// HTTP; speaks plain types. Prepared statements only: inputs are data, never
// SQL.
//
// Durability: WAL, foreign keys, a busy timeout. Each add_points() is one
// transaction (a crash loses at most the point in progress); estimates and
// verdict are committed together by complete_sweep(); on open, sweeps left
// running become interrupted, resumable from their last committed point.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

struct sqlite3;
struct sqlite3_stmt;

namespace tiltbench::db {

// Every failure names what was being done and SQLite's reason
// ("insert points of sweep 42: database or disk is full").
class StoreError : public std::runtime_error {
public:
    StoreError(const std::string& what, int sqlite_code = 0) : std::runtime_error(what), code_(sqlite_code) {}
    int sqlite_code() const { return code_; }  // extended result code, 0 for input errors
    // A fault of the storage (busy or locked, full, I/O, read-only, damaged),
    // not of the data: the same write may succeed later.
    bool is_storage_fault() const;

private:
    int code_;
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

inline constexpr int kLatestSchema = 3;
inline constexpr std::size_t kMaxTextBytes = 256;  // serials, lot and station names

enum class SweepStatus { running, completed, aborted, failed, interrupted };
const char* to_string(SweepStatus s);

struct OpenOptions {
    int schema_version = kLatestSchema;  // migrate up to this (tests make old databases)
    bool read_only = false;
    int busy_timeout_ms = 5000;
    // true: synchronous=FULL, a commit survives power loss. false: OFF, for
    // bulk loads only (a crash of the machine may lose recent commits).
    bool durable = true;
    // PRAGMA quick_check before anything is written: a damaged file is
    // refused (Damaged) and left as it was. O(size of the file).
    bool check = true;
    // Used by one thread at a time (a pooled reader): SQLite's own locking of
    // the connection is left out (SQLITE_OPEN_NOMUTEX).
    bool one_thread = false;
};

struct RunInfo {
    std::int64_t station_id = 0;
    std::optional<std::int64_t> fixture_id;
    std::string operator_name, profile;
    std::string config_json = "{}";
    std::string software_version;
    std::string started_utc;  // empty: now
    std::optional<int> points_planned;  // the profile's number of angles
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
};

struct EstimateRow {
    std::string estimator;
    bool ok = false;
    std::optional<double> misalignment_deg, uncertainty_deg;
    std::string result_json = "{}";
};

struct Verdict {
    bool pass = false;
    double limit_deg = 0;
    std::string estimator;
    std::optional<double> misalignment_deg;
};

struct SweepRow {
    std::int64_t id = 0, run_id = 0, device_id = 0;
    std::string serial, channel, status, reason, started_utc, finished_utc;
    int orientation_deg = 0;
    std::optional<std::int64_t> partner_sweep_id;
    std::string station, operator_name, profile, config_hash, software_version;
    std::string part_number;  // the device's
    std::optional<int> points_planned;  // the run's (NULL before schema 3)
    int points = 0;                     // committed points
    bool analysed = false;              // has estimates
};

struct HistoryEntry {
    SweepRow sweep;
    std::optional<std::string> lot;
    std::vector<EstimateRow> estimates;
    std::optional<Verdict> verdict;
};

struct Page {
    std::int64_t limit = 50;
    std::int64_t offset = 0;
};

struct DateRange {
    std::string from_utc, to_utc;  // inclusive, ISO 8601; empty: open
};

struct LotStatistics {
    std::string lot, estimator;
    int devices = 0;        // devices of the lot with an ok estimate (latest completed sweep each)
    double mean_deg = 0, stddev_deg = 0, mean_abs_deg = 0, median_deg = 0, min_deg = 0, max_deg = 0;
    int judged = 0, passed = 0;  // against the verdict's stored limit
    std::optional<double> yield;  // passed / judged
    double outlier_k = 3.0;
    std::vector<std::pair<std::string, double>> outliers;  // serial, E beyond k·σ of the mean
};

struct FixtureOffset {
    double offset_deg = 0, uncertainty_deg = 0;
    std::string measured_utc;
    std::int64_t sweep_id = 0, partner_sweep_id = 0;
};

struct LotSummary {
    std::string name, part_number, created_utc, last_activity_utc;
    int devices = 0, sweeps = 0;
};

class Store {
public:
    static Store open(const std::string& path, const OpenOptions& options = {});
    Store(Store&&) noexcept;
    Store& operator=(Store&&) noexcept;
    ~Store();

    int schema_version() const;
    // Sweeps found running at open (now interrupted).
    const std::vector<std::int64_t>& interrupted_at_open() const { return interrupted_; }

    std::int64_t ensure_station(const std::string& name);
    std::int64_t ensure_fixture(std::int64_t station_id, const std::string& name);
    std::int64_t ensure_lot(const std::string& name, const std::string& part_number);
    std::int64_t ensure_device(const std::string& serial, std::optional<std::int64_t> lot_id,
                               const std::string& part_number, const std::string& notes = "");

    std::optional<std::int64_t> device_id(const std::string& serial);

    std::int64_t begin_run(const RunInfo& run);
    std::int64_t begin_sweep(const SweepInfo& sweep);
    // One point of every device of a run, in one transaction.
    void add_points(const std::vector<PointRow>& points);
    int last_point_seq(std::int64_t sweep_id);  // -1: none yet
    std::vector<PointRow> points(std::int64_t sweep_id);
    // Estimates, verdict and (for a reversal pair) the fixture offset in one
    // transaction, status completed. On failure nothing of it is kept, the
    // sweep's status is left as it was and the error is thrown: the same
    // call may be repeated (analysis is idempotent).
    struct OffsetRecord {
        std::int64_t fixture_id = 0;
        double offset_deg = 0, uncertainty_deg = 0;
        std::int64_t partner_sweep_id = 0;
    };
    void complete_sweep(std::int64_t sweep_id, const std::vector<EstimateRow>& estimates,
                        const std::optional<Verdict>& verdict, const std::string& finished_utc = "",
                        const std::optional<OffsetRecord>& fixture_offset = std::nullopt);
    void set_status(std::int64_t sweep_id, SweepStatus status, const std::string& reason = "",
                    const std::string& when_utc = "");
    // An interrupted sweep runs again from its last committed point.
    void resume_sweep(std::int64_t sweep_id);
    SweepRow sweep(std::int64_t sweep_id);
    std::vector<SweepRow> sweeps_of_run(std::int64_t run_id);
    // Every sweep in that status, oldest first (start-up finds the runs to finish).
    std::vector<SweepRow> sweeps_with_status(SweepStatus status);
    // With each estimator's full result JSON (history leaves it out).
    std::vector<EstimateRow> estimates(std::int64_t sweep_id) { return estimates_of(sweep_id, true); }
    // The sweep's verdict, if it was judged.
    std::optional<Verdict> verdict(std::int64_t sweep_id);

    void record_fixture_offset(std::int64_t fixture_id, double offset_deg, double uncertainty_deg,
                               std::int64_t sweep_id, std::int64_t partner_sweep_id, const std::string& when_utc = "");

    // Every zero offset measured on a fixture, oldest first: its drift.
    std::vector<FixtureOffset> fixture_offsets(std::int64_t fixture_id);

    std::vector<HistoryEntry> device_history(const std::string& serial, const Page& page = {});
    LotStatistics lot_statistics(const std::string& lot, const std::string& estimator, double outlier_k = 3.0,
                                 const DateRange& range = {});
    std::vector<LotSummary> lots(const Page& page = {});
    std::vector<SweepRow> sweeps_by_station(const std::string& station, const DateRange& range = {},
                                            const Page& page = {});

    // Runs f inside one transaction (BEGIN IMMEDIATE ... COMMIT, ROLLBACK on throw).
    template <class F>
    void transaction(const std::string& what, F&& f) {
        begin(what);
        finish(what, f);
    }
    // Runs f inside one read transaction (BEGIN ... COMMIT): every statement
    // in it sees one snapshot, and the file is locked once, not per statement.
    // Inside a transaction already, f joins it.
    template <class F>
    void read_transaction(const std::string& what, F&& f) {
        if (in_transaction()) return f();
        begin_read(what);
        finish(what, f);
    }
    // PRAGMA data_version: moves whenever another connection commits to the file.
    std::int64_t data_version();
    // "ok" when the file is sound, else SQLite's findings joined by "; ".
    // Full: PRAGMA integrity_check (tiltbenchd --check-db); else quick_check.
    std::string integrity_check(bool full = true);
    void set_max_page_count(int pages);  // simulates a full disk

private:
    Store() = default;
    sqlite3_stmt* prepare(const char* sql);  // cached for the Store's life
    void exec(const char* sql, const std::string& what);
    void begin(const std::string& what);
    void begin_read(const std::string& what);
    // The rest of a transaction begun: f, then COMMIT, or ROLLBACK if f throws.
    template <class F>
    void finish(const std::string& what, F& f) {
        try {
            f();
        } catch (...) {
            rollback();
            throw;
        }
        commit(what);
    }
    bool in_transaction() const;
    void commit(const std::string& what);
    void rollback();
    [[noreturn]] void fail(const std::string& what, int rc);
    void migrate(int target);
    std::vector<EstimateRow> estimates_of(std::int64_t sweep_id, bool with_json = false);
    std::vector<SweepRow> sweep_rows(sqlite3_stmt* st, const std::string& what);
    template <class... A>
    int execute(const char* sql, const std::string& what, const A&... args);  // defined and used in store.cpp
    void insert_fixture_offset(std::int64_t fixture_id, double offset_deg, double uncertainty_deg, std::int64_t sweep_id,
                               std::int64_t partner_sweep_id, const std::string& now);

    sqlite3* db_ = nullptr;
    std::map<const char*, sqlite3_stmt*> cache_;
    std::vector<std::int64_t> interrupted_;
};

// Current UTC time, ISO 8601 with milliseconds ("2026-12-14T23:21:47.123Z").
std::string utc_now();
// 64-bit FNV-1a of a text, as "fnv1a64:<16 hex>": what config_hash stores.
std::string text_hash(const std::string& text);

}  // namespace tiltbench::db
