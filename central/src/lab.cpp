// Lab-wide reads (lab.hpp): the station's queries (db/src/queries.cpp) over
// the lab database, every join on (station, id), each device by serial and
// each lot by name across the stations. The numbers of a lot come from the
// same functions as a station's (db/lot_statistics.hpp).
#include "tiltbench/central/lab.hpp"
#include "tiltbench/db/row_readers.hpp"
#include "tiltbench/db/run_state.hpp"

#include <charconv>
#include <cstdlib>
#include <map>
#include <set>

#include "tiltbench/db/lot_statistics.hpp"

namespace tiltbench::central {

namespace {

// One row of a result, read by column as the station's sql::Row reads SQLite's.
struct Row {
    const std::vector<std::optional<std::string>>& v;
    bool null(std::size_t k) const { return !v.at(k); }
    std::string text(std::size_t k) const { return v.at(k).value_or(""); }
    std::int64_t i64(std::size_t k) const {
        std::int64_t x = 0;
        if (const auto& s = v.at(k)) std::from_chars(s->data(), s->data() + s->size(), x);
        return x;
    }
    int i32(std::size_t k) const { return static_cast<int>(i64(k)); }
    bool flag(std::size_t k) const { return i64(k) != 0 || text(k) == "t"; }
    double real(std::size_t k) const { return v.at(k) ? std::strtod(v.at(k)->c_str(), nullptr) : 0.0; }
    std::optional<double> opt_real(std::size_t k) const { return null(k) ? std::nullopt : std::optional<double>(real(k)); }
    std::optional<std::int64_t> opt_i64(std::size_t k) const { return null(k) ? std::nullopt : std::optional<std::int64_t>(i64(k)); }
    std::optional<int> opt_i32(std::size_t k) const { return null(k) ? std::nullopt : std::optional<int>(i32(k)); }
};

std::string num(std::int64_t x) { return std::to_string(x); }

// A sweep as the station's sweep_row reads it, its ids the lab's; its
// line alone (sweep_line_from: no count of points, no look for estimates).
#define TILTBENCH_SWEEP_LINE_COLUMNS                                                                                        \
    "s.lab_id, r.lab_id, s.device_id, d.serial, s.channel, s.status, s.reason, s.started_utc, COALESCE(s.finished_utc, ''), " \
    "s.orientation_deg, p.lab_id, s.station, r.operator, r.profile, r.config_hash, r.software_version, "                      \
    "r.git_commit, COALESCE(l.name, ''), r.part_number, r.judged, r.points_planned"
constexpr const char* kSweepLineColumns = TILTBENCH_SWEEP_LINE_COLUMNS;
constexpr const char* kSweepColumns = TILTBENCH_SWEEP_LINE_COLUMNS
    ", (SELECT COUNT(*) FROM points pt WHERE pt.station = s.station AND pt.sweep_id = s.id), "
    "EXISTS (SELECT 1 FROM estimates e WHERE e.station = s.station AND e.sweep_id = s.id)";
#undef TILTBENCH_SWEEP_LINE_COLUMNS
using db::kSweepColumnCount;
constexpr const char* kSweepJoins =
    " FROM sweeps s JOIN devices d ON d.station = s.station AND d.id = s.device_id "
    "JOIN runs r ON r.station = s.station AND r.id = s.run_id "
    "LEFT JOIN lots l ON l.station = r.station AND l.id = r.lot_id "
    "LEFT JOIN sweeps p ON p.station = s.station AND p.id = s.partner_sweep_id ";

db::SweepRow sweep_row(const Row& c) { return db::sweep_from(c); }

// "{1,2,3}": an array parameter ($n::bigint[]).
std::string array_of(const std::vector<std::int64_t>& ids) {
    std::string s = "{";
    for (std::size_t i = 0; i < ids.size(); ++i) s += (i ? "," : "") + num(ids[i]);
    return s + "}";
}

// An estimate from columns 1-11 of the reads below.
db::EstimateRow estimate_from(const Row& c) {
    db::EstimateRow e{c.text(1), c.flag(2), c.opt_real(3), c.opt_real(4), c.text(5), c.opt_real(6), c.opt_real(7)};
    if (!c.null(8)) e.informative = c.flag(8);
    e.flags = c.text(9);
    e.fixture_offset_id = c.opt_i64(10);
    e.fixture_offset_deg = c.opt_real(11);
    return e;
}

// Each sweep's estimates (by lab id), estimators in name order, without result_json.
std::map<std::int64_t, std::vector<db::EstimateRow>> estimates_of(Connection& pg, const std::vector<std::int64_t>& lab_ids,
                                                                  bool with_json) {
    std::map<std::int64_t, std::vector<db::EstimateRow>> out;
    if (lab_ids.empty()) return out;
    static const std::string q[2] = {
        "SELECT s.lab_id, e.estimator, e.ok, e.misalignment_deg, e.uncertainty_deg, '', e.offset_v, e.sensitivity_v_per_g, "
        "e.informative, e.flags, e.fixture_offset_id, e.fixture_offset_deg FROM sweeps s "
        "JOIN estimates e ON e.station = s.station AND e.sweep_id = s.id WHERE s.lab_id = ANY($1::bigint[]) "
        "ORDER BY s.lab_id, e.estimator",
        "SELECT s.lab_id, e.estimator, e.ok, e.misalignment_deg, e.uncertainty_deg, e.result_json, e.offset_v, "
        "e.sensitivity_v_per_g, e.informative, e.flags, e.fixture_offset_id, e.fixture_offset_deg FROM sweeps s "
        "JOIN estimates e ON e.station = s.station AND e.sweep_id = s.id WHERE s.lab_id = ANY($1::bigint[]) "
        "ORDER BY s.lab_id, e.estimator"};
    for (const auto& r : pg.prepared("read the estimates", q[with_json ? 1 : 0], {array_of(lab_ids)}).rows) {
        const Row c{r};
        out[c.i64(0)].push_back(estimate_from(c));
    }
    return out;
}

// A determination as db::determination_from reads it, its ids (its own,
// its sweeps', its run's and the one it supersedes) the lab's; then its
// station, its judged sweep's station id and start, and its sweeps'
// station ids (columns 24-27).
#define TILTBENCH_DETERMINATION_SELECT_OF(SERIAL, LOT, SWEEPS)                                                    \
    "SELECT t.lab_id, t.device_id, t.lot_id, " SERIAL ", " LOT ", t.part_number, t.kind, t.state, t.reason, "         \
    "t.quantity, t.value_deg, t.u_deg, t.expanded_u_deg, t.k, t.limit_deg, t.rule, t.false_accept_probability, "      \
    "t.estimator, " SWEEPS ", s.lab_id, r.lab_id, sup.lab_id, t.detail_json, t.decided_utc, t.station, s.id, "       \
    "s.started_utc, t.sweep_ids "
#define TILTBENCH_SWEEP_LAB_IDS                                                                                      \
    "COALESCE((SELECT string_agg(s2.lab_id::text, ' ' ORDER BY s2.id) FROM sweeps s2 WHERE s2.station = t.station "    \
    "  AND s2.id = ANY (string_to_array(t.sweep_ids, ' ')::bigint[])), '')"
#define TILTBENCH_DETERMINATION_SELECT TILTBENCH_DETERMINATION_SELECT_OF("d.serial", "l.name", TILTBENCH_SWEEP_LAB_IDS)
#define TILTBENCH_DETERMINATION_FROM                                                                                 \
    "FROM determinations t JOIN devices d ON d.station = t.station AND d.id = t.device_id "                          \
    "JOIN lots l ON l.station = t.station AND l.id = t.lot_id "                                                      \
    "JOIN sweeps s ON s.station = t.station AND s.id = t.sweep_id "                                                  \
    "JOIN runs r ON r.station = t.station AND r.id = t.run_id "                                                      \
    "LEFT JOIN determinations sup ON sup.station = t.station AND sup.id = t.supersedes "
constexpr const char* kDeterminationColumns = TILTBENCH_DETERMINATION_SELECT TILTBENCH_DETERMINATION_FROM;
// A lot's members (lab_lot_determination m, the lot's name the parameter
// $1) as kDeterminationColumns reads them, and their sweeps' finish,
// operator, orientation and partner (columns 28-31): the serial and lot
// from m, a single sweep's lab id its own (no devices, lots or second
// sweeps lookup a member).
constexpr const char* kLotMemberColumns =
    TILTBENCH_DETERMINATION_SELECT_OF("m.serial", "m.lot",
                                      "CASE WHEN t.sweep_ids = t.sweep_id::text THEN s.lab_id::text ELSE " TILTBENCH_SWEEP_LAB_IDS " END")
    ", COALESCE(s.finished_utc, ''), r.operator, s.orientation_deg, p.lab_id "
    "FROM lab_lot_determination m JOIN determinations t ON t.station = m.station AND t.id = m.determination_id "
    "JOIN sweeps s ON s.station = t.station AND s.id = t.sweep_id "
    "JOIN runs r ON r.station = t.station AND r.id = t.run_id "
    "LEFT JOIN determinations sup ON sup.station = t.station AND sup.id = t.supersedes "
    "LEFT JOIN sweeps p ON p.station = s.station AND p.id = s.partner_sweep_id ";
// The same, and the lab id of the determination that supersedes it (column 28).
constexpr const char* kDeterminationWithSuccessor =
    TILTBENCH_DETERMINATION_SELECT ", nx.by " TILTBENCH_DETERMINATION_FROM
    "LEFT JOIN LATERAL (SELECT MIN(x.lab_id) AS by FROM determinations x WHERE x.station = t.station AND x.supersedes = t.id) nx "
    "ON true ";
// Sweep s's latest determination that uses it, "lab_id state" (db::determination_ref reads it), NULL for none.
constexpr const char* kSweepDetermination =
    "(SELECT t.lab_id || ' ' || t.state FROM determinations t WHERE t.station = s.station AND t.device_id = s.device_id "
    "  AND s.id = ANY (string_to_array(t.sweep_ids, ' ')::bigint[]) ORDER BY t.lab_id DESC LIMIT 1)";
#undef TILTBENCH_DETERMINATION_SELECT
#undef TILTBENCH_DETERMINATION_SELECT_OF
#undef TILTBENCH_SWEEP_LAB_IDS
#undef TILTBENCH_DETERMINATION_FROM

}  // namespace

// Several statements as of one moment (a read-only repeatable-read
// transaction); inside one already, they join it. Plans::generic: each
// prepared statement is planned once for any parameters, not again on
// every call; for the reads whose plan does not depend on them (a serial's
// or a lot's index lookups): planning took 2.6 ms of a 4.5 ms device
// history at 20 stations x 5,000 runs. The runs list keeps custom plans:
// whether a filter is given changes its best plan. No parallel workers:
// every read here is index lookups, and a lot's 1,002 members read by a
// Gather of two took 63 ms to start against 15 ms alone (bench_central).
// One round trip for the three statements.
template <class F>
void Lab::in_snapshot(const std::string& what, F&& f, Plans plans) {
    if (snapshot_open_) return f();
    pg_.exec(what, plans == Plans::generic ? "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY; "
                                             "SET LOCAL max_parallel_workers_per_gather = 0; "
                                             "SET LOCAL plan_cache_mode = force_generic_plan"
                                           : "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY; "
                                             "SET LOCAL max_parallel_workers_per_gather = 0");
    snapshot_open_ = true;
    try {
        f();
    } catch (...) {
        snapshot_open_ = false;
        if (pg_.ok()) {
            try {
                pg_.exec(what + " (rolling back)", "ROLLBACK");
            } catch (const PgError&) {
            }
        }
        throw;
    }
    snapshot_open_ = false;
    pg_.exec(what, "COMMIT");
}

void Lab::snapshot(const std::string& what, const std::function<void()>& read) { in_snapshot(what, read); }

// ---- runs ---------------------------------------------------------------------------------------

std::vector<db::RunSummary> Lab::runs(const db::RunFilter& f) {
    static const std::string q =
        "SELECT r.lab_id, r.started_utc, r.station, COALESCE(l.name, ''), r.part_number, r.profile, r.operator, r.judged, "
        "x.state, x.orientation FROM runs r LEFT JOIN lots l ON l.station = r.station AND l.id = r.lot_id "
        "CROSS JOIN LATERAL (SELECT " + db::run_state_sql("bool_or(s.status = '%s')") +
        " AS state, MIN(s.orientation_deg) AS orientation "
        "  FROM sweeps s WHERE s.station = r.station AND s.run_id = r.id) x "
        "WHERE ($1::bigint = 0 OR r.lab_id < $1::bigint) AND ($2 = '' OR l.name = $2) AND ($3 = '' OR r.part_number = $3) "
        "AND ($4 = '' OR r.station = $4) "
        "AND ($5 = '' OR EXISTS (SELECT 1 FROM devices d JOIN sweeps s ON s.station = d.station AND s.device_id = d.id "
        "  WHERE d.serial = $5 AND s.station = r.station AND s.run_id = r.id)) "
        "AND ($6 = '' OR r.started_utc >= $6) AND ($7 = '' OR r.started_utc <= $7) AND ($8 = '' OR x.state = $8) "
        "ORDER BY r.lab_id DESC LIMIT $9::bigint";
    std::vector<db::RunSummary> out;
    in_snapshot("list the runs", [&] {
        for (const auto& row : pg_.prepared("list the runs", q,
                                            {num(f.before_id), f.lot, f.part_number, f.station, f.device, f.range.from_utc,
                                             f.range.to_utc, f.state, num(std::max<std::int64_t>(0, f.limit))})
                                   .rows) {
            out.push_back(db::run_summary_from(Row{row}));
        }
        std::vector<std::int64_t> ids;
        std::map<std::int64_t, std::size_t> at;
        for (std::size_t i = 0; i < out.size(); ++i) {
            ids.push_back(out[i].id);
            at[out[i].id] = i;
        }
        if (ids.empty()) return;
        static const std::string members =
            "SELECT s.lab_id, d.serial, s.channel, s.status, v.pass, v.limit_deg, v.estimator, v.misalignment_deg, " +
            std::string(kSweepDetermination) +
            ", r.lab_id FROM runs r JOIN sweeps s ON s.station = r.station AND s.run_id = r.id "
            "JOIN devices d ON d.station = s.station AND d.id = s.device_id "
            "LEFT JOIN verdicts v ON v.station = s.station AND v.sweep_id = s.id "
            "WHERE r.lab_id = ANY($1::bigint[]) ORDER BY s.lab_id";
        for (const auto& row : pg_.prepared("list the runs' sweeps", members, {array_of(ids)}).rows) {
            const Row c{row};
            out[at.at(c.i64(9))].sweeps.push_back(db::run_member_from(c));  // the member's columns, then its run
        }
    }, Plans::custom);
    return out;
}

db::RunRow Lab::run(std::int64_t id) {
    const auto rows = pg_.prepared(
        "read run " + num(id),
        "SELECT r.lab_id, r.station, COALESCE(f.name, ''), COALESCE(l.name, ''), r.part_number, r.operator, r.profile, "
        "r.config_json, r.config_hash, r.software_version, r.git_commit, r.started_utc, r.points_planned, r.judged, "
        "r.inclinometer_model, r.inclinometer_serial, r.inclinometer_calibration_due, r.fixture_model, r.fixture_serial, "
        "r.fixture_calibration_due, r.calibration_override, r.started_by, r.customer, r.received_date, r.item_condition FROM runs r "
        "LEFT JOIN fixtures f ON f.station = r.station AND f.id = r.fixture_id "
        "LEFT JOIN lots l ON l.station = r.station AND l.id = r.lot_id WHERE r.lab_id = $1::bigint",
        {num(id)});
    if (rows.rows.empty()) throw db::NotFound("no run " + num(id) + " in the lab database");
    const Row c{rows.rows.front()};
    return db::RunRow{c.i64(0),  c.text(1),  c.text(2),  c.text(3),  c.text(4),  c.text(5),
                      c.text(6), c.text(7),  c.text(8),  c.text(9),  c.text(10), c.text(11),
                      c.opt_i32(12), c.flag(13), db::Instrument{c.text(14), c.text(15), c.text(16)},
                      db::Instrument{c.text(17), c.text(18), c.text(19)}, c.text(20), c.text(21),
                      db::Receipt{c.text(22), c.text(23), c.text(24)}};
}

db::RunRecord Lab::run_record(std::int64_t id) {
    db::RunRecord out;
    in_snapshot("read run " + num(id), [&] {
        static const std::string q = std::string("SELECT ") + kSweepColumns +
                                     ", v.pass, v.limit_deg, v.estimator, v.misalignment_deg, v.reason, v.rule, "
                                     "v.expanded_uncertainty_deg" + kSweepJoins +
                                     "LEFT JOIN verdicts v ON v.station = s.station AND v.sweep_id = s.id "
                                     "WHERE r.lab_id = $1::bigint ORDER BY s.lab_id";
        std::vector<std::int64_t> ids;
        for (const auto& row : pg_.prepared("read the sweeps of run " + num(id), q, {num(id)}).rows) {
            const Row c{row};
            db::SweepRecord s;
            s.sweep = sweep_row(c);
            constexpr auto v = kSweepColumnCount;
            if (!c.null(v)) s.verdict = db::verdict_from(c, v, true);
            ids.push_back(s.sweep.id);
            out.sweeps.push_back(std::move(s));
        }
        out.run = run(id);  // NotFound: no such run
        auto est = estimates_of(pg_, ids, true);
        for (auto& s : out.sweeps) s.estimates = std::move(est[s.sweep.id]);
        static const std::string d = std::string(kDeterminationColumns) + "WHERE r.lab_id = $1::bigint ORDER BY t.lab_id";
        for (const auto& row : pg_.prepared("read the determinations of run " + num(id), d, {num(id)}).rows)
            out.determinations.push_back(db::determination_from(Row{row}));
    });
    return out;
}

std::vector<db::SweepRow> Lab::sweeps_of_run(std::int64_t id) {
    static const std::string q = std::string("SELECT ") + kSweepColumns + kSweepJoins + "WHERE r.lab_id = $1::bigint ORDER BY s.lab_id";
    std::vector<db::SweepRow> out;
    for (const auto& row : pg_.prepared("read the sweeps of run " + num(id), q, {num(id)}).rows) out.push_back(sweep_row(Row{row}));
    return out;
}

// A sweep's points (by its lab id), in seq order; PointRow::sweep_id the lab id.
std::vector<db::PointRow> Lab::points(std::int64_t lab_sweep_id) {
    std::vector<db::PointRow> out;
    for (const auto& row : pg_.prepared("read the points of sweep " + num(lab_sweep_id),
                                       "SELECT pt.seq, pt.target_deg, pt.angle_deg, pt.angle_std_deg, pt.output_v, pt.output_std_v, "
                                       "pt.samples, pt.time_utc, pt.temperature_c, pt.humidity_pct FROM sweeps s JOIN points pt ON pt.station = s.station "
                                       "AND pt.sweep_id = s.id WHERE s.lab_id = $1::bigint ORDER BY pt.seq",
                                       {num(lab_sweep_id)})
                              .rows) {
        const Row c{row};
        out.push_back({lab_sweep_id, c.i32(0), c.real(1), c.real(2), c.real(3), c.real(4), c.real(5), c.i32(6), c.text(7),
                       c.opt_real(8), c.opt_real(9)});
    }
    return out;
}

db::RunPoints Lab::run_points(std::int64_t id) {
    db::RunPoints out;
    in_snapshot("read the points of run " + num(id), [&] {
        out.sweeps = sweeps_of_run(id);
        out.run = run(id);  // NotFound: no such run
        for (const auto& s : out.sweeps) out.points.push_back(points(s.id));
    });
    return out;
}

db::DeviceSweep Lab::device_sweep(const std::string& serial, std::int64_t lab_sweep_id) {
    db::DeviceSweep out;
    const std::string what = "read the certificate of '" + serial + "'";
    in_snapshot(what, [&] {
        // The device's newest sweep that is the one asked for, or completed.
        static const std::string q = std::string("SELECT ") + kSweepColumns +
                                     ", v.pass, v.limit_deg, v.estimator, v.misalignment_deg, v.reason, v.rule, "
                                     "v.expanded_uncertainty_deg" + kSweepJoins +
                                     "LEFT JOIN verdicts v ON v.station = s.station AND v.sweep_id = s.id "
                                     "WHERE d.serial = $1 AND (CASE WHEN $2::bigint = 0 THEN s.status = 'completed' "
                                     "ELSE s.lab_id = $2::bigint END) ORDER BY s.started_utc DESC, s.lab_id DESC LIMIT 1";
        const auto rows = pg_.prepared(what, q, {serial, num(lab_sweep_id)});
        if (rows.rows.empty())
            throw db::NotFound(lab_sweep_id ? "device '" + serial + "' has no sweep " + num(lab_sweep_id) + " in the lab database"
                                            : "device '" + serial + "' has no completed sweep to certify in the lab database");
        const Row c{rows.rows.front()};
        out.sweep = sweep_row(c);
        if (!c.null(kSweepColumnCount)) out.verdict = db::verdict_from(c, kSweepColumnCount, true);
        out.estimates = std::move(estimates_of(pg_, {out.sweep.id}, true)[out.sweep.id]);
        out.run = run(out.sweep.run_id);
        if (out.sweep.partner_sweep_id) {
            static const std::string p = std::string("SELECT ") + kSweepColumns + kSweepJoins + "WHERE s.lab_id = $1::bigint";
            const auto partner = pg_.prepared(what, p, {num(*out.sweep.partner_sweep_id)});
            if (!partner.rows.empty()) out.partner = sweep_row(Row{partner.rows.front()});
        }
        out.points = points(out.sweep.id);
    });
    return out;
}

// ---- devices --------------------------------------------------------------------------------------

std::vector<db::HistoryEntry> Lab::device_history(const std::string& serial, const db::Page& page) {
    std::vector<db::HistoryEntry> out;
    const std::string what = "read the history of '" + serial + "'";
    in_snapshot(what, [&] {
        if (pg_.prepared(what, "SELECT 1 FROM devices WHERE serial = $1 LIMIT 1", {serial}).rows.empty())
            throw db::NotFound("no device with serial '" + serial + "' in the lab database");
        static const std::string q = std::string("SELECT ") + kSweepLineColumns +
                                     ", v.pass, v.limit_deg, v.estimator, v.misalignment_deg, " + kSweepDetermination +
                                     kSweepJoins + "LEFT JOIN verdicts v ON v.station = s.station AND v.sweep_id = s.id "
                                     "WHERE d.serial = $1 ORDER BY s.started_utc DESC, s.lab_id DESC "
                                     "LIMIT $2::bigint OFFSET $3::bigint";
        std::vector<std::int64_t> ids;
        for (const auto& row : pg_.prepared(what, q,
                                            {serial, num(std::max<std::int64_t>(0, page.limit)),
                                             num(std::max<std::int64_t>(0, page.offset))})
                                   .rows) {
            const Row c{row};
            db::HistoryEntry h;
            h.sweep = db::sweep_line_from(c);
            constexpr auto v = db::kSweepLineColumnCount;
            if (!c.null(v)) h.verdict = db::verdict_from(c, v);
            h.determination = db::determination_ref(c.text(v + 4));
            ids.push_back(h.sweep.id);
            out.push_back(std::move(h));
        }
        auto est = estimates_of(pg_, ids, false);
        for (auto& h : out) h.estimates = std::move(est[h.sweep.id]);
    });
    return out;
}

std::vector<db::DeviceSummary> Lab::devices(const std::string& prefix, const std::string& after, std::int64_t limit) {
    // COLLATE "C": the order and cursor a station's SQLite gives (bytes), whatever the lab database's locale.
    static const std::string q =
        "WITH ser AS (SELECT serial, MIN(created_utc) AS created, "
        "  (array_agg(part_number ORDER BY created_utc DESC, station))[1] AS part FROM devices "
        "  WHERE starts_with(serial, $1) AND serial COLLATE \"C\" > $2 COLLATE \"C\" GROUP BY serial "
        "  ORDER BY serial COLLATE \"C\" LIMIT $3::bigint) "
        "SELECT ser.serial, ser.part, ser.created, "
        "(SELECT COUNT(*) FROM devices d JOIN sweeps s ON s.station = d.station AND s.device_id = d.id WHERE d.serial = ser.serial), "
        "COALESCE(last.started_utc, ''), COALESCE(last.lot, ''), "
        "(SELECT t.state FROM devices d JOIN determinations t ON t.station = d.station AND t.device_id = d.id "
        "  WHERE d.serial = ser.serial ORDER BY t.decided_utc DESC, t.lab_id DESC LIMIT 1) "
        "FROM ser LEFT JOIN LATERAL (SELECT s.started_utc, l.name AS lot FROM devices d "
        "  JOIN sweeps s ON s.station = d.station AND s.device_id = d.id JOIN runs r ON r.station = s.station AND r.id = s.run_id "
        "  LEFT JOIN lots l ON l.station = r.station AND l.id = r.lot_id WHERE d.serial = ser.serial "
        "  ORDER BY s.started_utc DESC, s.lab_id DESC LIMIT 1) last ON true ORDER BY ser.serial COLLATE \"C\"";
    std::vector<db::DeviceSummary> out;
    in_snapshot("list the devices", [&] {
        for (const auto& row : pg_.prepared("list the devices", q, {prefix, after, num(std::max<std::int64_t>(0, limit))}).rows) {
            const Row c{row};
            db::DeviceSummary d{c.text(0), c.text(1), c.text(2), c.i32(3), c.text(4), c.text(5), std::nullopt, std::nullopt};
            if (!c.null(6)) d.set_last(db::determination_state(c.text(6)));
            out.push_back(std::move(d));
        }
    });
    return out;
}

std::vector<db::ReversalResult> Lab::device_reversals(const std::string& serial) {
    std::vector<db::ReversalResult> out;
    const std::string what = "read the reversal results of '" + serial + "'";
    in_snapshot(what, [&] {
        if (pg_.prepared(what, "SELECT 1 FROM devices WHERE serial = $1 LIMIT 1", {serial}).rows.empty())
            throw db::NotFound("no device with serial '" + serial + "' in the lab database");
        for (const auto& row : pg_.prepared(what,
                                            "SELECT s.lab_id, r.lab_id, s.orientation_deg, e.misalignment_deg, e.uncertainty_deg, "
                                            "e.flags, s.started_utc FROM devices d "
                                            "JOIN sweeps s ON s.station = d.station AND s.device_id = d.id "
                                            "JOIN runs r ON r.station = s.station AND r.id = s.run_id "
                                            "JOIN estimates e ON e.station = s.station AND e.sweep_id = s.id "
                                            "WHERE d.serial = $1 AND s.status = 'completed' AND e.estimator = 'reversal' AND e.ok = 1 "
                                            "AND e.misalignment_deg IS NOT NULL AND e.uncertainty_deg IS NOT NULL "
                                            "ORDER BY s.started_utc DESC, s.lab_id DESC",
                                            {serial})
                                   .rows) {
            const Row c{row};
            out.push_back({c.i64(0), c.i64(1), c.i32(2), c.real(3), c.real(4), c.text(5), c.text(6)});
        }
    });
    return out;
}

std::vector<db::Determination> Lab::device_determinations(const std::string& serial, std::int64_t limit) {
    std::vector<db::Determination> out;
    const std::string what = "read the determinations of '" + serial + "'";
    in_snapshot(what, [&] {
        if (pg_.prepared(what, "SELECT 1 FROM devices WHERE serial = $1 LIMIT 1", {serial}).rows.empty())
            throw db::NotFound("no device with serial '" + serial + "' in the lab database");
        static const std::string q = std::string(kDeterminationColumns) +
            "WHERE d.serial = $1 ORDER BY t.decided_utc DESC, t.lab_id DESC LIMIT $2::bigint";
        for (const auto& row : pg_.prepared(what, q, {serial, num(limit)}).rows) {
            auto d = db::determination_from(Row{row});
            out.push_back(std::move(d));
        }
    });
    return out;
}

std::vector<db::Determination> Lab::open_determinations(const std::vector<db::DeterminationState>& states, bool unsigned_only,
                                                         std::int64_t limit) {
    std::string in;  // the states as SQL literals: from the enum, never from a request's text
    for (const auto st : states) in += std::string(in.empty() ? "'" : ", '") + db::to_string(st) + "'";
    std::vector<db::Determination> out;
    if (in.empty()) return out;
    const std::string q = std::string(kDeterminationColumns) + "WHERE t.state IN (" + in + ") " +
                          "AND NOT EXISTS (SELECT 1 FROM determinations x WHERE x.station = t.station AND x.supersedes = t.id) " +
                          (unsigned_only ? "AND NOT EXISTS (SELECT 1 FROM signatures g WHERE g.station = t.station AND "
                                           "g.record_kind = 'determination' AND g.record_key = t.id::text) "
                                         : "") +
                          "ORDER BY t.decided_utc DESC, t.lab_id DESC LIMIT $1::bigint";
    in_snapshot("read the open determinations", [&] {
        for (const auto& row : pg_.prepared("read the open determinations", q, {num(limit)}).rows)
            out.push_back(db::determination_from(Row{row}));
    });
    return out;
}

static const char* kSignatureColumns =
    "SELECT g.id, g.record_kind, g.record_key, g.user_name, g.printed_name, g.role, g.meaning, g.comment, g.signed_utc, "
    "g.record_sha256, g.station FROM signatures g ";

static db::SignatureRow signature_from(const Row& c) {
    return {c.i64(0), c.text(1), c.text(2), c.text(3), c.text(4), c.text(5),
            db::signature_meaning(c.text(6)).value_or(db::SignatureMeaning::reviewed), c.text(7), c.text(8), c.text(9), c.text(10)};
}

// A station's certificate with its determination's lab id and the one that replaces it.
static const char* kCertificateColumns =
    "SELECT c.id, c.number, t.lab_id, COALESCE(c.replaces, ''), "
    "COALESCE((SELECT n.number FROM certificates n WHERE n.replaces = c.number ORDER BY n.issued_utc, n.id LIMIT 1), ''), "
    "c.issued_utc, c.issued_by, c.station FROM certificates c "
    "JOIN determinations t ON t.station = c.station AND t.id = c.determination_id ";

static db::CertificateRow certificate_from(const Row& c) {
    return {c.i64(0), c.text(1), c.i64(2), c.text(3), c.text(4), c.text(5), c.text(6), c.text(7)};
}

std::optional<db::CertificateRow> Lab::certificate(const std::string& number) {
    static const std::string q = std::string(kCertificateColumns) + "WHERE c.number = $1";
    const auto rows = pg_.prepared("read certificate " + number, q, {number});
    if (rows.rows.empty()) return std::nullopt;
    return certificate_from(Row{rows.rows.front()});
}

db::DeterminationRecord Lab::determination_record(std::int64_t lab_id) {
    db::DeterminationRecord out;
    const std::string what = "read determination " + num(lab_id);
    in_snapshot(what, [&] {
        static const std::string q = std::string(kDeterminationWithSuccessor) + "WHERE t.lab_id = $1::bigint";
        const auto rows = pg_.prepared(what, q, {num(lab_id)});
        if (rows.rows.empty()) throw db::NotFound("no determination " + num(lab_id) + " in the lab database");
        const Row c{rows.rows.front()};
        out.determination = db::determination_from(c);
        out.superseded_by = c.opt_i64(28);
        // Its signatures, by the station's own id of it.
        static const std::string sq = std::string(kSignatureColumns) +
                                      "JOIN determinations t ON t.station = g.station AND g.record_key = t.id::text "
                                      "WHERE g.record_kind = 'determination' AND t.lab_id = $1::bigint ORDER BY g.signed_utc, g.id";
        for (const auto& row : pg_.prepared(what + ": its signatures", sq, {num(lab_id)}).rows) out.signatures.push_back(signature_from(Row{row}));
        static const std::string cq = std::string(kCertificateColumns) + "WHERE t.lab_id = $1::bigint";
        const auto cert = pg_.prepared(what + ": its certificate", cq, {num(lab_id)});
        if (!cert.rows.empty()) out.certificate = certificate_from(Row{cert.rows.front()});
    });
    return out;
}

std::vector<db::SignatureRow> Lab::lot_signatures(const std::string& lot) {
    static const std::string q = std::string(kSignatureColumns) +
                                 "WHERE g.record_kind = 'lot' AND g.record_key = $1 ORDER BY g.signed_utc, g.station, g.id";
    std::vector<db::SignatureRow> out;
    for (const auto& row : pg_.prepared("read the signatures of lot '" + lot + "'", q, {lot}).rows) out.push_back(signature_from(Row{row}));
    return out;
}

// ---- lots -------------------------------------------------------------------------------------------

struct Lab::Members : db::LotMembers {};

namespace {

// A lot member from its determination's row (kDeterminationColumns).
db::LotMember member_from(const Row& c, db::Determination d) {
    db::LotMember m;
    m.serial = d.serial;
    m.sweep_id = d.sweep_id;
    m.run_id = d.run_id;
    m.station = c.text(24);
    m.verdict = db::verdict_of(d);
    m.determination = std::move(d);
    return m;
}

// Each serial's determinations in a lot, newest first (decided_utc, then
// arrival): the first is its member; of the rest, a decided one is a retest
// unless a later one of its station uses its sweep again (a pair's first
// half, a review's answer): as the station's lot_members reads it. Fed the
// rows in that order, by serial.
struct Retests {
    std::string serial;
    std::set<std::pair<std::string, std::int64_t>> used;  // (station, sweep id) of the serial's later ones
    // The serial's next row; true when it is its first (its member).
    bool next(const std::string& row_serial, db::DeterminationState state, const std::string& station, std::int64_t station_sweep,
              std::int64_t lab_sweep, const std::string& sweep_ids, db::LotMembers& out) {
        const bool first = row_serial != serial;
        if (first) {
            serial = row_serial;
            used.clear();
        } else if (state != db::DeterminationState::pending && state != db::DeterminationState::review &&
                   !used.count({station, station_sweep})) {
            out.earlier[serial].push_back(lab_sweep);
        }
        for (const auto id : db::ids_of(sweep_ids)) used.insert({station, id});
        return first;
    }
};

// The members' judged sweeps' finish time, operator, orientation and partner.
void read_member_sweeps(Connection& pg, const std::string& what, const std::vector<std::int64_t>& ids,
                        const std::map<std::int64_t, std::size_t>& by_sweep, db::LotMembers& out) {
    for (const auto& row : pg.prepared(what,
                                        "SELECT s.lab_id, COALESCE(s.finished_utc, ''), r.operator, s.orientation_deg, p.lab_id "
                                        "FROM sweeps s JOIN runs r ON r.station = s.station AND r.id = s.run_id "
                                        "LEFT JOIN sweeps p ON p.station = s.station AND p.id = s.partner_sweep_id "
                                        "WHERE s.lab_id = ANY($1::bigint[])",
                                        {array_of(ids)})
                               .rows) {
        const Row c{row};
        auto& m = out.members[by_sweep.at(c.i64(0))];
        m.finished_utc = c.text(1);
        m.operator_name = c.text(2);
        m.orientation_deg = static_cast<int>(c.i64(3));
        m.partner_sweep_id = c.opt_i64(4);
    }
}

}  // namespace

// A whole lot's members are its rows in lab_lot_determination (schema 4:
// each serial's latest determination, the same rule), read with their
// sweeps' finish, operator, orientation and partner in one statement; the
// retests from every determination's few columns (lab_lot_every_determination,
// schema 11). With a date range the
// members are the latest among those in it: every determination read in full.
void Lab::lot_members(const std::string& lot, const db::DateRange& range, Members& out) {
    const std::string what = "read the members of lot '" + lot + "'";
    const auto part = pg_.prepared(what, "SELECT part_number FROM lots WHERE name = $1 ORDER BY station LIMIT 1", {lot});
    if (part.rows.empty()) throw db::NotFound("no lot '" + lot + "' in the lab database");
    out.part_number = part.rows.front().front().value_or("");
    Retests retests;
    const bool whole = range.from_utc.empty() && range.to_utc.empty();
    if (whole) {
        static const std::string members = std::string(kLotMemberColumns) + "WHERE m.lot = $1 ORDER BY m.serial";
        for (const auto& row : pg_.prepared(what, members, {lot}).rows) {
            const Row c{row};
            auto m = member_from(c, db::determination_from(c));
            m.finished_utc = c.text(28);
            m.operator_name = c.text(29);
            m.orientation_deg = static_cast<int>(c.i64(30));
            m.partner_sweep_id = c.opt_i64(31);
            out.members.push_back(std::move(m));
        }
        static const std::string all =
            "SELECT serial, state, sweep_lab_id, station, sweep_id, sweep_ids FROM lab_lot_every_determination "
            "WHERE lot = $1 ORDER BY serial, decided_utc DESC, lab_id DESC";
        for (const auto& row : pg_.prepared(what + ": its retests", all, {lot}).rows) {
            const Row c{row};
            const auto state = db::determination_state(c.text(1)).value_or(db::DeterminationState::no_verdict);  // as determination_from
            retests.next(c.text(0), state, c.text(3), c.i64(4), c.i64(2), c.text(5), out);
        }
    } else {
        static const std::string q = std::string(kDeterminationColumns) +
            "WHERE l.name = $1 AND ($2 = '' OR s.started_utc >= $2) AND ($3 = '' OR s.started_utc <= $3) "
            "ORDER BY d.serial, t.decided_utc DESC, t.lab_id DESC";
        for (const auto& row : pg_.prepared(what, q, {lot, range.from_utc, range.to_utc}).rows) {
            const Row c{row};
            auto d = db::determination_from(c);
            if (retests.next(d.serial, d.state, c.text(24), c.i64(25), d.sweep_id, c.text(27), out))
                out.members.push_back(member_from(c, std::move(d)));
        }
    }
    if (out.members.empty()) return;
    std::vector<std::int64_t> ids;
    std::map<std::int64_t, std::size_t> by_sweep;  // a sweep is one device's: one member at most
    for (std::size_t i = 0; i < out.members.size(); ++i) {
        ids.push_back(out.members[i].sweep_id);
        by_sweep.emplace(out.members[i].sweep_id, i);
    }
    if (!whole) read_member_sweeps(pg_, what, ids, by_sweep, out);
    for (auto& [id, rows] : estimates_of(pg_, ids, false)) out.members[by_sweep.at(id)].estimates = std::move(rows);
}

db::LotStatistics Lab::lot_statistics(const std::string& lot, const std::vector<std::string>& estimators,
                                      const db::DateRange& range, double outlier_z) {
    Members data;
    in_snapshot("statistics of lot '" + lot + "'", [&] { lot_members(lot, range, data); });
    return db::lot_statistics_of(lot, data, estimators, outlier_z);
}

std::vector<db::LotDeviceRow> Lab::lot_devices(const std::string& lot, const std::string& estimator) {
    Members data;
    in_snapshot("export lot '" + lot + "'", [&] { lot_members(lot, {}, data); });
    return db::lot_devices_of(data, estimator);
}

// A lot's figures are the sums of its stations' rows in the lot summary
// (central/migrations/010_lot_summary.sql); with a part asked for, its
// times and part are those of the stations' lots of that part.
std::vector<db::LotSummary> Lab::lots(const db::LotFilter& f) {
    std::vector<db::LotSummary> out;
    in_snapshot("list the lots", [&] {
        static const std::string q =
            "WITH m AS (SELECT s.lot, "
            "  MIN(s.part_number) FILTER (WHERE $1 = '' OR s.part_number = $1) AS part_number, "
            "  MIN(s.created_utc) FILTER (WHERE $1 = '' OR s.part_number = $1) AS created_utc, "
            "  MIN(s.first_run_utc) FILTER (WHERE $1 = '' OR s.part_number = $1) AS first_utc, "
            "  MAX(s.last_run_utc) FILTER (WHERE $1 = '' OR s.part_number = $1) AS last_utc, "
            "  SUM(s.devices) AS devices, SUM(s.sweeps) AS sweeps FROM lab_lot_station s GROUP BY s.lot "
            "  HAVING ($1 = '' OR bool_or(s.part_number = $1))) "
            "SELECT m.lot, m.part_number, m.created_utc, COALESCE(m.first_utc, ''), COALESCE(m.last_utc, ''), m.devices, "
            "COALESCE(j.judged, 0), COALESCE(j.passed, 0), m.sweeps FROM m "
            "LEFT JOIN (SELECT lot, SUM(judged) AS judged, SUM(passed) AS passed FROM lab_lot_tally GROUP BY lot) j "
            "  ON j.lot = m.lot "
            "WHERE ($2 = '' OR m.last_utc >= $2) AND ($3 = '' OR m.first_utc <= $3) "
            "ORDER BY COALESCE(m.last_utc, m.created_utc) DESC, m.lot LIMIT $4::bigint OFFSET $5::bigint";
        for (const auto& row : pg_.prepared("list the lots", q,
                                            {f.part_number, f.range.from_utc, f.range.to_utc,
                                             num(std::max<std::int64_t>(0, f.page.limit)),
                                             num(std::max<std::int64_t>(0, f.page.offset))})
                                   .rows) {
            out.push_back(db::lot_line_from(Row{row}));
        }
    });
    return out;
}

std::vector<db::LotTrend> Lab::part_trend(const std::string& part_number, const db::DateRange& range) {
    std::vector<db::LotTrend> out;
    std::vector<db::LotTally> tallies;
    in_snapshot("the trend of part '" + part_number + "'", [&] {
        // The lots of the part with sweeps, by their first, with their
        // members and the moments of the judged values (exact in NUMERIC):
        //   mean = S/n, sum (x - mean)^2 = Q - S^2/n.
        static const std::string kLots =
            "WITH t AS (SELECT lot, MIN(first_sweep_utc) AS first, MAX(last_sweep_utc) AS last FROM lab_lot_station "
            "  WHERE part_number = $1 AND sweeps > 0 GROUP BY lot "
            "  HAVING ($2 = '' OR MAX(last_sweep_utc) >= $2) AND ($3 = '' OR MIN(first_sweep_utc) <= $3)) ";
        static const std::string lots = kLots +
            ", v AS (SELECT s.lot, SUM(s.devices) AS devices, SUM(s.valued) AS n, SUM(s.sum_deg) AS sum, SUM(s.sumsq_deg) AS sumsq "
            "  FROM lab_lot_station s JOIN t ON t.lot = s.lot GROUP BY s.lot) "
            "SELECT t.lot, t.first, t.last, v.devices, v.n, CASE WHEN v.n > 0 THEN (v.sum / v.n)::float8 ELSE 0 END, "
            "CASE WHEN v.n > 0 THEN (v.sumsq - v.sum * v.sum / v.n)::float8 ELSE 0 END FROM t JOIN v ON v.lot = t.lot "
            "ORDER BY t.first, t.lot";
        static const std::string judging = kLots +
            "SELECT g.lot, g.estimator, g.quantity, g.limit_deg, SUM(g.judged), SUM(g.passed) FROM lab_lot_tally g "
            "JOIN t ON t.lot = g.lot GROUP BY g.lot, g.estimator, g.quantity, g.limit_deg HAVING SUM(g.judged) > 0";
        std::map<std::string, std::size_t> by_lot;
        for (const auto& row : pg_.prepared("list the lots of part '" + part_number + "'", lots,
                                            {part_number, range.from_utc, range.to_utc})
                                   .rows) {
            const Row c{row};
            db::LotTrend t;
            t.lot = c.text(0);
            t.first_utc = c.text(1);
            t.last_utc = c.text(2);
            db::LotTally tally;
            tally.devices = c.i32(3);
            tally.valued = c.i32(4);
            tally.mean_deg = c.real(5);
            tally.ss_deg2 = c.real(6);
            by_lot[t.lot] = out.size();
            out.push_back(std::move(t));
            tallies.push_back(std::move(tally));
        }
        if (out.empty()) return;
        for (const auto& row : pg_.prepared("count the lots of part '" + part_number + "'",
                                            judging, {part_number, range.from_utc, range.to_utc})
                                   .rows) {
            const Row c{row};
            tallies[by_lot.at(c.text(0))].judging.push_back(
                {c.text(1), db::quantity(c.text(2)).value_or(db::Quantity::E), c.real(3), c.i32(4), c.i32(5)});
        }
    });
    for (std::size_t i = 0; i < out.size(); ++i) db::trend_of(out[i], tallies[i]);
    return out;
}

// ---- the audit log ---------------------------------------------------------------------------------

std::vector<db::AuditEntry> Lab::audit(const db::AuditFilter& f) {
    static const std::string q =
        "SELECT a.lab_id, a.time_utc, a.client, a.action, r.lab_id, a.outcome, a.status, a.reason, a.detail_json, a.station, a.user_name "
        "FROM audit a LEFT JOIN runs r ON r.station = a.station AND r.id = a.run_id "
        "WHERE ($1::bigint = 0 OR a.lab_id < $1::bigint) AND ($2 = '' OR a.time_utc >= $2) AND ($3 = '' OR a.time_utc <= $3) "
        "AND ($4::bigint IS NULL OR r.lab_id = $4::bigint) ORDER BY a.lab_id DESC LIMIT $5::bigint";
    std::vector<db::AuditEntry> out;
    for (const auto& row : pg_.prepared("read the audit log", q,
                                        {num(f.before_id), f.range.from_utc, f.range.to_utc,
                                         f.run_id ? std::optional<std::string>(num(*f.run_id)) : std::nullopt,
                                         num(std::max<std::int64_t>(0, f.limit))})
                               .rows) {
        const Row c{row};
        out.push_back({c.i64(0), c.text(1), c.text(2), c.text(3), c.opt_i64(4), c.text(5), c.i32(6), c.text(7), c.text(8),
                       c.text(9), c.text(10)});
    }
    return out;
}

std::vector<Lab::StationSeen> Lab::stations() {
    std::vector<StationSeen> out;
    for (const auto& row : pg_.prepared("list the stations",
                                        "SELECT sd.station, sd.first_seen_utc, COALESCE(MAX(r.started_utc), ''), COUNT(r.id) "
                                        "FROM station_databases sd LEFT JOIN runs r ON r.station = sd.station "
                                        "GROUP BY sd.station, sd.first_seen_utc ORDER BY sd.station")
                               .rows) {
        const Row c{row};
        out.push_back({c.text(0), c.text(1), c.text(2), c.i64(3)});
    }
    return out;
}

}  // namespace tiltbench::central
