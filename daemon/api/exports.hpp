// The CSV exports of both services: a run's points, a lot's devices, a
// device's history. The header is the first line (a spreadsheet shows it as
// the header, not a row); what describes the table (the run's record, each
// column's meaning and unit, that u is 1 sigma) is its sidecar JSON,
// NAME.csv-metadata.json (shaped after W3C's "CSV on the Web" metadata), or,
// asked for with ?metadata=comments, `#` lines before the header as older
// files had them. ?bom=1 puts a UTF-8 byte order mark first, for a
// spreadsheet that otherwise guesses the encoding (Excel).
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "http.hpp"

namespace tiltbench::db {
struct RunRow;
struct SweepRow;
struct PointRow;
struct LotDeviceRow;
struct HistoryEntry;
}  // namespace tiltbench::db

namespace tiltbench::daemon::exports {

struct Column {
    std::string name, description;  // the description names the unit
};

// One export: its title, what it is about (key, value), its columns and its
// rows already written as CSV lines (a dense run's points stay one string).
struct Table {
    std::string title;
    std::vector<std::pair<std::string, std::string>> about;
    std::vector<Column> columns;
    std::string rows;
};

// How the CSV is written: from the request's ?metadata= (none, comments) and ?bom= (0, 1).
struct Form {
    bool comments = false, bom = false;
};
// The form asked for, or a 400 that names the parameter and what it takes.
std::optional<http::Response> form_of(const http::Request& rq, Form& form);

std::string csv(const Table& t, const Form& form);
// The sidecar: {"url": the CSV's path, "dc:title", "tiltbench:about": {...},
// "tableSchema": {"columns": [{"name", "titles", "dc:description"}]}}.
nlohmann::json metadata(const Table& t, const std::string& csv_path);

// Seq, UTC time, target and read angle, the room's temperature and humidity
// (empty without an environment sensor), then per device (in the order of
// `sweeps`, `points` one vector each) its output, deviation and samples.
Table points(std::int64_t run_id, const db::RunRow& record, const std::vector<db::SweepRow>& sweeps,
             const std::vector<std::vector<db::PointRow>>& points);
// A member's row: its determination (state, plan, quantity, value, u (1 sigma), k, U, limit, rule,
// orientations, reason), the judged sweep (id, partner, run) and estimate (estimator, E, u, A, B, flags),
// `extra` per row (signatures, certificate) and `outliers` (serials) among the flags.
Table lot_devices(const std::string& lot, const std::vector<db::LotDeviceRow>& rows,
                  const std::vector<std::pair<std::string, std::string>>& extra, const std::string& release,
                  const std::vector<std::string>& outliers);
Table device_history(const std::string& serial, const std::vector<db::HistoryEntry>& entries);

}  // namespace tiltbench::daemon::exports
