// A lot's numbers from its members (lot_statistics.hpp): the moments, the
// robust outliers, the judging estimator, yield and Cpk.
#include "tiltbench/db/lot_statistics.hpp"

#include <algorithm>
#include <cmath>
#include <map>

namespace tiltbench::db {

double median_of(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const auto n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

const EstimateRow* LotMember::estimate(const std::string& name) const {
    for (const auto& e : estimates)
        if (e.estimator == name) return &e;
    return nullptr;
}

namespace {

struct Moments {
    double mean = 0, stddev = 0;
};
// Mean and sample standard deviation (n - 1); stddev 0 for one value, and
// below kSpreadFloorDeg (the rounding of equal values' mean).
Moments moments(const std::vector<double>& v) {
    Moments m;
    for (double x : v) m.mean += x;
    m.mean /= static_cast<double>(v.size());
    double ss = 0;
    for (double x : v) ss += (x - m.mean) * (x - m.mean);
    m.stddev = v.size() > 1 ? std::sqrt(ss / static_cast<double>(v.size() - 1)) : 0.0;
    if (m.stddev < kSpreadFloorDeg) m.stddev = 0;
    return m;
}

// Process capability against a two-sided spec |E| <= L (LSL = -L, USL = +L):
//   Cpk = min(USL - mean, mean - LSL) / (3 sd) = (L - |mean|) / (3 sd).
// None below two values or with no spread.
std::optional<double> cpk_of(const std::vector<double>& e, std::optional<double> limit_deg) {
    if (!limit_deg || e.size() < 2) return std::nullopt;
    const auto m = moments(e);
    if (!(m.stddev > 0)) return std::nullopt;
    return (*limit_deg - std::fabs(m.mean)) / (3 * m.stddev);
}

// The estimator the verdicts judged by (the most common, normally the only
// one), every limit they used, and the E values the judging estimator gave.
struct Judging {
    std::string estimator;
    std::vector<double> limits_deg;
    std::optional<double> limit_deg;
    int judged = 0, passed = 0;
};
Judging judging_of(const std::vector<LotMember>& members) {
    Judging j;
    std::map<std::string, int> votes;
    for (const auto& m : members) {
        if (!m.verdict) continue;
        ++j.judged;
        if (m.verdict->pass) ++j.passed;
        ++votes[m.verdict->estimator];
        if (std::find(j.limits_deg.begin(), j.limits_deg.end(), m.verdict->limit_deg) == j.limits_deg.end())
            j.limits_deg.push_back(m.verdict->limit_deg);
    }
    int best = 0;
    for (const auto& [name, n] : votes)
        if (n > best) {
            best = n;
            j.estimator = name;
        }
    std::sort(j.limits_deg.begin(), j.limits_deg.end());
    if (j.limits_deg.size() == 1) j.limit_deg = j.limits_deg.front();
    return j;
}

// The judged members' E: the value each verdict judged (a device judged by
// its reversal pair beside one judged by a single sweep); none from a
// verdict that had no value to judge.
std::vector<double> judged_values(const std::vector<LotMember>& members) {
    std::vector<double> e;
    for (const auto& m : members)
        if (m.verdict && m.verdict->misalignment_deg) e.push_back(*m.verdict->misalignment_deg);
    return e;
}

// One value to compare: whose, from which sweep, with its own u.
struct Value {
    const LotMember* member;
    double x, u;
};

// The moments, the robust centre and spread, and the outliers of `rows`
// (lot_statistics.hpp's rule): z_i = (x_i - median) / sqrt(s^2 + u_i^2) with
// s = MAD / 0.6745; with MAD = 0 (more than half the values equal) the mean
// absolute deviation stands in, s = 1.253314 MeanAD (both are sigma for
// normal data). Flagged at |z| > threshold.
void describe(EstimatorStatistics& s, const std::vector<Value>& rows, double threshold) {
    s.devices = static_cast<int>(rows.size());
    if (rows.empty()) return;
    std::vector<double> v, dev;
    double sum_abs = 0;
    for (const auto& r : rows) {
        v.push_back(r.x);
        sum_abs += std::fabs(r.x);
    }
    const auto mom = moments(v);
    s.mean_deg = mom.mean;
    if (v.size() > 1) s.stddev_deg = mom.stddev;  // none from one value
    s.mean_abs_deg = sum_abs / static_cast<double>(v.size());
    s.min_deg = *std::min_element(v.begin(), v.end());
    s.max_deg = *std::max_element(v.begin(), v.end());
    const double med = median_of(v);
    s.median_deg = med;
    double mean_ad = 0;
    for (double x : v) {
        dev.push_back(std::fabs(x - med));
        mean_ad += std::fabs(x - med);
    }
    mean_ad /= static_cast<double>(v.size());
    const double mad = median_of(dev);
    s.mad_deg = mad;
    const double spread = mad > 0 ? mad / 0.6745 : 1.253314 * mean_ad;
    if (static_cast<int>(v.size()) < kMinOutlierDevices) return;
    for (const auto& r : rows) {
        const double scale = std::sqrt(spread * spread + r.u * r.u);
        if (!(scale > 0)) continue;
        if (const double z = (r.x - med) / scale; std::fabs(z) > threshold)
            s.outliers.push_back({r.member->serial, r.member->sweep_id, r.x, z, r.u});
    }
}

// Which values of an estimator compare: a reversal's by its axis (0/180:
// E_x, 90/270: E_y), a single sweep's by its orientation.
int kind_of(const std::string& estimator, int orientation_deg) {
    return estimator == "reversal" ? orientation_deg % 180 : orientation_deg;
}

EstimatorStatistics statistics_of(const std::string& estimator, const std::vector<LotMember>& members, double threshold) {
    EstimatorStatistics s;
    s.estimator = estimator;
    std::vector<Value> rows;
    std::map<int, int> kinds;
    for (const auto& m : members)
        if (const auto* e = m.estimate(estimator); e && e->ok && e->misalignment_deg) {
            rows.push_back({&m, *e->misalignment_deg, e->uncertainty_deg.value_or(0.0)});
            ++kinds[kind_of(estimator, m.orientation_deg)];
        }
    if (kinds.size() > 1) {  // the most common kind (the lowest on a tie)
        int best = kinds.begin()->first;
        for (const auto& [k, n] : kinds)
            if (n > kinds[best]) best = k;
        const auto before = rows.size();
        std::erase_if(rows, [&](const Value& r) { return kind_of(estimator, r.member->orientation_deg) != best; });
        s.left_out = static_cast<int>(before - rows.size());
        s.orientation_deg = best;
    } else if (!kinds.empty()) {
        s.orientation_deg = kinds.begin()->first;
    }
    describe(s, rows, threshold);
    return s;
}

// The decided members' judged values with their determinations' u.
EstimatorStatistics judged_statistics(const std::vector<LotMember>& members, double threshold) {
    EstimatorStatistics s;
    s.estimator = "judged";
    std::vector<Value> rows;
    for (const auto& m : members)
        if (m.verdict && m.verdict->misalignment_deg)
            rows.push_back({&m, *m.verdict->misalignment_deg, m.determination && m.determination->u_deg ? *m.determination->u_deg : 0.0});
    describe(s, rows, threshold);
    return s;
}

}  // namespace

LotStatistics lot_statistics_of(const std::string& lot, const LotMembers& data, const std::vector<std::string>& estimators,
                                double outlier_z) {
    LotStatistics out;
    out.lot = lot;
    out.part_number = data.part_number;
    out.outlier_z = outlier_z;
    out.devices = static_cast<int>(data.members.size());
    for (const auto& name : estimators) out.estimators.push_back(statistics_of(name, data.members, outlier_z));
    out.judged_values = judged_statistics(data.members, outlier_z);
    const auto j = judging_of(data.members);
    out.judging_estimator = j.estimator;
    out.limits_deg = j.limits_deg;
    out.limit_deg = j.limit_deg;
    out.judged = j.judged;
    out.passed = j.passed;
    if (j.judged > 0) out.yield = static_cast<double>(j.passed) / j.judged;
    out.cpk = cpk_of(judged_values(data.members), j.limit_deg);
    for (const auto& m : data.members) {
        if (!m.verdict) out.unjudged.push_back(m.serial);
        if (!m.verdict && m.determination)
            out.undecided.push_back({m.serial, m.determination->id, m.determination->state, m.determination->reason});
        else if (m.verdict && !m.verdict->pass) out.failures.push_back({m.serial, m.sweep_id, m.verdict->misalignment_deg});
        if (const auto it = data.earlier.find(m.serial); it != data.earlier.end())
            out.retests.push_back({m.serial, m.sweep_id, it->second});
    }
    return out;
}

void trend_of(LotTrend& t, const LotTally& tally) {
    std::map<std::string, int> votes;
    std::map<Quantity, int> quantities;
    std::vector<double> limits;
    for (const auto& g : tally.judging) {
        if (g.judged <= 0) continue;
        t.judged += g.judged;
        t.passed += g.passed;
        votes[g.estimator] += g.judged;
        quantities[g.quantity] += g.judged;
        if (std::find(limits.begin(), limits.end(), g.limit_deg) == limits.end()) limits.push_back(g.limit_deg);
    }
    t.devices = tally.devices;
    int best = 0;
    for (const auto& [name, n] : votes)
        if (n > best) {
            best = n;
            t.estimator = name;
        }
    best = 0;
    for (const auto& [q, n] : quantities)
        if (n > best) {
            best = n;
            t.quantity = to_string(q);
        }
    if (limits.size() == 1) t.limit_deg = limits.front();
    if (t.judged > 0) t.yield = static_cast<double>(t.passed) / t.judged;
    if (tally.valued <= 0) return;
    t.mean_deg = tally.mean_deg;
    if (tally.valued < 2) return;
    double sd = std::sqrt(std::max(0.0, tally.ss_deg2) / static_cast<double>(tally.valued - 1));
    if (sd < kSpreadFloorDeg) sd = 0;
    t.stddev_deg = sd;
    if (t.limit_deg && sd > 0) t.cpk = (*t.limit_deg - std::fabs(tally.mean_deg)) / (3 * sd);
}

ControlChart individuals_chart(const std::vector<double>& x) {
    ControlChart c;
    if (x.empty()) return c;
    double sum = 0;
    for (double v : x) sum += v;
    c.centre = sum / static_cast<double>(x.size());
    if (x.size() < 2) return c;
    double mr_sum = 0;
    for (std::size_t i = 1; i < x.size(); ++i) {
        c.moving_ranges.push_back(std::fabs(x[i] - x[i - 1]));
        mr_sum += c.moving_ranges.back();
    }
    c.mr_bar = mr_sum / static_cast<double>(c.moving_ranges.size());
    c.ucl = *c.centre + 2.66 * *c.mr_bar;
    c.lcl = *c.centre - 2.66 * *c.mr_bar;
    c.mr_ucl = 3.267 * *c.mr_bar;
    for (std::size_t i = 0; i < x.size(); ++i)
        if (x[i] > *c.ucl || x[i] < *c.lcl) c.outside.push_back(i);
    for (std::size_t i = 1; i < x.size(); ++i)
        if (c.moving_ranges[i - 1] > *c.mr_ucl) c.mr_outside.push_back(i);
    return c;
}

std::vector<LotDeviceRow> lot_devices_of(const LotMembers& data, const std::string& estimator) {
    std::string name = estimator;
    if (name.empty()) name = judging_of(data.members).estimator;
    if (name.empty()) name = "sine_fit";
    std::vector<LotDeviceRow> out;
    for (const auto& m : data.members) {
        LotDeviceRow r;
        r.serial = m.serial;
        r.sweep_id = m.sweep_id;
        r.run_id = m.run_id;
        r.estimator = name;
        r.verdict = m.verdict;
        r.finished_utc = m.finished_utc;
        r.operator_name = m.operator_name;
        r.station = m.station;
        r.determination = m.determination;
        r.orientation_deg = m.orientation_deg;
        r.partner_sweep_id = m.partner_sweep_id;
        if (const auto* e = m.estimate(name)) r.flags = e->flags;
        if (const auto* e = m.estimate(name); e && e->ok) {
            r.misalignment_deg = e->misalignment_deg;
            r.uncertainty_deg = e->uncertainty_deg;
            r.offset_v = e->offset_v;
            r.sensitivity_v_per_g = e->sensitivity_v_per_g;
        }
        // A and B of the sine fit when the estimator asked for has none.
        if (const auto* sf = m.estimate("sine_fit"); sf && sf->ok && !r.offset_v) {
            r.offset_v = sf->offset_v;
            r.sensitivity_v_per_g = sf->sensitivity_v_per_g;
        }
        out.push_back(std::move(r));
    }
    return out;
}

}  // namespace tiltbench::db
