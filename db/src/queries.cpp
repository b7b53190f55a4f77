// The store's reads: a run's record, the lists (runs, devices, lots), a
// device's history, lot statistics and a part's trend, exports, the audit
// log. Every multi-statement read runs in one read transaction: one snapshot.
#include <sstream>
#include <algorithm>
#include <unordered_map>
#include <cmath>
#include <map>

#include "statement.hpp"
#include "tiltbench/db/lot_statistics.hpp"
#include "tiltbench/db/run_state.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::db {

namespace {
// Sweep s's latest determination that uses it, "id state" (db::determination_ref reads it), NULL for none.
constexpr const char* kSweepDetermination =
    "(SELECT t.id || ' ' || t.state FROM determinations t WHERE t.device_id = s.device_id "
    "  AND (' ' || t.sweep_ids || ' ') LIKE ('% ' || s.id || ' %') ORDER BY t.id DESC LIMIT 1)";
}  // namespace

namespace {

std::int64_t clamp_limit(std::int64_t limit) { return std::max<std::int64_t>(0, limit); }

// An estimate from its columns from `i` on: estimator, ok, misalignment_deg,
// uncertainty_deg, result_json, offset_v, sensitivity_v_per_g, informative,
// flags, fixture_offset_id, fixture_offset_deg.
EstimateRow estimate_from(const sql::Row& c, int i) {
    EstimateRow e{c.text(i), c.flag(i + 1), c.opt_real(i + 2), c.opt_real(i + 3), c.text(i + 4), c.opt_real(i + 5), c.opt_real(i + 6)};
    if (!c.null(i + 7)) e.informative = c.flag(i + 7);
    e.flags = c.text(i + 8);
    e.fixture_offset_id = c.opt_i64(i + 9);
    e.fixture_offset_deg = c.opt_real(i + 10);
    return e;
}

// The largest UTF-8 character: every serial that starts with `prefix` sorts
// before prefix + this (BINARY collation), so a prefix is an index range.
const std::string kAfterEverything = "\xF4\x8F\xBF\xBF";

}  // namespace

// ---- runs ---------------------------------------------------------------------------------------

RunRow Store::run(std::int64_t run_id) {
    RunRow out;
    const bool found = first(
        "SELECT r.id, st.name, COALESCE(f.name, ''), COALESCE(l.name, ''), r.part_number, r.operator, r.profile, r.config_json, "
        "r.config_hash, r.software_version, r.git_commit, r.started_utc, r.points_planned, r.judged, r.inclinometer_model, "
        "r.inclinometer_serial, r.inclinometer_calibration_due, r.fixture_model, r.fixture_serial, r.fixture_calibration_due, "
        "r.calibration_override, r.started_by, r.customer, r.received_date, r.item_condition "
        "FROM runs r JOIN stations st ON st.id = r.station_id LEFT JOIN fixtures f ON f.id = r.fixture_id "
        "LEFT JOIN lots l ON l.id = r.lot_id WHERE r.id = ?1",
        "read run " + std::to_string(run_id),
        [&](const sql::Row& c) {
            out = RunRow{c.i64(0), c.text(1), c.text(2), c.text(3), c.text(4), c.text(5), c.text(6), c.text(7), c.text(8),
                         c.text(9), c.text(10), c.text(11), c.opt_i32(12), c.flag(13),
                         Instrument{c.text(14), c.text(15), c.text(16)}, Instrument{c.text(17), c.text(18), c.text(19)},
                         c.text(20), c.text(21), Receipt{c.text(22), c.text(23), c.text(24)}};
        },
        run_id);
    if (!found) throw NotFound("no run " + std::to_string(run_id));
    return out;
}

