// The records' figures as the REST API answers them (SVG, tiltbench_plots):
// a lot's histogram, a device's history, a part's trend, made from the
// rows a station's store or the lab database gave. One function each, so a
// station and the lab's central service draw the same figure of the same rows.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "http.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon::figures {

// The estimator a records figure draws: ?estimator (checked as the lot
// statistics check it), else `fallback`; the 400 when it is not one.
std::optional<http::Response> estimator_of(const http::Request& rq, std::string& estimator, std::string fallback);
// `estimator`'s values of the lot's members, outliers and (for the judging
// estimator) spec failures marked, the limit drawn for the judging one.
http::Response lot_histogram(const std::string& lot, const std::string& estimator, const db::LotStatistics& stats,
                             const std::vector<db::LotDeviceRow>& rows);
// A device's E with u(E) over time (rows newest first, as device_history
// gives them); 404 without sweeps, 400 for a bad ?estimator.
http::Response device_history(const http::Request& rq, const std::string& serial, const std::vector<db::HistoryEntry>& rows);
http::Response part_trend(const std::string& part, const std::vector<db::LotTrend>& trend, std::optional<double> limit_deg);

}  // namespace tiltbench::daemon::figures
