// The lab database read across every station: the records (db::Records) a
// station's Store gives of its own, for all the stations that replicate to
// it, so the one set of read handlers shows them the same. Lab-wide, a
// device is its serial and a lot its name; a lot's member is the device's
// latest determination in a lot of that name on any station (decided_utc,
// then arrival). Runs, sweeps and determinations are named by their lab ids
// (schema 2: lab_id), one number each across the lab; each row says its
// station. Throws PgError, and db::NotFound for a serial, lot or id that is
// not there.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "tiltbench/central/pg.hpp"
#include "tiltbench/db/chain.hpp"
#include "tiltbench/db/records.hpp"

namespace tiltbench::central {

class Lab final : public db::Records {
public:
    explicit Lab(Connection& pg) : pg_(pg) {}
    const std::string& server() const { return pg_.server(); }

    // One REPEATABLE READ, READ ONLY transaction; the reads below join it.
    void snapshot(const std::string& what, const std::function<void()>& read) override;

    std::vector<db::RunSummary> runs(const db::RunFilter& filter = {}) override;  // newest first by lab id
    db::RunRow run(std::int64_t lab_run_id) override;
    db::RunRecord run_record(std::int64_t lab_run_id) override;
    std::vector<db::SweepRow> sweeps_of_run(std::int64_t lab_run_id) override;
    db::RunPoints run_points(std::int64_t lab_run_id) override;
    std::vector<db::PointRow> points(std::int64_t lab_sweep_id) override;  // PointRow::sweep_id the lab id
    db::DeviceSweep device_sweep(const std::string& serial, std::int64_t lab_sweep_id = 0) override;
    // Devices by serial lab-wide (a serial on several stations is one).
    std::vector<db::DeviceSummary> devices(const std::string& prefix = "", const std::string& after = "",
                                           std::int64_t limit = 50) override;
    // The device's ok reversal results on every station, newest first.
    std::vector<db::ReversalResult> device_reversals(const std::string& serial) override;
    // A device's determinations on every station, newest first (decided_utc, then lab id), under lab ids
    // (the determination's, its sweeps', run's and what it supersedes). NotFound: no such device.
    std::vector<db::Determination> device_determinations(const std::string& serial, std::int64_t limit = 200) override;
    std::vector<db::Determination> open_determinations(const std::vector<db::DeterminationState>& states, bool unsigned_only,
                                                       std::int64_t limit) override;
    db::DeterminationRecord determination_record(std::int64_t lab_id) override;
    db::DeterminationRecord determination(std::int64_t lab_id) { return determination_record(lab_id); }
    std::optional<db::CertificateRow> certificate(const std::string& number) override;
    std::vector<db::HistoryEntry> device_history(const std::string& serial, const db::Page& page = {}) override;
    std::vector<db::LotSummary> lots(const db::LotFilter& filter = {}) override;
    db::LotStatistics lot_statistics(const std::string& lot, const std::vector<std::string>& estimators,
                                     const db::DateRange& range = {}, double outlier_z = db::kOutlierZ) override;
    std::vector<db::LotDeviceRow> lot_devices(const std::string& lot, const std::string& estimator = "") override;
    std::vector<db::SignatureRow> lot_signatures(const std::string& lot) override;
    std::vector<db::LotTrend> part_trend(const std::string& part_number, const db::DateRange& range = {}) override;
    // Every station's audit log, newest first by lab id (schema 5); an entry's run_id the run's lab id.
    std::vector<db::AuditEntry> audit(const db::AuditFilter& filter = {}) override;

    // Each station's hash chain as the lab database holds it (lab_chain.cpp):
    // its links in order, each row against its latest link (ChainReport).
    struct StationChain {
        std::string station;
        db::ChainReport report;
    };
    std::vector<StationChain> verify_chains();

    // The stations that have sent, with their newest run's start ('' if none).
    struct StationSeen {
        std::string station, first_seen_utc, last_run_utc;
        std::int64_t runs = 0;
    };
    std::vector<StationSeen> stations();

private:
    db::ChainReport verify_chain(const std::string& station, const std::string& database_id);
    void verify_table(const std::string& station, const std::string& table, const std::vector<std::string>& key,
                      db::ChainReport& out);
    enum class Plans { custom, generic };
    template <class F>
    void in_snapshot(const std::string& what, F&& f, Plans plans = Plans::generic);
    struct Members;
    void lot_members(const std::string& lot, const db::DateRange& range, Members& out);
    Connection& pg_;
    bool snapshot_open_ = false;
};

}  // namespace tiltbench::central