std::vector<RunSummary> Store::runs(const RunFilter& f) {
    // The state from the sweeps' statuses: the one rule (run_state.hpp).
    static const std::string q =
        "SELECT r.id, r.started_utc, st.name, COALESCE(l.name, ''), r.part_number, r.profile, r.operator, r.judged, "
        "(SELECT " + run_state_sql("SUM(s.status = '%s') > 0") + " FROM sweeps s WHERE s.run_id = r.id) AS state, "
        "(SELECT MIN(s.orientation_deg) FROM sweeps s WHERE s.run_id = r.id) "
        "FROM runs r JOIN stations st ON st.id = r.station_id LEFT JOIN lots l ON l.id = r.lot_id "
        "WHERE (?1 = 0 OR r.id < ?1) AND (?2 = '' OR l.name = ?2) AND (?3 = '' OR r.part_number = ?3) "
        "AND (?4 = '' OR st.name = ?4) "
        "AND (?5 = '' OR r.id IN (SELECT s.run_id FROM devices d JOIN sweeps s ON s.device_id = d.id WHERE d.serial = ?5)) "
        "AND (?6 = '' OR r.started_utc >= ?6) AND (?7 = '' OR r.started_utc <= ?7) AND (?8 = '' OR state = ?8) "
        "ORDER BY r.id DESC LIMIT ?9";
    std::vector<RunSummary> out;
    read_transaction("list the runs", [&] {
        each(q.c_str(), "list the runs",
             [&](const sql::Row& c) {
                 out.push_back(run_summary_from(c));
             },
             f.before_id, f.lot, f.part_number, f.station, f.device, f.range.from_utc, f.range.to_utc, f.state,
             clamp_limit(f.limit));
        static const std::string kRunMembers =
            std::string("SELECT s.id, d.serial, s.channel, s.status, v.pass, v.limit_deg, v.estimator, v.misalignment_deg, ") +
            kSweepDetermination +
            " FROM sweeps s JOIN devices d ON d.id = s.device_id LEFT JOIN verdicts v ON v.sweep_id = s.id "
            "WHERE s.run_id = ?1 ORDER BY s.id";
        for (auto& r : out)
            each(kRunMembers.c_str(),
                 "list the sweeps of run " + std::to_string(r.id),
                 [&](const sql::Row& c) {
                     r.sweeps.push_back(run_member_from(c));
                 },
                 r.id);
    });
    return out;
}

// ---- devices ----------------------------------------------------------------------------------

std::vector<DeviceSummary> Store::devices(const std::string& prefix, const std::string& after, std::int64_t limit) {
    std::vector<DeviceSummary> out;
    read_transaction("list the devices", [&] {
        each("SELECT d.serial, d.part_number, d.created_utc, "
             "(SELECT COUNT(*) FROM sweeps s WHERE s.device_id = d.id), "
             "COALESCE((SELECT MAX(s.started_utc) FROM sweeps s WHERE s.device_id = d.id), ''), "
             "COALESCE((SELECT l.name FROM sweeps s JOIN runs r ON r.id = s.run_id JOIN lots l ON l.id = r.lot_id "
             "  WHERE s.device_id = d.id ORDER BY s.started_utc DESC, s.id DESC LIMIT 1), ''), "
             "(SELECT t.state FROM determinations t WHERE t.device_id = d.id ORDER BY t.id DESC LIMIT 1) "
             "FROM devices d WHERE d.serial >= ?1 AND d.serial < ?2 AND d.serial > ?3 ORDER BY d.serial LIMIT ?4",
             "list the devices",
             [&](const sql::Row& c) {
                 DeviceSummary d{c.text(0), c.text(1), c.text(2), c.i32(3), c.text(4), c.text(5), std::nullopt, std::nullopt};
                 if (!c.null(6)) d.set_last(determination_state(c.text(6)));
                 out.push_back(std::move(d));
             },
             prefix, prefix + kAfterEverything, after, clamp_limit(limit));
    });
    return out;
}

std::vector<Store::ReversalResult> Store::device_reversals(const std::string& serial) {
    std::vector<ReversalResult> out;
    const std::string what = "read the reversal results of device '" + serial + "'";
    read_transaction(what, [&] {
        if (!device_id(serial)) throw NotFound("no device with serial '" + serial + "'");
        each("SELECT s.id, s.run_id, s.orientation_deg, e.misalignment_deg, e.uncertainty_deg, e.flags, s.started_utc "
             "FROM sweeps s JOIN devices d ON d.id = s.device_id JOIN estimates e ON e.sweep_id = s.id "
             "WHERE d.serial = ?1 AND s.status = 'completed' AND e.estimator = 'reversal' AND e.ok = 1 "
             "AND e.misalignment_deg IS NOT NULL AND e.uncertainty_deg IS NOT NULL "
             "ORDER BY s.started_utc DESC, s.id DESC",
             what,
             [&](const sql::Row& c) {
                 out.push_back({c.i64(0), c.i64(1), c.i32(2), c.real(3), c.real(4), c.text(5), c.text(6)});
             },
             serial);
    });
    return out;
}

