// The lab database read across every station: the answers a station's Store
// gives of its own records (the same db:: types, so the read API shows them
// the same), for all the stations that replicate to it. Lab-wide, a device
// is its serial and a lot its name; a lot's member is the device's latest
// determination in a lot of that name on any station (decided_utc, then
// arrival). Runs and sweeps are named by their lab ids (schema 2: lab_id),
// one number per run and sweep across the lab. Throws PgError, and
// db::NotFound for a serial, lot or id that is not there.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "tiltbench/central/pg.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::central {

class Lab {
public:
    explicit Lab(Connection& pg) : pg_(pg) {}
    const std::string& server() const { return pg_.server(); }

    std::vector<db::RunSummary> runs(const db::RunFilter& filter = {});  // newest first by lab id
    db::RunRow run(std::int64_t lab_run_id);
    // A run's sweeps (by lab id), each with its estimates and verdict.
    struct SweepRecord {
        db::SweepRow sweep;
        std::vector<db::EstimateRow> estimates;
        std::optional<db::Verdict> verdict;
    };
    std::vector<SweepRecord> sweeps_of_run(std::int64_t lab_run_id);
    // A run's record, its sweeps (by lab id) and each sweep's points in seq
    // order, as of one moment: what its points.csv and figures are made of.
    struct RunPoints {
        db::RunRow run;
        std::vector<db::SweepRow> sweeps;
        std::vector<std::vector<db::PointRow>> points;  // one per sweep, in the same order
    };
    RunPoints run_points(std::int64_t lab_run_id);
    // One sweep of a device with all its certificate shows: the sweep
    // `lab_sweep_id` (0: the device's latest completed one), its run, its
    // estimates with their results, verdict, reversal partner and points.
    // NotFound naming the device when there is none.
    struct DeviceSweep {
        db::RunRow run;
        db::SweepRow sweep;
        std::vector<db::EstimateRow> estimates;
        std::optional<db::Verdict> verdict;
        std::optional<db::SweepRow> partner;
        std::vector<db::PointRow> points;
    };
    DeviceSweep device_sweep(const std::string& serial, std::int64_t lab_sweep_id = 0);
    // Devices by serial lab-wide (a serial on several stations is one):
    // `prefix`, after `after` (the cursor), in byte order as a station lists them.
    std::vector<db::DeviceSummary> devices(const std::string& prefix, const std::string& after, std::int64_t limit);
    // The device's ok reversal results on every station, newest first.
    std::vector<db::Store::ReversalResult> device_reversals(const std::string& serial);
    // A device's determinations on every station, newest first (decided_utc, then lab id), under lab ids
    // (the determination's, its sweeps', run's and what it supersedes). NotFound: no such device.
    std::vector<db::Determination> device_determinations(const std::string& serial, std::int64_t limit = 200);
    // One determination by its lab id, and the lab id of the one that supersedes it (NotFound: none).
    struct DeterminationRecord {
        db::Determination determination;
        std::optional<std::int64_t> superseded_by;
    };
    DeterminationRecord determination(std::int64_t lab_id);
    std::vector<db::HistoryEntry> device_history(const std::string& serial, const db::Page& page = {});
    std::vector<db::LotSummary> lots(const db::LotFilter& filter = {});
    db::LotStatistics lot_statistics(const std::string& lot, const std::vector<std::string>& estimators,
                                     const db::DateRange& range = {}, double outlier_z = db::kOutlierZ);
    std::vector<db::LotDeviceRow> lot_devices(const std::string& lot, const std::string& estimator = "");
    std::vector<db::LotTrend> part_trend(const std::string& part_number, const db::DateRange& range = {});
    // The stations that have sent, with their newest run's start ('' if none).
    struct StationSeen {
        std::string station, first_seen_utc, last_run_utc;
        std::int64_t runs = 0;
    };
    std::vector<StationSeen> stations();

private:
    struct Members;
    void lot_members(const std::string& lot, const db::DateRange& range, Members& out);
    Connection& pg_;
};

}  // namespace tiltbench::central
