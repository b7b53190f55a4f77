// The store: the connection, migrations, and the run lifecycle (stations
// to verdicts). The reads are in queries.cpp; both use statement.hpp.
#include "tiltbench/db/store.hpp"
#include "tiltbench/db/text.hpp"

#include <sqlite3.h>
#include <sys/statvfs.h>

#include "statement.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <filesystem>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <unordered_map>

namespace tiltbench::db {

// The migrations, generated from db/migrations/*.sql (migrations.cpp).
extern const char* const kMigrations[];
extern const int kMigrationCount;

namespace {

using sql::Reset;
using sql::bind;

// Names, serials, notes: the one text rule (db/text.hpp), 1 to kMaxTextBytes
// bytes. Quotes, semicolons and any script are fine: they are bound, never
// spliced. A name (TextKind::name) is also part of its record's address.
void check_text(const std::string& what, const std::string& v, bool allow_empty = false, TextKind kind = TextKind::text,
                std::size_t max_bytes = kMaxTextBytes) {
    if (v.empty() && !allow_empty) throw StoreError(what + " is empty");
    if (v.size() > max_bytes)
        throw StoreError(what + " is " + std::to_string(v.size()) + " bytes long; at most " + std::to_string(max_bytes));
    if (const auto problem = text_problem(v, kind)) throw StoreError(what + " " + *problem);
}

void check_finite(const std::string& what, double v) {
    if (!std::isfinite(v)) throw StoreError(what + " is not a finite number");
}

std::string when(const std::string& utc) { return utc.empty() ? utc_now() : utc; }

// Under this much room beside the file an I/O error is taken for a full disk
// (SQLite writes its -shm, 32 KiB, and -wal there before it reads a page).
constexpr unsigned long long kLowRoomBytes = 1 << 20;

// A refusal of the storage, with the disk's room when that is the cause:
// "...: disk I/O error; disk full: 0 bytes free on /var/lib/tiltbench ...".
StoreError refusal(sqlite3* db, const std::string& what, const std::string& msg, int code, const std::string& path) {
    const int primary = code & 0xFF;
    if (primary != SQLITE_FULL && primary != SQLITE_IOERR && primary != SQLITE_CANTOPEN) return StoreError(what + ": " + msg, code);
    const char* file = db ? sqlite3_db_filename(db, "main") : nullptr;
    const std::filesystem::path where = std::filesystem::path(file && *file ? file : path).parent_path();
    const std::string dir = where.empty() ? "." : where.string();
    struct statvfs fs {};
    const bool known = ::statvfs(dir.c_str(), &fs) == 0;
    const unsigned long long room = known ? static_cast<unsigned long long>(fs.f_bavail) * fs.f_frsize : 0;
    const int sys = db ? sqlite3_system_errno(db) : 0;
    const bool low = known && (room < kLowRoomBytes || sys == ENOSPC || sys == EDQUOT);
    const bool full = primary == SQLITE_FULL || low;  // a full max_page_count too, with room on the disk
    if (!low) return StoreError(what + ": " + msg, code, full);
    return StoreError(what + ": " + msg + "; disk full: " + std::to_string(room) + " bytes free on " + dir +
                          " (SQLite needs room beside the file for its write-ahead log): free some space there",
                      code, true);
}

}  // namespace

bool StoreError::is_storage_fault() const {
    switch (code_ & 0xFF) {  // the primary result code
        case SQLITE_BUSY: case SQLITE_LOCKED: case SQLITE_NOMEM: case SQLITE_READONLY: case SQLITE_IOERR:
        case SQLITE_CORRUPT: case SQLITE_FULL: case SQLITE_CANTOPEN: case SQLITE_PROTOCOL: case SQLITE_NOTADB:
            return true;
        default:
            return false;
    }
}

const char* to_string(SweepStatus s) {
    switch (s) {
        case SweepStatus::running: return "running";
        case SweepStatus::completed: return "completed";
        case SweepStatus::aborted: return "aborted";
        case SweepStatus::failed: return "failed";
        case SweepStatus::interrupted: return "interrupted";
    }
    return "?";
}

std::optional<SweepStatus> sweep_status(std::string_view t) {
    for (auto s : {SweepStatus::running, SweepStatus::completed, SweepStatus::aborted, SweepStatus::failed, SweepStatus::interrupted})
        if (t == to_string(s)) return s;
    return std::nullopt;
}

std::string utc_at(double unix_s) {
    const long long us = std::llround(unix_s * 1e6);  // to the microsecond, then truncated to the millisecond
    const auto whole = static_cast<std::time_t>(us / 1000000);
    const int ms = static_cast<int>((us % 1000000) / 1000);
    std::tm tm{};
    gmtime_r(&whole, &tm);
    char buf[80];
    std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                  tm.tm_hour, tm.tm_min, tm.tm_sec, ms);
    return buf;
}