std::optional<Store::Timing> Store::latest_timing() {
    std::optional<Timing> out;
    read_transaction("read the station's timing", [&] {
        Timing t;
        if (!first("SELECT id, run_id FROM sweeps WHERE status = 'completed' ORDER BY finished_utc DESC, id DESC LIMIT 1",
                   "find the latest completed sweep", [&](const sql::Row& c) {
                       t.sweep_id = c.i64(0);
                       t.run_id = c.i64(1);
                   }))
            return;
        std::vector<double> at_s;
        each("SELECT julianday(time_utc) * 86400.0, samples FROM points WHERE sweep_id = ?1 ORDER BY seq",
             "read the times of sweep " + std::to_string(t.sweep_id),
             [&](const sql::Row& c) {
                 at_s.push_back(c.real(0));
                 t.samples_per_point = std::max(t.samples_per_point, c.i32(1));
             },
             t.sweep_id);
        if (at_s.size() < 2) return;
        std::vector<double> gaps;
        for (std::size_t i = 1; i < at_s.size(); ++i) gaps.push_back(at_s[i] - at_s[i - 1]);
        t.points = static_cast<int>(at_s.size());
        t.seconds_per_point = median_of(gaps);
        out = t;
    });
    return out;
}

std::vector<HistoryEntry> Store::device_history(const std::string& serial, const Page& page) {
    std::vector<HistoryEntry> out;
    const std::string what = "read the history of '" + serial + "'";
    read_transaction(what, [&] {
        const auto device = device_id(serial);
        if (!device) throw NotFound("no device with serial '" + serial + "'");
        // Three statements, none with a subquery a row: the page of sweeps'
        // records with their verdicts, all their estimates (the same page,
        // joined), and the device's determinations, newest first, whose
        // sweep ids name the determination each sweep shows.
        static const std::string q = std::string("SELECT ") + kSweepLineColumns + ", v.pass, v.limit_deg, v.estimator, v.misalignment_deg" +
                                     kSweepJoins + "LEFT JOIN verdicts v ON v.sweep_id = s.id "
                                     "WHERE s.device_id = ?1 ORDER BY s.started_utc DESC, s.id DESC LIMIT ?2 OFFSET ?3";
        each(q.c_str(), what,
             [&](const sql::Row& c) {
                 HistoryEntry h;
                 h.sweep = sweep_line_from(c);
                 constexpr auto v = kSweepLineColumnCount;
                 if (!c.null(v)) h.verdict = verdict_from(c, v);
                 out.push_back(std::move(h));
             },
             *device, clamp_limit(page.limit), std::max<std::int64_t>(0, page.offset));
        if (out.empty()) return;
        static const std::string eq = "SELECT e.sweep_id, e.estimator, e.ok, e.misalignment_deg, e.uncertainty_deg, '', e.offset_v, "
                                      "e.sensitivity_v_per_g, e.informative, e.flags, e.fixture_offset_id, e.fixture_offset_deg "
                                      "FROM (SELECT s.id FROM sweeps s WHERE s.device_id = ?1 "
                                      "ORDER BY s.started_utc DESC, s.id DESC LIMIT ?2 OFFSET ?3) page "
                                      "JOIN estimates e ON e.sweep_id = page.id ORDER BY e.sweep_id, e.estimator";
        std::unordered_map<std::int64_t, std::size_t> at;
        for (std::size_t i = 0; i < out.size(); ++i) at.emplace(out[i].sweep.id, i);
        each(eq.c_str(), what,
             [&](const sql::Row& c) {
                 const auto it = at.find(c.i64(0));
                 if (it != at.end()) out[it->second].estimates.push_back(estimate_from(c, 1));
             },
             *device, clamp_limit(page.limit), std::max<std::int64_t>(0, page.offset));
        // Each sweep's determination: the device's latest (highest id) whose
        // sweeps include it (a state word no reader knows gives none, as determination_ref).
        std::vector<bool> shown(out.size(), false);
        each("SELECT id || ' ' || state, sweep_ids FROM determinations WHERE device_id = ?1 ORDER BY id DESC", what,
             [&](const sql::Row& c) {
                 const auto ref = determination_ref(c.text(0));
                 for (const auto id : ids_of(c.text(1)))
                     if (const auto it = at.find(id); it != at.end() && !shown[it->second]) {
                         out[it->second].determination = ref;
                         shown[it->second] = true;
                     }
             },
             *device);
    });
    return out;
}

