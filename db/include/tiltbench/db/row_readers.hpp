// The records' rows from one row of a query, through any row reader with
// text/i64/i32/flag/real/opt_* by column: the station's SQLite reads
// (db/src/statement.hpp) and the lab database's (central/src/lab.cpp, its
// ids the lab's) share these, so a column read one way is read one way.
#pragma once

#include <cstddef>

#include "tiltbench/db/determination_row.hpp"
#include "tiltbench/db/rows.hpp"

namespace tiltbench::db {

// A sweep from the 23 columns of kSweepColumns (either dialect's): id,
// run_id, device_id, serial, channel, status, reason, started_utc,
// finished_utc, orientation_deg, partner_sweep_id, station, operator,
// profile, config_hash, software_version, git_commit, lot, part_number,
// judged, points_planned, points, analysed.
inline constexpr std::size_t kSweepColumnCount = 23;
inline constexpr std::size_t kSweepLineColumnCount = 21;  // the same without points and analysed

template <class Row>
SweepLine sweep_line_from(const Row& c) {
    SweepLine w;
    w.id = c.i64(0);
    w.run_id = c.i64(1);
    w.device_id = c.i64(2);
    w.serial = c.text(3);
    w.channel = c.text(4);
    w.status = sweep_status(c.text(5)).value_or(SweepStatus::failed);  // the CHECK constraint allows no other word
    w.reason = c.text(6);
    w.started_utc = c.text(7);
    w.finished_utc = c.text(8);
    w.orientation_deg = c.i32(9);
    w.partner_sweep_id = c.opt_i64(10);
    w.station = c.text(11);
    w.operator_name = c.text(12);
    w.profile = c.text(13);
    w.config_hash = c.text(14);
    w.software_version = c.text(15);
    w.git_commit = c.text(16);
    w.lot = c.text(17);
    w.part_number = c.text(18);
    w.judged = c.flag(19);
    w.points_planned = c.opt_i32(20);
    return w;
}

template <class Row>
SweepRow sweep_from(const Row& c) {
    SweepRow w;
    static_cast<SweepLine&>(w) = sweep_line_from(c);
    w.points = c.i32(21);
    w.analysed = c.flag(22);
    return w;
}

// A verdict from columns k.. : pass, limit_deg, estimator, misalignment_deg
// (a list's); with `full`, then reason, rule, expanded_uncertainty_deg.
template <class Row>
Verdict verdict_from(const Row& c, std::size_t k, bool full = false) {
    if (!full) return Verdict{c.flag(k), c.real(k + 1), c.text(k + 2), c.opt_real(k + 3)};
    return Verdict{c.flag(k), c.real(k + 1), c.text(k + 2), c.opt_real(k + 3), c.text(k + 4), c.text(k + 5), c.opt_real(k + 6)};
}

// A run of the runs list from its 10 columns: id, started_utc, station,
// lot, part_number, profile, operator, judged, state, orientation_deg.
template <class Row>
RunSummary run_summary_from(const Row& c) {
    RunSummary r;
    r.id = c.i64(0);
    r.started_utc = c.text(1);
    r.station = c.text(2);
    r.lot = c.text(3);
    r.part_number = c.text(4);
    r.profile = c.text(5);
    r.operator_name = c.text(6);
    r.judged = c.flag(7);
    r.state = c.text(8);
    r.orientation_deg = c.i32(9);
    return r;
}

// A member of a run in the runs list from columns sweep id, serial,
// channel, status, then the verdict (verdict_from) at 4 and the
// determination reference (determination_ref) at 8.
template <class Row>
RunSummary::Member run_member_from(const Row& c) {
    RunSummary::Member m{c.i64(0), c.text(1), c.text(2), sweep_status(c.text(3)).value_or(SweepStatus::failed),
                         std::nullopt, std::nullopt};
    if (!c.null(4)) m.verdict = verdict_from(c, 4);
    m.determination = determination_ref(c.text(8));
    return m;
}

// A lot of the lots list from columns k..: name, part_number, created_utc,
// first_utc, last_utc (its counts are read after).
template <class Row>
LotSummary lot_summary_from(const Row& c, std::size_t k) {
    LotSummary l;
    l.name = c.text(k);
    l.part_number = c.text(k + 1);
    l.created_utc = c.text(k + 2);
    l.first_utc = c.text(k + 3);
    l.last_utc = c.text(k + 4);
    return l;
}

// A lots list row from the lot summary (both services' lots() read these
// columns): name, part_number, created_utc, first_utc, last_utc, devices,
// judged, passed, sweeps.
template <class Row>
LotSummary lot_line_from(const Row& c) {
    auto l = lot_summary_from(c, 0);
    l.devices = c.i32(5);
    l.judged = c.i32(6);
    l.passed = c.i32(7);
    l.sweeps = c.i32(8);
    if (l.judged > 0) l.yield = static_cast<double>(l.passed) / l.judged;
    return l;
}

}  // namespace tiltbench::db