std::optional<double> unix_of(const std::string& utc) {
    int y = 0, mo = 0, d = 0, h = 0, mi = 0, sec = 0, used = 0;
    if (std::sscanf(utc.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%n", &y, &mo, &d, &h, &mi, &sec, &used) != 6) return std::nullopt;
    double frac = 0;
    if (utc.size() > static_cast<std::size_t>(used) && utc[static_cast<std::size_t>(used)] == '.') {
        double scale = 0.1;
        for (std::size_t i = static_cast<std::size_t>(used) + 1; i < utc.size() && std::isdigit(static_cast<unsigned char>(utc[i])); ++i, scale /= 10)
            frac += (utc[i] - '0') * scale;
    }
    std::tm tm{};
    tm.tm_year = y - 1900;
    tm.tm_mon = mo - 1;
    tm.tm_mday = d;
    tm.tm_hour = h;
    tm.tm_min = mi;
    tm.tm_sec = sec;
    return static_cast<double>(timegm(&tm)) + frac;
}

std::string utc_now() {
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
    return utc_at(static_cast<double>(ms) / 1000.0);
}

std::string text_hash(const std::string& text) {
    std::uint64_t h = 14695981039346656037ull;  // FNV-1a 64
    for (unsigned char c : text) {
        h ^= c;
        h *= 1099511628211ull;
    }
    char buf[32];
    std::snprintf(buf, sizeof buf, "fnv1a64:%016llx", static_cast<unsigned long long>(h));
    return buf;
}

// ---- connection ----------------------------------------------------------------

Store Store::open(const std::string& path, const OpenOptions& o) {
    // No count of SQLite's memory in use: it takes one lock for the whole
    // process on every allocation, which readers on several threads fight over.
    static const bool unconfigured = sqlite3_config(SQLITE_CONFIG_MEMSTATUS, 0) == SQLITE_OK || true;
    (void)unconfigured;
    Store s;
    int flags = o.read_only ? SQLITE_OPEN_READONLY : (SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
    if (o.one_thread) flags |= SQLITE_OPEN_NOMUTEX;
    const int rc = sqlite3_open_v2(path.c_str(), &s.db_, flags, nullptr);
    if (rc != SQLITE_OK) {
        const std::string msg = s.db_ ? sqlite3_errmsg(s.db_) : sqlite3_errstr(rc);
        throw refusal(s.db_, "open database " + path, msg, s.db_ ? sqlite3_extended_errcode(s.db_) : rc, path);
    }
    sqlite3_extended_result_codes(s.db_, 1);
    sqlite3_busy_timeout(s.db_, o.busy_timeout_ms);
    if (o.check) {
        // Before anything is written: a damaged file is left as it was.
        const std::string found = s.integrity_check(false);
        if (found != "ok")
            throw Damaged("database " + path + " is damaged (" + found.substr(0, 600) +
                              "); nothing was written to it. Keep a copy of the file, then restore the last backup, "
                              "or recover what it holds with: sqlite3 " + path + " .recover | sqlite3 " + path +
                              ".recovered; tiltbenchd --check-db runs the full check",
                          SQLITE_CORRUPT);
    }
    s.exec("PRAGMA foreign_keys = ON", "enable foreign keys on " + path);
    if (!o.read_only) {
        s.exec("PRAGMA journal_mode = WAL", "switch " + path + " to WAL");
        // FULL: a commit is on disk when it returns (power loss included).
        s.exec(!o.durable ? "PRAGMA synchronous = OFF" : o.fsync_each_commit ? "PRAGMA synchronous = FULL" : "PRAGMA synchronous = NORMAL",
               "set synchronous on " + path);
    }
    const int version = s.schema_version();
    if (version > kLatestSchema)
        throw StoreError("database " + path + " has schema " + std::to_string(version) + ", newer than this software (" +
                         std::to_string(kLatestSchema) + "): upgrade tiltbench");
    if (o.read_only) {
        if (version < o.schema_version)
            throw StoreError("database " + path + " has schema " + std::to_string(version) + " and is read-only: cannot migrate");
        return s;
    }
    s.migrate(std::min(o.schema_version, kLatestSchema));
    s.chained_ = s.schema_version() >= 11;
    s.seal_after_autocommit();  // what a migration queued, and rows another connection wrote
    if (!o.mark_interrupted) return s;
    // Sweeps the service was running when it stopped.
    auto* st = s.prepare(
        "UPDATE sweeps SET status = 'interrupted', reason = 'the service stopped during the sweep' "
        "WHERE status = 'running' RETURNING id");
    Reset r{st};
    for (int rc2; (rc2 = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc2 != SQLITE_ROW) s.fail("mark running sweeps interrupted in " + path, rc2);
        s.interrupted_.push_back(sqlite3_column_int64(st, 0));
    }
    s.seal_after_autocommit();
    return s;
}

Store::Store(Store&& o) noexcept
    : db_(o.db_), cache_(std::move(o.cache_)), interrupted_(std::move(o.interrupted_)), chained_(o.chained_) {
    o.db_ = nullptr;
    o.cache_.clear();
}

Store& Store::operator=(Store&& o) noexcept {
    std::swap(db_, o.db_);
    std::swap(cache_, o.cache_);
    std::swap(interrupted_, o.interrupted_);
    std::swap(chained_, o.chained_);
    return *this;
}

Store::~Store() {
    for (auto& [sql, st] : cache_) sqlite3_finalize(st);
    cache_.clear();
    if (db_) sqlite3_close_v2(db_);
    db_ = nullptr;
}

void Store::fail(const std::string& what, int rc) {
    const int code = db_ ? sqlite3_extended_errcode(db_) : rc;
    const std::string msg = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
    throw refusal(db_, what, msg, code, "");
}

sqlite3_stmt* Store::prepare(const char* sql) {
    auto it = cache_.find(sql);
    if (it != cache_.end()) return it->second;
    sqlite3_stmt* st = nullptr;
    const int rc = sqlite3_prepare_v3(db_, sql, -1, SQLITE_PREPARE_PERSISTENT, &st, nullptr);
    if (rc != SQLITE_OK) fail(std::string("prepare ") + sql, rc);
    cache_.emplace(sql, st);
    return st;
}

void Store::exec(const char* sql, const std::string& what) {
    char* err = nullptr;
    const int rc = sqlite3_exec(db_, sql, nullptr, nullptr, &err);
    if (rc != SQLITE_OK) {
        const std::string msg = err ? err : sqlite3_errstr(rc);
        sqlite3_free(err);
        throw refusal(db_, what, msg, sqlite3_extended_errcode(db_), "");
    }
}

void Store::begin(const std::string& what) { exec("BEGIN IMMEDIATE", what + " (begin)"); }
void Store::begin_read(const std::string& what) { exec("BEGIN", what + " (begin)"); }
bool Store::in_transaction() const { return sqlite3_get_autocommit(db_) == 0; }
void Store::commit(const std::string& what) {
    // A read transaction seals nothing: the rows another connection left to
    // chain (committed by an autocommit statement, sealed by its next
    // transaction) are that one's, and a write here would be refused
    // (SQLITE_BUSY: a read snapshot cannot become a write).
    if (sqlite3_txn_state(db_, "main") != SQLITE_TXN_WRITE) {
        exec("COMMIT", what + " (commit)");
        return;
    }
    try {
        seal_chain();  // the rows this transaction wrote, chained in it
    } catch (const StoreError& e) {  // what the caller was doing, and then the chain's step
        rollback();
        throw StoreError(what + ": " + e.what(), e.sqlite_code(), e.disk_full());
    } catch (...) {
        rollback();
        throw;
    }
    exec("COMMIT", what + " (commit)");
}
void Store::rollback() {
    if (!sqlite3_get_autocommit(db_)) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
}

std::int64_t Store::data_version() {
    auto* st = prepare("PRAGMA data_version");
    Reset r{st};
    if (const int rc = sqlite3_step(st); rc != SQLITE_ROW) fail("read the data version", rc);
    return sqlite3_column_int64(st, 0);
}

int Store::schema_version() const {
    sqlite3_stmt* st = nullptr;
    sqlite3_prepare_v2(db_, "PRAGMA user_version", -1, &st, nullptr);
    int v = 0;
    if (st && sqlite3_step(st) == SQLITE_ROW) v = sqlite3_column_int(st, 0);
    sqlite3_finalize(st);
    return v;
}

void Store::migrate(int target) {
    for (int v = schema_version(); v < target && v < kMigrationCount; ++v) {
        const std::string what = "migrate the schema from version " + std::to_string(v) + " to " + std::to_string(v + 1);
        transaction(what, [&] {
            exec(kMigrations[v], what);
            const std::string pragma = "PRAGMA user_version = " + std::to_string(v + 1);
            exec(pragma.c_str(), what);
        });
    }
}

std::vector<std::string> Store::text_rule_findings() {
    // The statements are cached by their text's address (prepare): literals, one a column.
    struct Column {
        const char* name;
        const char* sql;
        TextKind kind;
    };
    static constexpr Column kColumns[] = {
        {"stations.name", "SELECT id, name FROM stations ORDER BY id", TextKind::name},
        {"fixtures.name", "SELECT id, name FROM fixtures ORDER BY id", TextKind::name},
        {"lots.name", "SELECT id, name FROM lots ORDER BY id", TextKind::name},
        {"lots.part_number", "SELECT id, part_number FROM lots ORDER BY id", TextKind::name},
        {"devices.serial", "SELECT id, serial FROM devices ORDER BY id", TextKind::name},
        {"devices.part_number", "SELECT id, part_number FROM devices ORDER BY id", TextKind::name},
        {"devices.notes", "SELECT id, notes FROM devices ORDER BY id", TextKind::text},
        {"runs.operator", "SELECT id, operator FROM runs ORDER BY id", TextKind::text},
        {"runs.part_number", "SELECT id, part_number FROM runs ORDER BY id", TextKind::name},
        {"runs.calibration_override", "SELECT id, calibration_override FROM runs ORDER BY id", TextKind::text},
        {"sweeps.channel", "SELECT id, channel FROM sweeps ORDER BY id", TextKind::name},
    };
    // A value as a JSON string would show it: every character the rule refuses is visible as \uXXXX.
    const auto shown = [](const std::string& v) {
        std::string out = "\"";
        for (unsigned char c : v) {
            char buf[8];
            if (c < 0x20 || c == 0x7F || c == '"' || c == '\\') {
                std::snprintf(buf, sizeof buf, "\\u%04X", c);
                out += buf;
            } else {
                out += static_cast<char>(c);
            }
        }
        return out + "\"";
    };
    std::vector<std::string> found;
    for (const auto& c : kColumns) {
        each(c.sql, std::string("check the text of ") + c.name, [&](const sql::Row& r) {
            const std::string v = r.text(1);
            if (const auto problem = text_problem(v, c.kind))
                found.push_back(std::string(c.name) + " of row " + std::to_string(r.i64(0)) + " (" + shown(v) + "): " + *problem);
        });
    }
    return found;
}

std::string Store::integrity_check(bool full) {
    const char* sql = full ? "PRAGMA integrity_check" : "PRAGMA quick_check";
    sqlite3_stmt* st = nullptr;
    if (const int rc = sqlite3_prepare_v2(db_, sql, -1, &st, nullptr); rc != SQLITE_OK) {
        sqlite3_finalize(st);
        const int primary = sqlite3_extended_errcode(db_) & 0xFF;
        if (primary == SQLITE_CORRUPT || primary == SQLITE_NOTADB) return sqlite3_errmsg(db_);
        fail(std::string("check the database (") + sql + ")", rc);
    }
    std::string out;
    int rc;
    while ((rc = sqlite3_step(st)) == SQLITE_ROW) out += (out.empty() ? "" : "; ") + sql::Row(st).text(0);
    sqlite3_finalize(st);
    if (rc != SQLITE_DONE) {
        // So damaged that the check itself stops: that is its finding.
        const int primary = sqlite3_extended_errcode(db_) & 0xFF;
        if (primary == SQLITE_CORRUPT || primary == SQLITE_NOTADB) return (out.empty() ? "" : out + "; ") + sqlite3_errmsg(db_);
        fail(std::string("check the database (") + sql + ")", rc);
    }
    return out;
}

void Store::set_max_page_count(int pages) {
    const std::string sql = "PRAGMA max_page_count = " + std::to_string(pages);
    exec(sql.c_str(), "set max_page_count");
}

// ---- stations, fixtures, lots, devices -------------------------------------------------

namespace {
// A calendar date as YYYY-MM-DD (calibration due dates), or empty.
void check_date(const std::string& what, const std::string& v) {
    if (v.empty()) return;
    const bool shape = v.size() == 10 && v[4] == '-' && v[7] == '-' &&
                       std::all_of(v.begin(), v.end(), [](char c) { return (c >= '0' && c <= '9') || c == '-'; });
    const int month = shape ? std::stoi(v.substr(5, 2)) : 0, day = shape ? std::stoi(v.substr(8, 2)) : 0;
    if (!shape || month < 1 || month > 12 || day < 1 || day > 31)
        throw StoreError(what + " '" + v.substr(0, 40) + "' is not a date (YYYY-MM-DD)");
}
}  // namespace

// INSERT ... ON CONFLICT DO NOTHING, then the id by its key.
std::int64_t Store::ensure_station(const std::string& name) {
    check_text("station name", name, false, TextKind::name);
    const std::string what = "add station '" + name + "'";
    execute("INSERT INTO stations(name, created_utc) VALUES (?1, ?2) ON CONFLICT(name) DO NOTHING", what, name, utc_now());
    std::int64_t id = 0;
    if (!first("SELECT id FROM stations WHERE name = ?1", what, [&](const sql::Row& r) { id = r.i64(0); }, name))
        throw StoreError(what + ": not found after insert");
    return id;
}

std::int64_t Store::ensure_fixture(std::int64_t station_id, const std::string& name) {
    check_text("fixture name", name, false, TextKind::name);
    const std::string what = "add fixture '" + name + "'";
    execute("INSERT INTO fixtures(station_id, name) VALUES (?1, ?2) ON CONFLICT DO NOTHING", what, station_id, name);
    std::int64_t id = 0;
    if (!first("SELECT id FROM fixtures WHERE station_id = ?1 AND name = ?2", what, [&](const sql::Row& r) { id = r.i64(0); },
               station_id, name))
        throw StoreError(what + ": not found after insert");
    return id;
}

std::int64_t Store::ensure_lot(const std::string& name, const std::string& part_number) {
    check_text("lot name", name, false, TextKind::name);
    check_text("part number", part_number, false, TextKind::name);
    const std::string what = "add lot '" + name + "'";
    execute("INSERT INTO lots(name, part_number, created_utc) VALUES (?1, ?2, ?3) ON CONFLICT(name) DO NOTHING", what, name,
            part_number, utc_now());
    std::int64_t id = 0;
    std::string part;
    first("SELECT id, part_number FROM lots WHERE name = ?1", what,
          [&](const sql::Row& r) {
              id = r.i64(0);
              part = r.text(1);
          },
          name);
    if (part != part_number)
        throw StoreError("lot '" + name + "' is of part number '" + part + "', not '" + part_number + "'");
    return id;
}

std::int64_t Store::lot_id(const std::string& lot) {
    std::int64_t id = 0;
    if (!first("SELECT id FROM lots WHERE name = ?1", "find lot '" + lot + "'", [&](const sql::Row& r) { id = r.i64(0); }, lot))
        throw NotFound("no lot '" + lot + "'");
    return id;
}

std::int64_t Store::ensure_device(const std::string& serial, const std::string& part_number, const std::string& notes) {
    check_text("serial", serial, false, TextKind::name);
    check_text("part number", part_number, false, TextKind::name);
    check_text("the notes of " + serial, notes, true, TextKind::text, 16 * kMaxTextBytes);
    execute("INSERT INTO devices(serial, part_number, notes, created_utc) VALUES (?1, ?2, ?3, ?4) ON CONFLICT(serial) DO NOTHING",
            "add device '" + serial + "'", serial, part_number, notes, utc_now());
    const auto id = device_id(serial);
    if (!id) throw StoreError("add device '" + serial + "': not found after insert");
    return *id;
}

std::optional<std::int64_t> Store::device_id(const std::string& serial) {
    std::optional<std::int64_t> id;
    first("SELECT id FROM devices WHERE serial = ?1", "find device '" + serial + "'", [&](const sql::Row& r) { id = r.i64(0); },
          serial);
    return id;
}

// ---- runs, sweeps, points ---------------------------------------------------------------

std::int64_t Store::begin_run(const RunInfo& run) {
    check_text("operator", run.operator_name, true);
    check_text("started by", run.started_by, true);
    check_text("profile", run.profile, true);
    check_text("part number", run.part_number, false, TextKind::name);
    check_text("git commit", run.git_commit, true);
    for (const auto& [what, ins] : {std::pair<const char*, const Instrument*>{"inclinometer", &run.inclinometer},
                                    std::pair<const char*, const Instrument*>{"fixture", &run.fixture}}) {
        check_text(std::string(what) + " model", ins->model, true);
        check_text(std::string(what) + " serial", ins->serial, true);
        check_date(std::string(what) + " calibration due date", ins->calibration_due);
    }
    check_text("the calibration override's reason", run.calibration_override, true, TextKind::text, 4 * kMaxTextBytes);
    check_text("customer", run.receipt.customer, true);
    check_date("the items' received date", run.receipt.received_date);
    check_text("the items' condition", run.receipt.condition, true, TextKind::text, 4 * kMaxTextBytes);
    const std::string what = "begin a run on station " + std::to_string(run.station_id);
    execute("INSERT INTO runs(station_id, fixture_id, operator, profile, config_json, config_hash, software_version, "
            "started_utc, points_planned, lot_id, part_number, judged, git_commit, inclinometer_model, inclinometer_serial, "
            "inclinometer_calibration_due, fixture_model, fixture_serial, fixture_calibration_due, calibration_override, started_by, "
            "customer, received_date, item_condition) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23, ?24)",
            what, run.station_id, run.fixture_id, run.operator_name, run.profile, run.config_json, text_hash(run.config_json),
            run.software_version, when(run.started_utc), run.points_planned, run.lot_id, run.part_number, run.judged,
            run.git_commit, run.inclinometer.model, run.inclinometer.serial, run.inclinometer.calibration_due,
            run.fixture.model, run.fixture.serial, run.fixture.calibration_due, run.calibration_override, run.started_by,
            run.receipt.customer, run.receipt.received_date, run.receipt.condition);
    return sqlite3_last_insert_rowid(db_);
}

std::int64_t Store::begin_sweep(const SweepInfo& s) {
    check_text("channel", s.channel, false, TextKind::name);
    execute("INSERT INTO sweeps(run_id, device_id, channel, orientation_deg, status, started_utc, partner_sweep_id) "
            "VALUES (?1, ?2, ?3, ?4, 'running', ?5, ?6)",
            "begin the sweep of device " + std::to_string(s.device_id) + " in run " + std::to_string(s.run_id), s.run_id,
            s.device_id, s.channel, s.orientation_deg, when(s.started_utc), s.partner_sweep_id);
    return sqlite3_last_insert_rowid(db_);
}

void Store::add_points(const std::vector<PointRow>& points) {
    for (const auto& p : points) {
        const std::string what = "point " + std::to_string(p.seq) + " of sweep " + std::to_string(p.sweep_id);
        check_finite(what + ": target angle", p.target_deg);
        check_finite(what + ": angle", p.angle_deg);
        check_finite(what + ": angle deviation", p.angle_std_deg);
        check_finite(what + ": output", p.output_v);
        check_finite(what + ": output deviation", p.output_std_v);
        if (p.samples < 1) throw StoreError(what + ": sample count " + std::to_string(p.samples) + " is below 1");
        if (p.temperature_c) check_finite(what + ": temperature", *p.temperature_c);
        if (p.humidity_pct) check_finite(what + ": humidity", *p.humidity_pct);
    }
    if (points.empty()) return;
    const std::string what = "insert point " + std::to_string(points.front().seq) + " of sweep " +
                             std::to_string(points.front().sweep_id) +
                             (points.size() > 1 ? " and " + std::to_string(points.size() - 1) + " more" : "");
    transaction(what, [&] {
        const std::string now = utc_now();
        for (const auto& p : points)
            execute("INSERT INTO points(sweep_id, seq, target_deg, angle_deg, angle_std_deg, output_v, output_std_v, samples, "
                    "time_utc, temperature_c, humidity_pct) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                    what, p.sweep_id, p.seq, p.target_deg, p.angle_deg, p.angle_std_deg, p.output_v, p.output_std_v,
                    p.samples, p.time_utc.empty() ? now : p.time_utc, p.temperature_c, p.humidity_pct);
    });
}

int Store::last_point_seq(std::int64_t sweep_id) {
    int seq = -1;
    first("SELECT MAX(seq) FROM points WHERE sweep_id = ?1", "read the last point of sweep " + std::to_string(sweep_id),
          [&](const sql::Row& r) { seq = r.opt_i32(0).value_or(-1); }, sweep_id);
    return seq;
}

std::vector<PointRow> Store::points(std::int64_t sweep_id) {
    std::vector<PointRow> out;
    each("SELECT seq, target_deg, angle_deg, angle_std_deg, output_v, output_std_v, samples, time_utc, temperature_c, humidity_pct "
         "FROM points WHERE sweep_id = ?1 ORDER BY seq",
         "read the points of sweep " + std::to_string(sweep_id),
         [&](const sql::Row& r) {
             out.push_back({sweep_id, r.i32(0), r.real(1), r.real(2), r.real(3), r.real(4), r.real(5), r.i32(6), r.text(7),
                            r.opt_real(8), r.opt_real(9)});
         },
         sweep_id);
    return out;
}

void Store::complete_sweep(std::int64_t sweep_id, const std::vector<EstimateRow>& estimates,
                           const std::optional<Verdict>& verdict, const std::string& finished_utc) {
    complete_sweeps({{sweep_id, estimates, verdict}}, std::nullopt, finished_utc);
}

void Store::complete_sweeps(const std::vector<SweepCompletion>& sweeps, const std::optional<FixtureOffset>& pair_offset,
                            const std::string& finished_utc, const std::vector<Determination>& determinations) {
    std::string ids;
    for (const auto& c : sweeps) {
        ids += (ids.empty() ? "" : ", ") + std::to_string(c.sweep_id);
        for (const auto& e : c.estimates) {
            check_text("estimator name", e.estimator);
            check_text("estimate flags", e.flags, true);
        }
        if (c.verdict) {
            check_text("verdict estimator", c.verdict->estimator);
        }
    }
    if (pair_offset) {
        check_finite("fixture offset", pair_offset->offset_deg);
        check_finite("fixture offset uncertainty", pair_offset->uncertainty_deg);
    }
    transaction(std::string(sweeps.size() == 1 ? "store the estimates of sweep " : "store the estimates of sweeps ") + ids, [&] {
        const std::string now = when(finished_utc);
        std::optional<std::int64_t> offset_id;
        if (pair_offset) offset_id = insert_fixture_offset(*pair_offset, now);
        for (const auto& c : sweeps) insert_completion(c, now, false);
        for (auto d : determinations) {
            if (d.decided_utc.empty()) d.decided_utc = now;
            insert_determination(d);
        }
        // The sweeps completed last: the run's end (its event, db/migrations/013_events.sql) follows its determinations.
        for (const auto& c : sweeps) mark_completed(c.sweep_id, now);
    });
}

// Inside a transaction: one sweep's estimates and verdict, and its status.
void Store::insert_completion(const SweepCompletion& c, const std::string& now, bool mark) {
    const std::string what = "store the estimates of sweep " + std::to_string(c.sweep_id);
    // Append-only: a sweep is analysed once (a failed attempt rolled back left nothing).
    if (first("SELECT 1 FROM estimates WHERE sweep_id = ?1 LIMIT 1", what, [](const sql::Row&) {}, c.sweep_id))
        throw StoreError("sweep " + std::to_string(c.sweep_id) + " is analysed already; its estimates are kept as stored");
    for (const auto& e : c.estimates)
        execute("INSERT INTO estimates(sweep_id, estimator, ok, misalignment_deg, uncertainty_deg, result_json, offset_v, "
                "sensitivity_v_per_g, informative, flags, fixture_offset_id, fixture_offset_deg) "
                "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
                what + ": " + e.estimator, c.sweep_id, e.estimator, e.ok, e.misalignment_deg, e.uncertainty_deg,
                e.result_json, e.offset_v, e.sensitivity_v_per_g, e.informative, e.flags, e.fixture_offset_id,
                e.fixture_offset_deg);
    if (c.verdict)
        execute("INSERT INTO verdicts(sweep_id, pass, limit_deg, estimator, misalignment_deg, decided_utc, reason, rule, "
                "expanded_uncertainty_deg) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                what + ": verdict", c.sweep_id, c.verdict->pass, c.verdict->limit_deg, c.verdict->estimator,
                c.verdict->misalignment_deg, now, c.verdict->reason.substr(0, 4 * kMaxTextBytes), c.verdict->rule,
                c.verdict->expanded_uncertainty_deg);
    if (mark) mark_completed(c.sweep_id, now);
}

void Store::mark_completed(std::int64_t sweep_id, const std::string& now) {
    if (execute("UPDATE sweeps SET status = 'completed', reason = '', finished_utc = ?2 WHERE id = ?1",
                "mark sweep " + std::to_string(sweep_id) + " completed", sweep_id, now) != 1)
        throw NotFound("no sweep " + std::to_string(sweep_id));
}

void Store::set_status(std::int64_t sweep_id, SweepStatus status, const std::string& reason, const std::string& when_utc) {
    const bool terminal = status == SweepStatus::completed || status == SweepStatus::aborted || status == SweepStatus::failed;
    if (execute("UPDATE sweeps SET status = ?2, reason = ?3, finished_utc = CASE WHEN ?4 THEN ?5 ELSE finished_utc END "
                "WHERE id = ?1",
                "mark sweep " + std::to_string(sweep_id) + " " + to_string(status), sweep_id,
                std::string(to_string(status)), reason.substr(0, 4 * kMaxTextBytes), terminal, when(when_utc)) != 1)
        throw NotFound("no sweep " + std::to_string(sweep_id));
}

void Store::resume_sweep(std::int64_t sweep_id) {
    const auto s = sweep(sweep_id);
    if (s.status != SweepStatus::interrupted)
        throw StoreError("sweep " + std::to_string(sweep_id) + " is " + to_string(s.status) + ", only an interrupted sweep resumes");
    set_status(sweep_id, SweepStatus::running, "resumed after point " + std::to_string(last_point_seq(sweep_id)));
}

SweepRow Store::sweep(std::int64_t sweep_id) {
    static const std::string q = std::string("SELECT ") + kSweepColumns + kSweepJoins + "WHERE s.id = ?1";
    SweepRow out;
    if (!first(q.c_str(), "read sweep " + std::to_string(sweep_id), [&](const sql::Row& r) { out = sweep_row(r); }, sweep_id))
        throw NotFound("no sweep " + std::to_string(sweep_id));
    return out;
}

std::vector<SweepRow> Store::sweeps_of_run(std::int64_t run_id) {
    static const std::string q = std::string("SELECT ") + kSweepColumns + kSweepJoins + "WHERE s.run_id = ?1 ORDER BY s.id";
    std::vector<SweepRow> out;
    each(q.c_str(), "read the sweeps of run " + std::to_string(run_id), [&](const sql::Row& r) { out.push_back(sweep_row(r)); },
         run_id);
    if (out.empty()) throw NotFound("no run " + std::to_string(run_id));
    return out;
}

std::vector<SweepRow> Store::sweeps_with_status(SweepStatus status) {
    static const std::string q = std::string("SELECT ") + kSweepColumns + kSweepJoins + "WHERE s.status = ?1 ORDER BY s.id";
    std::vector<SweepRow> out;
    each(q.c_str(), std::string("list the ") + to_string(status) + " sweeps",
         [&](const sql::Row& r) { out.push_back(sweep_row(r)); }, std::string(to_string(status)));
    return out;
}

std::int64_t Store::record_fixture_offset(const FixtureOffset& o) {
    check_finite("fixture offset", o.offset_deg);
    check_finite("fixture offset uncertainty", o.uncertainty_deg);
    std::int64_t id = 0;
    transaction("record the zero offset of fixture " + std::to_string(o.fixture_id),
                [&] { id = insert_fixture_offset(o, when(o.measured_utc)); });
    return id;
}

// Inside a transaction: the history, then (unless the pair was found
// inconsistent) the fixture's current offset. The fixture must exist.
std::int64_t Store::insert_fixture_offset(const FixtureOffset& o, const std::string& now) {
    const std::string what = "record the zero offset of fixture " + std::to_string(o.fixture_id);
    const auto zero_null = [](std::int64_t id) { return id ? std::optional<std::int64_t>(id) : std::nullopt; };
    if (!first("SELECT 1 FROM fixtures WHERE id = ?1", what, [](const sql::Row&) {}, o.fixture_id))
        throw NotFound("no fixture " + std::to_string(o.fixture_id));
    execute("INSERT INTO fixture_offsets(fixture_id, offset_deg, uncertainty_deg, measured_utc, sweep_id, partner_sweep_id, "
            "run_id, partner_run_id, devices, chi2, dof, p_value, consistent) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)",
            what, o.fixture_id, o.offset_deg, o.uncertainty_deg, now, zero_null(o.sweep_id), zero_null(o.partner_sweep_id),
            o.run_id, o.partner_run_id, o.devices, o.chi2, o.dof, o.p_value, o.consistent);
    const std::int64_t id = sqlite3_last_insert_rowid(db_);
    if (o.consistent.value_or(true))
        execute("UPDATE fixtures SET zero_offset_deg = ?2, zero_offset_uncertainty_deg = ?3, zero_offset_utc = ?4 "
                "WHERE id = ?1",
                what, o.fixture_id, o.offset_deg, o.uncertainty_deg, now);
    return id;
}

// ---- campaigns ------------------------------------------------------------------------------

std::int64_t Store::create_campaign(std::int64_t station_id, const std::vector<int>& orientations_deg,
                                    const std::string& request_json) {
    if (orientations_deg.empty()) throw StoreError("a campaign needs at least one orientation");
    std::string list;
    for (int o : orientations_deg) list += (list.empty() ? "" : " ") + std::to_string(o);
    execute("INSERT INTO campaigns(station_id, orientations, request_json, created_utc) VALUES (?1, ?2, ?3, ?4)",
            "record a campaign", station_id, list, request_json, utc_now());
    return sqlite3_last_insert_rowid(db_);
}

void Store::add_campaign_run(std::int64_t campaign_id, int step, std::int64_t run_id) {
    execute("INSERT INTO campaign_runs(campaign_id, step, run_id) VALUES (?1, ?2, ?3)",
            "record run " + std::to_string(run_id) + " as step " + std::to_string(step) + " of campaign " +
                std::to_string(campaign_id),
            campaign_id, step, run_id);
}

void Store::end_campaign(std::int64_t campaign_id, const std::string& state, const std::string& reason) {
    if (state != "completed" && state != "aborted" && state != "failed")
        throw StoreError("campaign end '" + state.substr(0, 40) + "' is not completed, aborted or failed");
    execute("INSERT INTO campaign_ends(campaign_id, state, reason, time_utc) VALUES (?1, ?2, ?3, ?4)",
            "end campaign " + std::to_string(campaign_id), campaign_id, state, reason.substr(0, 4 * kMaxTextBytes), utc_now());
}

// ---- the audit log ----------------------------------------------------------------------------

std::int64_t Store::add_audit(const AuditEntry& a) {
    check_text("audit action", a.action);
    check_text("audit client", a.client, true);
    if (a.outcome != "ok" && a.outcome != "refused" && a.outcome != "failed")
        throw StoreError("audit outcome '" + a.outcome.substr(0, 40) + "' is not ok, refused or failed");
    constexpr std::size_t kMaxDetail = 64 * 1024;
    check_text("audit user", a.user, true);
    execute("INSERT INTO audit(time_utc, client, action, run_id, outcome, status, reason, detail_json, user_name) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            "record '" + a.action + "' in the audit log", when(a.time_utc), a.client, a.action, a.run_id, a.outcome,
            a.status, a.reason.substr(0, 4 * kMaxTextBytes), a.detail_json.size() <= kMaxDetail ? a.detail_json : "{}", a.user);
    return sqlite3_last_insert_rowid(db_);
}

}  // namespace tiltbench::db