// ---- lots ----------------------------------------------------------------------------------------

std::vector<LotSummary> Store::lots(const LotFilter& f) {
    // One row a lot: its summary (schema 14), kept by the records' triggers;
    // the page by last activity (its runs' start times).
    std::vector<LotSummary> out;
    read_transaction("list the lots", [&] {
        each("SELECT l.name, l.part_number, l.created_utc, COALESCE(m.first_run_utc, ''), COALESCE(m.last_run_utc, ''), "
             "m.devices, COALESCE(j.judged, 0), COALESCE(j.passed, 0), m.sweeps FROM lots l JOIN lot_summary m ON m.lot_id = l.id "
             "LEFT JOIN (SELECT lot_id, SUM(judged) AS judged, SUM(passed) AS passed FROM lot_tally GROUP BY lot_id) j "
             "  ON j.lot_id = l.id "
             "WHERE (?1 = '' OR l.part_number = ?1) AND (?2 = '' OR m.last_run_utc >= ?2) "
             "AND (?3 = '' OR m.first_run_utc <= ?3) "
             "ORDER BY COALESCE(m.last_run_utc, l.created_utc) DESC, l.name LIMIT ?4 OFFSET ?5",
             "list the lots",
             [&](const sql::Row& c) { out.push_back(lot_line_from(c)); },
             f.part_number, f.range.from_utc, f.range.to_utc, clamp_limit(f.page.limit), std::max<std::int64_t>(0, f.page.offset));
    });
    return out;
}

void Store::lot_members(const std::string& lot, const DateRange& range, LotMembers& out) {
    const std::string what = "read the members of lot '" + lot + "'";
    std::int64_t id = 0;
    if (!first("SELECT id, part_number FROM lots WHERE name = ?1", what,
               [&](const sql::Row& c) {
                   id = c.i64(0);
                   out.part_number = c.text(1);
               },
               lot))
        throw NotFound("no lot '" + lot + "'");
    // Each device's latest determination in the lot (its judged sweep started
    // within the range, when one is given): the highest id, by the index
    // determinations_lot. Then the estimates of its judged sweep, and its
    // earlier decided ones: the retests (a pending or review one is a step of
    // the same plan, and one whose sweep a later one uses again, a pair's first half or a review's
    // answer, is part of that one).
    static const std::string kLatest =
        "WITH latest AS (SELECT t.device_id, MAX(t.id) AS id FROM determinations t JOIN sweeps s ON s.id = t.sweep_id "
        "  WHERE t.lot_id = ?1 AND (?2 = '' OR s.started_utc >= ?2) AND (?3 = '' OR s.started_utc <= ?3) GROUP BY t.device_id) ";
    static const std::string kMembers =
        kLatest + kDeterminationColumns + "JOIN latest m ON m.id = t.id ORDER BY d.serial";
    static const std::string kWhere =
        kLatest + "SELECT t.id, s.run_id, COALESCE(s.finished_utc, ''), r.operator, st.name, s.orientation_deg, s.partner_sweep_id "
                  "FROM latest m "
                  "JOIN determinations t ON t.id = m.id JOIN sweeps s ON s.id = t.sweep_id JOIN runs r ON r.id = s.run_id "
                  "JOIN stations st ON st.id = r.station_id";
    static const std::string kEstimates =
        kLatest + "SELECT t.id, e.estimator, e.ok, e.misalignment_deg, e.uncertainty_deg, e.offset_v, e.sensitivity_v_per_g, e.flags "
                  "FROM latest m JOIN determinations t ON t.id = m.id CROSS JOIN estimates e ON e.sweep_id = t.sweep_id";
    static const std::string kEarlier =
        kLatest + "SELECT d.serial, t.sweep_id FROM latest m JOIN devices d ON d.id = m.device_id "
                  "CROSS JOIN determinations t ON t.lot_id = ?1 AND t.device_id = m.device_id AND t.id < m.id "
                  "JOIN sweeps s ON s.id = t.sweep_id "
                  "WHERE t.state NOT IN ('pending', 'review') AND (?2 = '' OR s.started_utc >= ?2) AND (?3 = '' OR s.started_utc <= ?3) "
                  "AND NOT EXISTS (SELECT 1 FROM determinations l WHERE l.lot_id = ?1 AND l.device_id = t.device_id "
                  "  AND l.id > t.id AND (' ' || l.sweep_ids || ' ') LIKE ('% ' || t.sweep_id || ' %')) "
                  "ORDER BY d.serial, t.id DESC";
    std::map<std::int64_t, std::size_t> by_id;
    each(kMembers.c_str(), what,
         [&](const sql::Row& c) {
             LotMember m;
             m.determination = determination_row(c);
             m.serial = m.determination->serial;
             m.sweep_id = m.determination->sweep_id;
             m.verdict = verdict_of(*m.determination);
             by_id[m.determination->id] = out.members.size();
             out.members.push_back(std::move(m));
         },
         id, range.from_utc, range.to_utc);
    each(kWhere.c_str(), what,
         [&](const sql::Row& c) {
             auto& m = out.members[by_id.at(c.i64(0))];
             m.run_id = c.i64(1);
             m.finished_utc = c.text(2);
             m.operator_name = c.text(3);
             m.station = c.text(4);
             m.orientation_deg = c.i32(5);
             m.partner_sweep_id = c.opt_i64(6);
         },
         id, range.from_utc, range.to_utc);
    each(kEstimates.c_str(), what,
         [&](const sql::Row& c) {
             const auto it = by_id.find(c.i64(0));
             if (it == by_id.end()) return;
             db::EstimateRow e{c.text(1), c.flag(2), c.opt_real(3), c.opt_real(4), std::string(), c.opt_real(5), c.opt_real(6)};
             e.flags = c.text(7);
             out.members[it->second].estimates.push_back(std::move(e));
         },
         id, range.from_utc, range.to_utc);
    each(kEarlier.c_str(), what, [&](const sql::Row& c) { out.earlier[c.text(0)].push_back(c.i64(1)); }, id, range.from_utc,
         range.to_utc);
}

