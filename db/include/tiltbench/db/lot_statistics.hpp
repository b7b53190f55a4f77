// A lot's numbers from its members: pure functions of the rows, shared by the
// station's store (db/src/queries.cpp reads the members from SQLite) and the
// lab database (central/ reads them from PostgreSQL across the stations), so
// both give the same statistics for the same members. No I/O.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "tiltbench/db/store.hpp"

namespace tiltbench::db {

// A spread of values below this is the rounding of their sums (equal
// values): read as none, from members or from a lot's summary alike.
inline constexpr double kSpreadFloorDeg = 1e-9;

// The median (of an even count, the mean of the middle two).
double median_of(std::vector<double> v);

// One member of a lot: a device's latest determination in the lot, with the
// sweep holding its judged estimate (before schema 8, and in the lab database
// until it reads determinations: the device's latest completed sweep).
struct LotMember {
    std::string serial;
    std::int64_t sweep_id = 0, run_id = 0;
    std::string finished_utc, operator_name, station;
    int orientation_deg = 0;                         // of the judged sweep
    std::optional<std::int64_t> partner_sweep_id;    // the judged sweep's reversal partner
    // Its determination's verdict: only a decided one (pass, fail) has one.
    std::optional<Verdict> verdict;
    std::optional<Determination> determination;
    std::vector<EstimateRow> estimates;
    const EstimateRow* estimate(const std::string& name) const;
};

// Everything a lot's statistics read: its members in serial order, and the
// earlier completed sweeps in the lot of each retested one (newest first).
struct LotMembers {
    std::string part_number;
    std::vector<LotMember> members;
    std::map<std::string, std::vector<std::int64_t>> earlier;
};

// The statistics of each estimator asked for, the yield and Cpk of the
// judging one against its spec limit, failures, retests and unjudged members.
LotStatistics lot_statistics_of(const std::string& lot, const LotMembers& data, const std::vector<std::string>& estimators,
                                double outlier_z = kOutlierZ);
// A lot's summary as the records keep it (station schema 14, central
// schema 10): what its lines in the lots list and a part's trend need,
// without reading its members. The decided members (pass or fail) counted by
// the estimator that judged them, their quantity and limit (none as 0), and
// the moments of their values: the mean and sum (x_i - mean)^2.
struct LotTally {
    struct Judging {
        std::string estimator;
        Quantity quantity = Quantity::E;
        double limit_deg = 0;
        int judged = 0, passed = 0;
    };
    int devices = 0;
    std::vector<Judging> judging;  // any order; counts of 0 are ignored
    int valued = 0;                // decided members with a value
    double mean_deg = 0, ss_deg2 = 0;
};
// A lot's line of a part's trend from its tally: the estimator most members
// were judged by (the first by name on a tie), counts, yield, the mean and
// sd of the judged values, Cpk against the one limit they used (none with
// several), the most common quantity. A spread below kSpreadFloorDeg is 0.
void trend_of(LotTrend& t, const LotTally& tally);

// An individuals and moving-range (I-MR) control chart of values in time
// order (a part's lot means):
//   MR_i = |x_i - x_(i-1)|,  MR_bar = mean MR_i,
//   individuals: centre = mean x, limits centre +- 2.66 MR_bar (3 sigma with sigma = MR_bar / d2, d2 = 1.128),
//   moving range: centre MR_bar, upper limit 3.267 MR_bar (D4 for n = 2), lower 0.
// Limits need two values or more; `outside` the indices beyond them.
struct ControlChart {
    std::optional<double> centre, mr_bar, ucl, lcl, mr_ucl;
    std::vector<double> moving_ranges;  // moving_ranges[i - 1] = MR_i
    std::vector<std::size_t> outside, mr_outside;  // mr_outside: i of MR_i
};
ControlChart individuals_chart(const std::vector<double>& values);
// A lot's export rows, by `estimator` ('' : the judging one, else sine_fit).
std::vector<LotDeviceRow> lot_devices_of(const LotMembers& data, const std::string& estimator);

}  // namespace tiltbench::db
