// The lab database read across every station: the answers a station's Store
// gives of its own records (the same db:: types, so the read API shows them
// the same), for all the stations that replicate to it. Lab-wide, a device
// is its serial and a lot its name; a lot's member is the device's latest
// completed sweep in a lot of that name on any station (started_utc, then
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
