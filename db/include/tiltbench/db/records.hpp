// The records, read: one interface for the station's own SQLite store
// (db::Store) and the lab's PostgreSQL database (central::Lab), so one set
// of read handlers serves both services (daemon/api/reads.hpp). The rows
// are the same types on both; on the lab's, a run's and a sweep's id is its
// lab id and a row says its station. A serial, lot or id that is not there
// throws NotFound naming it; a failing database its own error (StoreError,
// central::PgError).
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "tiltbench/db/certificates.hpp"
#include "tiltbench/db/rows.hpp"
#include "tiltbench/db/users.hpp"

namespace tiltbench::db {

// One sweep of a run with its estimates (their full results) and verdict.
struct SweepRecord {
    SweepRow sweep;
    std::vector<EstimateRow> estimates;
    std::optional<Verdict> verdict;
};

// A run's whole record as of one moment: the run, its sweeps in id order,
// the determinations its analysis made.
struct RunRecord {
    RunRow run;
    std::vector<SweepRecord> sweeps;
    std::vector<Determination> determinations;
};

// A run, its sweeps and each sweep's points in seq order, as of one moment:
// what its points.csv is made of.
struct RunPoints {
    RunRow run;
    std::vector<SweepRow> sweeps;
    std::vector<std::vector<PointRow>> points;  // one per sweep, in the same order
};

// One sweep of a device with all its certificate shows: its run, its
// estimates with their results, verdict, reversal partner and points.
struct DeviceSweep {
    RunRow run;
    SweepRow sweep;
    std::vector<EstimateRow> estimates;
    std::optional<Verdict> verdict;
    std::optional<SweepRow> partner;
    std::vector<PointRow> points;
};

// A determination and the id of the one that supersedes it, if one does.
struct DeterminationRecord {
    Determination determination;
    std::optional<std::int64_t> superseded_by;
    std::vector<SignatureRow> signatures;  // oldest first
    std::optional<CertificateRow> certificate;  // its certificate, once issued
};

class Records {
public:
    virtual ~Records() = default;

    // Runs `read`; every read inside it sees the records as of one moment.
    // Inside a snapshot already, it joins that one.
    virtual void snapshot(const std::string& what, const std::function<void()>& read) = 0;

    // Newest first; each run's state by the records' one rule (run_state.hpp).
    virtual std::vector<RunSummary> runs(const RunFilter& filter = {}) = 0;
    virtual RunRow run(std::int64_t run_id) = 0;
    virtual RunRecord run_record(std::int64_t run_id) = 0;
    virtual std::vector<SweepRow> sweeps_of_run(std::int64_t run_id) = 0;  // in id order
    virtual RunPoints run_points(std::int64_t run_id) = 0;
    virtual std::vector<PointRow> points(std::int64_t sweep_id) = 0;  // in seq order

    // The device's sweep `sweep_id`, or (0) its latest completed one.
    // NotFound names the device and the sweep it has not.
    virtual DeviceSweep device_sweep(const std::string& serial, std::int64_t sweep_id = 0) = 0;
    // Serials from `prefix` on, after `after` (the cursor), in byte order.
    virtual std::vector<DeviceSummary> devices(const std::string& prefix = "", const std::string& after = "",
                                               std::int64_t limit = 50) = 0;
    virtual std::vector<HistoryEntry> device_history(const std::string& serial, const Page& page = {}) = 0;  // newest first
    virtual std::vector<ReversalResult> device_reversals(const std::string& serial) = 0;                   // newest first
    virtual std::vector<Determination> device_determinations(const std::string& serial, std::int64_t limit = 200) = 0;
    // The engineer's queue: determinations nothing supersedes (each device's
    // latest in its lot) in one of `states`, newest first; `unsigned_only`:
    // only those nobody has signed yet.
    virtual std::vector<Determination> open_determinations(const std::vector<DeterminationState>& states, bool unsigned_only,
                                                           std::int64_t limit) = 0;
    virtual DeterminationRecord determination_record(std::int64_t id) = 0;
    // An issued certificate by its number, none when no such one is issued.
    virtual std::optional<CertificateRow> certificate(const std::string& number) = 0;

    virtual std::vector<LotSummary> lots(const LotFilter& filter = {}) = 0;
    virtual LotStatistics lot_statistics(const std::string& lot, const std::vector<std::string>& estimators,
                                         const DateRange& range = {}, double outlier_z = kOutlierZ) = 0;
    // `estimator` empty: the one the lot's verdicts judged by (sine_fit if none).
    virtual std::vector<LotDeviceRow> lot_devices(const std::string& lot, const std::string& estimator = "") = 0;
    // The signatures of a lot's release (any station's on the lab's), oldest first.
    virtual std::vector<SignatureRow> lot_signatures(const std::string& lot) = 0;
    // The lots of a part in time order (their first sweep), each by its judging estimator.
    virtual std::vector<LotTrend> part_trend(const std::string& part_number, const DateRange& range = {}) = 0;

    // Every state-changing request, newest first (the lab's: by lab id, its run the lab's).
    virtual std::vector<AuditEntry> audit(const AuditFilter& filter = {}) = 0;

protected:
    Records() = default;
    Records(const Records&) = default;
    Records& operator=(const Records&) = default;
};

}  // namespace tiltbench::db
