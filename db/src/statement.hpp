// The store's one statement sequence: prepare (cached for the Store's life),
// bind the arguments to ?1, ?2, ... in order, step, read typed columns, and
// on any failure a StoreError that names what was being done. Internal to
// db/src (store.cpp: the run lifecycle, queries.cpp: the reads).
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <optional>
#include <string>

#include "tiltbench/db/row_readers.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::db::sql {

// Resets a statement when the scope ends, whatever happened.
struct Reset {
    sqlite3_stmt* s;
    ~Reset() {
        sqlite3_reset(s);
        sqlite3_clear_bindings(s);
    }
};

inline void bind(sqlite3_stmt* s, int i, const std::string& v) {
    sqlite3_bind_text(s, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
}
inline void bind(sqlite3_stmt* s, int i, const char* v) { sqlite3_bind_text(s, i, v, -1, SQLITE_TRANSIENT); }
inline void bind(sqlite3_stmt* s, int i, std::int64_t v) { sqlite3_bind_int64(s, i, v); }
inline void bind(sqlite3_stmt* s, int i, int v) { sqlite3_bind_int(s, i, v); }
inline void bind(sqlite3_stmt* s, int i, bool v) { sqlite3_bind_int(s, i, v ? 1 : 0); }
inline void bind(sqlite3_stmt* s, int i, double v) { sqlite3_bind_double(s, i, v); }
template <class T>
void bind(sqlite3_stmt* s, int i, const std::optional<T>& v) {
    if (v) bind(s, i, *v);
    else sqlite3_bind_null(s, i);
}

// One result row, read by column index.
class Row {
public:
    explicit Row(sqlite3_stmt* s) : s_(s) {}
    bool null(int c) const { return sqlite3_column_type(s_, c) == SQLITE_NULL; }
    std::string text(int c) const {
        const auto* p = sqlite3_column_text(s_, c);
        return p ? std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(s_, c))) : "";
    }
    std::int64_t i64(int c) const { return sqlite3_column_int64(s_, c); }
    int i32(int c) const { return sqlite3_column_int(s_, c); }
    bool flag(int c) const { return sqlite3_column_int(s_, c) != 0; }
    double real(int c) const { return sqlite3_column_double(s_, c); }
    std::optional<double> opt_real(int c) const { return null(c) ? std::nullopt : std::optional<double>(real(c)); }
    std::optional<std::int64_t> opt_i64(int c) const { return null(c) ? std::nullopt : std::optional<std::int64_t>(i64(c)); }
    std::optional<int> opt_i32(int c) const { return null(c) ? std::nullopt : std::optional<int>(i32(c)); }
    sqlite3_stmt* stmt() const { return s_; }

private:
    sqlite3_stmt* s_;
};

}  // namespace tiltbench::db::sql

namespace tiltbench::db {

template <class... A>
int Store::execute(const char* sql, const std::string& what, const A&... args) {
    auto* st = prepare(sql);
    sql::Reset r{st};
    int i = 1;
    (sql::bind(st, i++, args), ...);
    if (const int rc = sqlite3_step(st); rc != SQLITE_DONE) fail(what, rc);
    const int changed = sqlite3_changes(db_);
    if (chained_ && !sealing_ && changed > 0 && !in_transaction()) {  // a write outside a transaction: its rows chained now
        const auto rowid = sqlite3_last_insert_rowid(db_);  // the caller's to read, not the chain's
        seal_after_autocommit();
        sqlite3_set_last_insert_rowid(db_, rowid);
    }
    return changed;
}

template <class F, class... A>
void Store::each(const char* sql, const std::string& what, F&& row, const A&... args) {
    auto* st = prepare(sql);
    sql::Reset r{st};
    int i = 1;
    (sql::bind(st, i++, args), ...);
    const sql::Row view(st);
    for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc != SQLITE_ROW) fail(what, rc);
        row(view);
    }
}

template <class F, class... A>
bool Store::first(const char* sql, const std::string& what, F&& row, const A&... args) {
    auto* st = prepare(sql);
    sql::Reset r{st};
    int i = 1;
    (sql::bind(st, i++, args), ...);
    const int rc = sqlite3_step(st);
    if (rc == SQLITE_DONE) return false;
    if (rc != SQLITE_ROW) fail(what, rc);
    row(sql::Row(st));
    return true;
}

// The columns every sweep query reads (sweep_row), and the joins they come
// from; a sweep's record alone (sweep_line_from), without its per-row
// count of points and look for estimates.
#define TILTBENCH_SWEEP_LINE_COLUMNS                                                                                     \
    "s.id, s.run_id, s.device_id, d.serial, s.channel, s.status, s.reason, s.started_utc, COALESCE(s.finished_utc, ''), " \
    "s.orientation_deg, s.partner_sweep_id, st.name, r.operator, r.profile, r.config_hash, r.software_version, "           \
    "r.git_commit, COALESCE(l.name, ''), r.part_number, r.judged, r.points_planned"
inline constexpr const char* kSweepLineColumns = TILTBENCH_SWEEP_LINE_COLUMNS;
inline constexpr const char* kSweepColumns =
    TILTBENCH_SWEEP_LINE_COLUMNS
    ", (SELECT COUNT(*) FROM points p WHERE p.sweep_id = s.id), EXISTS (SELECT 1 FROM estimates e WHERE e.sweep_id = s.id)";
#undef TILTBENCH_SWEEP_LINE_COLUMNS
inline constexpr const char* kSweepJoins =
    " FROM sweeps s JOIN devices d ON d.id = s.device_id JOIN runs r ON r.id = s.run_id "
    "JOIN stations st ON st.id = r.station_id LEFT JOIN lots l ON l.id = r.lot_id ";

inline SweepRow sweep_row(const sql::Row& c) { return sweep_from(c); }

inline constexpr const char* kDeterminationColumns =
    "SELECT t.id, t.device_id, t.lot_id, d.serial, l.name, t.part_number, t.kind, t.state, t.reason, t.quantity, "
    "t.value_deg, t.u_deg, t.expanded_u_deg, t.k, t.limit_deg, t.rule, t.false_accept_probability, t.estimator, "
    "t.sweep_ids, t.sweep_id, t.run_id, t.supersedes, t.detail_json, t.decided_utc "
    "FROM determinations t JOIN devices d ON d.id = t.device_id JOIN lots l ON l.id = t.lot_id ";

inline Determination determination_row(const sql::Row& c) { return determination_from(c); }

}  // namespace tiltbench::db