LotStatistics Store::lot_statistics(const std::string& lot, const std::vector<std::string>& estimators, const DateRange& range,
                                    double outlier_z) {
    LotMembers data;
    read_transaction("statistics of lot '" + lot + "'", [&] { lot_members(lot, range, data); });
    return lot_statistics_of(lot, data, estimators, outlier_z);
}

std::vector<LotTrend> Store::part_trend(const std::string& part_number, const DateRange& range) {
    // The lots with sweeps by their first, each from its summary (schema 14).
    std::vector<LotTrend> out;
    std::vector<LotTally> tallies;
    std::map<std::int64_t, std::size_t> by_lot;
    read_transaction("the trend of part '" + part_number + "'", [&] {
        each("SELECT l.id, l.name, m.first_sweep_utc, m.last_sweep_utc, m.devices, m.valued, "
             "COALESCE(m.ref_deg + m.sum_dev / m.valued, 0), m.sumsq_dev - m.sum_dev * m.sum_dev / MAX(m.valued, 1) "
             "FROM lots l JOIN lot_summary m ON m.lot_id = l.id WHERE l.part_number = ?1 AND m.sweeps > 0 "
             "AND (?2 = '' OR m.last_sweep_utc >= ?2) AND (?3 = '' OR m.first_sweep_utc <= ?3) "
             "ORDER BY m.first_sweep_utc, l.name",
             "list the lots of part '" + part_number + "'",
             [&](const sql::Row& c) {
                 LotTrend t;
                 t.lot = c.text(1);
                 t.first_utc = c.text(2);
                 t.last_utc = c.text(3);
                 LotTally tally;
                 tally.devices = c.i32(4);
                 tally.valued = c.i32(5);
                 tally.mean_deg = c.real(6);
                 tally.ss_deg2 = c.real(7);
                 by_lot[c.i64(0)] = out.size();
                 out.push_back(std::move(t));
                 tallies.push_back(std::move(tally));
             },
             part_number, range.from_utc, range.to_utc);
        each("SELECT g.lot_id, g.estimator, g.quantity, g.limit_deg, g.judged, g.passed FROM lots l "
             "JOIN lot_tally g ON g.lot_id = l.id WHERE l.part_number = ?1 AND g.judged > 0",
             "count the lots of part '" + part_number + "'",
             [&](const sql::Row& c) {
                 const auto it = by_lot.find(c.i64(0));
                 if (it == by_lot.end()) return;  // a lot outside the range
                 tallies[it->second].judging.push_back(
                     {c.text(1), quantity(c.text(2)).value_or(Quantity::E), c.real(3), c.i32(4), c.i32(5)});
             },
             part_number);
    });
    for (std::size_t i = 0; i < out.size(); ++i) trend_of(out[i], tallies[i]);
    return out;
}

