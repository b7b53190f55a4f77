// The REST API's JSON shapes of stored and live things: one function each,
// so that every route that shows an estimate or a verdict shows the same.
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <optional>

#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/drivers/prompt.hpp"

namespace tiltbench::daemon {
class JsonWriter;
struct CampaignStatus;
}
namespace tiltbench::central {
struct ReplicationStatus;
}

namespace tiltbench::daemon::mappers {

// Estimates in the paper's order (est::kEstimatorNames), then any other.
std::vector<db::EstimateRow> in_paper_order(std::vector<db::EstimateRow> rows);
nlohmann::json estimate(const db::EstimateRow& e);
// Where the station's records stand in the lab database (/health, /station).
nlohmann::json replication(const central::ReplicationStatus& r);
// A walk of the hash chain: intact, links, rows, pending, break (null or table, row, link, problem).
nlohmann::json chain_report(const db::ChainReport& r);
nlohmann::json verdict(const std::optional<db::Verdict>& v);
nlohmann::json fixture_offset(const db::FixtureOffset& o);
nlohmann::json progress(const Progress& p);
nlohmann::json prompt(const drv::Prompt& p, std::optional<double> angle_deg);
nlohmann::json sweep(const db::SweepRow& s, const std::vector<db::EstimateRow>& estimates, const std::optional<db::Verdict>& v);
// A run's traceability: lot, part, operator, instruments, software, config hash.
nlohmann::json run_record(const db::RunRow& r);
nlohmann::json run_summary(const db::RunSummary& r);
nlohmann::json device_summary(const db::DeviceSummary& d);
// The x and y reversals of a device and its misalignment vector when it has
// both: 0/180 deg gives E_x, 90/270 deg gives E_y (docs/metrology.md).
nlohmann::json misalignment_vector(const std::optional<db::Store::ReversalResult>& x,
                                   const std::optional<db::Store::ReversalResult>& y);
// A campaign: its record, state, runs (each's state as `shown_state` words
// its stored one), the remount prompt waiting, and per device what its
// pairs gave (the reversal at 0/180 and 90/270, the vector).
nlohmann::json campaign(const CampaignStatus& st, db::Store& store,
                        const std::function<std::string(std::int64_t, db::RunState)>& shown_state);
// GET /devices/{serial}/vector: from the latest consistent reversal of each
// axis among `reversals` (newest first, as device_reversals gives them).
nlohmann::json device_vector(const std::string& serial, const std::vector<db::Store::ReversalResult>& reversals);
// GET /devices/{serial}/history, written straight out (json_writer.hpp): it is asked for often.
std::string device_history(const std::string& serial, const db::Page& page, const std::vector<db::HistoryEntry>& entries);
nlohmann::json lot_summary(const db::LotSummary& l);
nlohmann::json lot_statistics(const db::LotStatistics& s);
nlohmann::json lot_trend(const db::LotTrend& t);
nlohmann::json lot_device(const db::LotDeviceRow& r);
// PASS, FAIL, NO_VERDICT, PENDING, REVIEW: a determination's state as a word of an export.
std::string upper_word(db::DeterminationState s);
// A lot member's word for its result: its determination's state, or before determinations its sweep's verdict.
std::string state_word(const db::LotDeviceRow& r);
nlohmann::json audit_entry(const db::AuditEntry& a);
// A device's determination (GET /determinations/{id}): its plan, state, quantity with u, U and k, the rule,
// its sweeps and what it supersedes.
nlohmann::json determination(const db::Determination& d);
// An issued certificate: its number, determination, what it replaces and what replaced it, when and by whom.
nlohmann::json certificate(const db::CertificateRow& c);

}  // namespace tiltbench::daemon::mappers
