// The figures as the REST API answers them (SVG, tiltbench_plots): a
// sweep's (the paper's fit, residuals, derivative, reciprocal), a lot's
// histogram, a device's history, a part's trend, made from the rows a
// station's store or the lab database gave. One function each, so a station
// and the lab's central service draw the same figure of the same rows.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <vector>

#include "http.hpp"
#include "tiltbench/db/lot_statistics.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon::figures {

// ---- a sweep's figures: GET /api/v1/sweeps/{id}/plots/{file} -----------------------------------

// The 404 for a file that is none of a sweep's figures (fit.svg,
// residuals.svg, derivative.svg, reciprocal.svg); nullopt for one that is.
std::optional<http::Response> unknown_sweep_figure(const std::string& file);
// The sweep of run `run_id` a figure draws: ?device=SERIAL, else the run's
// first; nullptr with the 404 in `missing` when the run has no such device.
const db::SweepRow* sweep_of(const http::Request& rq, std::int64_t run_id, const std::vector<db::SweepRow>& sweeps,
                             http::Response& missing);
// The nominal phase the run analysed `slot` with: its stored effective
// config's "duts" (the config of the run, not today's); 0 when not there.
double nominal_phase_deg(const std::string& config_json, const std::string& slot);
// The figure `file` of a stored sweep, its points analysed again as the
// engine analysed them (the run's config_json for the nominal phase): the
// SVG text, or why it cannot be drawn yet (an SVG starts "<svg").
// `x_range`: the angles the x axis spans at least (a live run's profile: the
// figure does not zoom on its first points).
std::string sweep_svg_or_why(const std::string& file, const db::SweepRow& sweep, const std::vector<db::PointRow>& points,
                             const std::string& config_json, std::optional<std::pair<double, double>> x_range = std::nullopt);
// The sine fit of a sweep's points so far (a live run's): device, points, E,
// u(E), A, B as JSON text, or why there is none yet (not starting "{").
std::string sweep_fit_or_why(const db::SweepRow& sweep, const std::vector<db::PointRow>& points, const std::string& config_json);
// The answer for sweep_svg_or_why's text: 200 with the SVG, else 409 with why.
http::Response sweep_figure_reply(std::int64_t sweep_id, const std::string& svg_or_why);

// ---- the records' figures -----------------------------------------------------------------------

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
// A part's lots as control charts, one per judging estimator and quantity
// (lots judged otherwise are drawn on their own chart): `chart` individuals
// (the lot means with centre and 2.66 MR_bar limits) or moving_range.
struct TrendChart {
    std::string estimator, quantity;
    std::vector<const db::LotTrend*> lots;  // oldest first, each with a mean
    db::ControlChart chart;
};
// Every chart of a part's trend, the most lots first.
std::vector<TrendChart> trend_charts(const std::vector<db::LotTrend>& trend);
nlohmann::json trend_charts_json(const std::vector<TrendChart>& charts);
// ?judged_by=ESTIMATOR&quantity=Q (default the first chart), ?chart=individuals|moving_range.
http::Response part_trend(const http::Request& rq, const std::string& part, const std::vector<db::LotTrend>& trend,
                          std::optional<double> limit_deg);

}  // namespace tiltbench::daemon::figures