std::vector<LotDeviceRow> Store::lot_devices(const std::string& lot, const std::string& estimator) {
    LotMembers data;
    read_transaction("export lot '" + lot + "'", [&] { lot_members(lot, {}, data); });
    return lot_devices_of(data, estimator);
}

// ---- fixtures, verdicts, estimates ------------------------------------------------------------

namespace {
constexpr const char* kFixtureOffsetColumns =
    "SELECT id, fixture_id, offset_deg, uncertainty_deg, measured_utc, COALESCE(sweep_id, 0), COALESCE(partner_sweep_id, 0), "
    "run_id, partner_run_id, COALESCE(devices, 1), chi2, dof, p_value, consistent, "
    "COALESCE(julianday('now') - julianday(measured_utc), 0) FROM fixture_offsets ";
FixtureOffset fixture_offset_row(const sql::Row& c) {
    FixtureOffset o;
    o.id = c.i64(0);
    o.fixture_id = c.i64(1);
    o.offset_deg = c.real(2);
    o.uncertainty_deg = c.real(3);
    o.measured_utc = c.text(4);
    o.sweep_id = c.i64(5);
    o.partner_sweep_id = c.i64(6);
    o.run_id = c.opt_i64(7);
    o.partner_run_id = c.opt_i64(8);
    o.devices = c.i32(9);
    o.chi2 = c.opt_real(10);
    o.dof = c.opt_i32(11);
    o.p_value = c.opt_real(12);
    if (!c.null(13)) o.consistent = c.flag(13);
    o.age_days = c.real(14);
    return o;
}
}  // namespace

std::vector<FixtureOffset> Store::fixture_offsets(std::int64_t fixture_id) {
    static const std::string q = std::string(kFixtureOffsetColumns) + "WHERE fixture_id = ?1 ORDER BY measured_utc, id";
    std::vector<FixtureOffset> out;
    each(q.c_str(), "read the offsets of fixture " + std::to_string(fixture_id),
         [&](const sql::Row& c) { out.push_back(fixture_offset_row(c)); }, fixture_id);
    return out;
}

std::optional<FixtureOffset> Store::current_fixture_offset(std::int64_t fixture_id) {
    static const std::string q = std::string(kFixtureOffsetColumns) +
                                 "WHERE fixture_id = ?1 AND COALESCE(consistent, 1) = 1 ORDER BY measured_utc DESC, id DESC LIMIT 1";
    std::optional<FixtureOffset> out;
    first(q.c_str(), "read the offset of fixture " + std::to_string(fixture_id),
          [&](const sql::Row& c) { out = fixture_offset_row(c); }, fixture_id);
    return out;
}

namespace {
constexpr const char* kCampaignColumns =
    "SELECT c.id, s.name, c.orientations, c.request_json, c.created_utc, e.state, e.reason, e.time_utc "
    "FROM campaigns c JOIN stations s ON s.id = c.station_id LEFT JOIN campaign_ends e ON e.campaign_id = c.id ";
}  // namespace

CampaignRow Store::campaign(std::int64_t campaign_id) {
    std::optional<CampaignRow> out;
    const std::string what = "read campaign " + std::to_string(campaign_id);
    first((std::string(kCampaignColumns) + "WHERE c.id = ?1").c_str(), what,
          [&](const sql::Row& c) {
              CampaignRow r;
              r.id = c.i64(0);
              r.station = c.text(1);
              std::istringstream list(c.text(2));
              for (int o; list >> o;) r.orientations_deg.push_back(o);
              r.request_json = c.text(3);
              r.created_utc = c.text(4);
              if (!c.null(5)) r.end_state = c.text(5);
              r.end_reason = c.text(6);
              r.ended_utc = c.text(7);
              out = std::move(r);
          },
          campaign_id);
    if (!out) throw NotFound("no campaign " + std::to_string(campaign_id));
    each("SELECT run_id FROM campaign_runs WHERE campaign_id = ?1 ORDER BY step", what,
         [&](const sql::Row& c) { out->run_ids.push_back(c.i64(0)); }, campaign_id);
    return std::move(*out);
}

