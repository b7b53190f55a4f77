// Offline analysis of a sweep file: every estimator on every chosen
// channel. Used by `tiltbench analyze`; the same reports serve the daemon.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "tiltbench/estimators/budget.hpp"
#include "tiltbench/estimators/scale.hpp"
#include "tiltbench/estimators/suite.hpp"

namespace tiltbench::db {
struct PointRow;
}

namespace tiltbench::daemon {

inline constexpr const char* kAngleColumn = "angle_deg";
inline constexpr const char* kDefaultOutputColumn = "output_v";
inline constexpr const char* kAllColumns = "all";  // every column ending in _v

struct AnalyzeRequest {
    std::string source;                 // file name, for messages and the report
    std::vector<std::string> columns;   // empty: output_v; {"all"}: every *_v column
    double nominal_phase_deg = 0.0;
    double stated_angle_noise_deg = 0.0;  // the inclinometer's, for points without angle_deg_std
    est::SuiteOptions suite;
};

struct ChannelReport {
    std::string column;
    std::size_t points = 0;
    est::Sweep sweep;  // as the estimators saw it (sorted, repeats averaged): what a plot draws
    est::ChannelAnalysis analysis;
    // The inclinometer against gravity (est::inclinometer_scale): the offline
    // half of the station's gravity check, on a full circle only (the other
    // half, B against earlier determinations, needs the station's records).
    est::ScaleFit scale;
};
// How many of its own u the scale error may be before `analyze` says the
// inclinometer reads long or short (the station's gravity_check.sigmas).
inline constexpr double kScaleSigmas = 5.0;

struct FileReport {
    std::string file;
    std::size_t points = 0;  // data rows
    std::vector<ChannelReport> channels;
};

struct AnalyzeOutcome {
    std::optional<FileReport> report;
    std::string error;  // one line: source, line where known, the problem
};

AnalyzeOutcome analyze_csv(std::string_view text, const AnalyzeRequest& request);

// A stored sweep's points as the estimators take them (the engine's analysis
// and the plots both): angles with their deviations, outputs with theirs.
// A point taken again (a later point of the same target: the engine retakes
// an outlier once) replaces the earlier, which stays in the record.
est::Channel channel_from_points(const std::vector<db::PointRow>& points, double nominal_phase_deg,
                                 double stated_angle_noise_deg);
// The points taken again: the earlier reading's index into `points` and the later's.
struct Retaken {
    std::size_t first = 0, second = 0;
};
std::vector<Retaken> retaken_points(const std::vector<db::PointRow>& points);

nlohmann::json estimate_json(const est::Estimate& e);
// The budget's rows and totals as every record and reply shows them (offline
// analyze --json, the station's judged estimates).
nlohmann::json budget_json(const est::Budget& budget);
// A linear fit's nonlinearity as a type-B row (docs/metrology.md, "Nonlinearity").
est::BudgetTerm nonlinearity_term(const est::Nonlinearity& n);
// The points left out as outliers: index (in the sweep as sorted by angle), angle, residual, studentised residual.
nlohmann::json outliers_json(const std::vector<est::Outlier>& outliers);
// JSON as text, the one way the daemon and the CLI write it: bytes that are
// not UTF-8 (a driver's message, a note) become U+FFFD instead of throwing.
std::string json_text(const nlohmann::json& j, int indent = -1);
nlohmann::json report_json(const FileReport& r);
std::string report_text(const FileReport& r);

}  // namespace tiltbench::daemon