std::vector<CampaignRow> Store::campaigns(std::int64_t limit) {
    std::vector<std::int64_t> ids;
    each("SELECT id FROM campaigns ORDER BY id DESC LIMIT ?1", "list the campaigns",
         [&](const sql::Row& c) { ids.push_back(c.i64(0)); }, limit);
    std::vector<CampaignRow> out;
    for (auto id : ids) out.push_back(campaign(id));
    return out;
}

std::optional<std::int64_t> Store::campaign_of_run(std::int64_t run_id) {
    std::optional<std::int64_t> out;
    first("SELECT campaign_id FROM campaign_runs WHERE run_id = ?1", "find the campaign of run " + std::to_string(run_id),
          [&](const sql::Row& c) { out = c.i64(0); }, run_id);
    return out;
}

std::optional<std::int64_t> Store::find_fixture(const std::string& station, const std::string& name) {
    std::optional<std::int64_t> out;
    first("SELECT f.id FROM fixtures f JOIN stations s ON s.id = f.station_id WHERE s.name = ?1 AND f.name = ?2",
          "find fixture " + name, [&](const sql::Row& c) { out = c.i64(0); }, station, name);
    return out;
}

std::optional<Verdict> Store::verdict(std::int64_t sweep_id) {
    std::optional<Verdict> out;
    first("SELECT pass, limit_deg, estimator, misalignment_deg, reason, rule, expanded_uncertainty_deg FROM verdicts "
          "WHERE sweep_id = ?1",
          "read the verdict of sweep " + std::to_string(sweep_id),
          [&](const sql::Row& c) {
              out = verdict_from(c, 0, true);
          },
          sweep_id);
    return out;
}

std::vector<EstimateRow> Store::estimates_of(std::int64_t sweep_id, bool with_json) {
    std::vector<EstimateRow> out;
    const auto row = [&](const sql::Row& c) { out.push_back(estimate_from(c, 0)); };
    const std::string what = "read the estimates of sweep " + std::to_string(sweep_id);
    if (with_json)
        each("SELECT estimator, ok, misalignment_deg, uncertainty_deg, result_json, offset_v, sensitivity_v_per_g, "
             "informative, flags, fixture_offset_id, fixture_offset_deg FROM estimates WHERE sweep_id = ?1 ORDER BY estimator",
             what, row, sweep_id);
    else
        each("SELECT estimator, ok, misalignment_deg, uncertainty_deg, '', offset_v, sensitivity_v_per_g, "
             "informative, flags, fixture_offset_id, fixture_offset_deg FROM estimates WHERE sweep_id = ?1 ORDER BY estimator",
             what, row, sweep_id);
    return out;
}

std::vector<std::string> EstimateRow::flag_list() const {
    std::vector<std::string> out;
    std::size_t i = 0;
    while (i < flags.size()) {
        const std::size_t j = std::min(flags.find(' ', i), flags.size());
        if (j > i) out.push_back(flags.substr(i, j - i));
        i = j + 1;
    }
    return out;
}

bool EstimateRow::has_flag(const std::string& f) const {
    const auto all = flag_list();
    return std::find(all.begin(), all.end(), f) != all.end();
}

// ---- the audit log ------------------------------------------------------------------------------

std::vector<AuditEntry> Store::audit(const AuditFilter& f) {
    std::vector<AuditEntry> out;
    each("SELECT id, time_utc, client, action, run_id, outcome, status, reason, detail_json, user_name FROM audit "
         "WHERE (?1 = 0 OR id < ?1) AND (?2 = '' OR time_utc >= ?2) AND (?3 = '' OR time_utc <= ?3) "
         "AND (?4 IS NULL OR run_id = ?4) ORDER BY id DESC LIMIT ?5",
         "read the audit log",
         [&](const sql::Row& c) {
             out.push_back({c.i64(0), c.text(1), c.text(2), c.text(3), c.opt_i64(4), c.text(5), c.i32(6), c.text(7), c.text(8), "", c.text(9)});
         },
         f.before_id, f.range.from_utc, f.range.to_utc, f.run_id, clamp_limit(f.limit));
    return out;
}

}  // namespace tiltbench::db
