#include "tiltbench/db/store.hpp"

#include <sqlite3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <unordered_map>

namespace tiltbench::db {

// The migrations, generated from db/migrations/*.sql (migrations.cpp).
extern const char* const kMigrations[];
extern const int kMigrationCount;

namespace {

// Resets a statement when the scope ends, whatever happened.
struct Reset {
    sqlite3_stmt* s;
    ~Reset() {
        sqlite3_reset(s);
        sqlite3_clear_bindings(s);
    }
};

void bind(sqlite3_stmt* s, int i, const std::string& v) { sqlite3_bind_text(s, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT); }
void bind(sqlite3_stmt* s, int i, std::int64_t v) { sqlite3_bind_int64(s, i, v); }
void bind(sqlite3_stmt* s, int i, int v) { sqlite3_bind_int(s, i, v); }
void bind(sqlite3_stmt* s, int i, double v) { sqlite3_bind_double(s, i, v); }
template <class T>
void bind(sqlite3_stmt* s, int i, const std::optional<T>& v) {
    if (v) bind(s, i, *v);
    else sqlite3_bind_null(s, i);
}

std::string text(sqlite3_stmt* s, int col) {
    const auto* p = sqlite3_column_text(s, col);
    return p ? std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(s, col))) : "";
}
std::optional<double> opt_double(sqlite3_stmt* s, int col) {
    if (sqlite3_column_type(s, col) == SQLITE_NULL) return std::nullopt;
    return sqlite3_column_double(s, col);
}
std::optional<std::int64_t> opt_int(sqlite3_stmt* s, int col) {
    if (sqlite3_column_type(s, col) == SQLITE_NULL) return std::nullopt;
    return sqlite3_column_int64(s, col);
}

// Characters that make one text look like another or reorder what is shown
// around it: C0/C1 controls, DEL, the bidirectional controls (U+061C, U+200E,
// U+200F, U+202A..U+202E, U+2066..U+2069), zero-width characters, line and
// paragraph separators, the byte order mark. A serial on a certificate must
// read as what it is.
const char* invisible_kind(std::uint32_t cp) {
    if (cp < 0x20 || cp == 0x7F || (cp >= 0x80 && cp <= 0x9F)) return "a control character";
    if (cp == 0x061C || cp == 0x200E || cp == 0x200F || (cp >= 0x202A && cp <= 0x202E) || (cp >= 0x2066 && cp <= 0x2069))
        return "a bidirectional control";
    if ((cp >= 0x200B && cp <= 0x200D) || cp == 0x2060 || cp == 0xFEFF) return "an invisible character";
    if (cp == 0x2028 || cp == 0x2029) return "a line separator";
    return nullptr;
}

// Names, serials: valid UTF-8 (no overlong forms, no surrogates), printable,
// 1 to kMaxTextBytes bytes. Quotes, semicolons and any script are fine: they
// are bound, never spliced.
void check_text(const std::string& what, const std::string& v, bool allow_empty = false) {
    if (v.empty() && !allow_empty) throw StoreError(what + " is empty");
    if (v.size() > kMaxTextBytes)
        throw StoreError(what + " is " + std::to_string(v.size()) + " bytes long; at most " + std::to_string(kMaxTextBytes));
    for (std::size_t i = 0; i < v.size();) {
        const auto c = static_cast<unsigned char>(v[i]);
        const std::size_t len = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
        const auto bad = [&] { return StoreError(what + " is not valid UTF-8 (byte " + std::to_string(i) + ")"); };
        if (len == 0 || i + len > v.size()) throw bad();
        std::uint32_t cp = len == 1 ? c : len == 2 ? (c & 0x1Fu) : len == 3 ? (c & 0x0Fu) : (c & 0x07u);
        for (std::size_t k = 1; k < len; ++k) {
            const auto cc = static_cast<unsigned char>(v[i + k]);
            if ((cc >> 6) != 0x2) throw bad();
            cp = (cp << 6) | (cc & 0x3Fu);
        }
        static constexpr std::uint32_t kLeast[] = {0, 0, 0x80, 0x800, 0x10000};
        if (cp < kLeast[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) throw bad();
        if (const char* kind = invisible_kind(cp))
            throw StoreError(what + " contains " + kind + " (U+" + [&] {
                char hex[12];
                std::snprintf(hex, sizeof hex, "%04X", static_cast<unsigned>(cp));
                return std::string(hex);
            }() + ") at byte " + std::to_string(i));
        i += len;
    }
}

void check_finite(const std::string& what, double v) {
    if (!std::isfinite(v)) throw StoreError(what + " is not a finite number");
}

std::string when(const std::string& utc) { return utc.empty() ? utc_now() : utc; }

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

std::string utc_now() {
    const auto now = std::chrono::system_clock::now();
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
    const std::time_t t = std::chrono::system_clock::to_time_t(now);
    std::tm tm{};
    gmtime_r(&t, &tm);
    char buf[80];
    std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                  tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
    return buf;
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
        throw StoreError("open database " + path + ": " + msg, rc);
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
        s.exec(o.durable ? "PRAGMA synchronous = FULL" : "PRAGMA synchronous = OFF", "set synchronous on " + path);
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
    // Sweeps the service was running when it stopped.
    auto* st = s.prepare(
        "UPDATE sweeps SET status = 'interrupted', reason = 'the service stopped during the sweep' "
        "WHERE status = 'running' RETURNING id");
    Reset r{st};
    for (int rc2; (rc2 = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc2 != SQLITE_ROW) s.fail("mark running sweeps interrupted in " + path, rc2);
        s.interrupted_.push_back(sqlite3_column_int64(st, 0));
    }
    return s;
}

Store::Store(Store&& o) noexcept : db_(o.db_), cache_(std::move(o.cache_)), interrupted_(std::move(o.interrupted_)) {
    o.db_ = nullptr;
    o.cache_.clear();
}

Store& Store::operator=(Store&& o) noexcept {
    std::swap(db_, o.db_);
    std::swap(cache_, o.cache_);
    std::swap(interrupted_, o.interrupted_);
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
    throw StoreError(what + ": " + msg, code);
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
        throw StoreError(what + ": " + msg, sqlite3_extended_errcode(db_));
    }
}

void Store::begin(const std::string& what) { exec("BEGIN IMMEDIATE", what + " (begin)"); }
void Store::begin_read(const std::string& what) { exec("BEGIN", what + " (begin)"); }
bool Store::in_transaction() const { return sqlite3_get_autocommit(db_) == 0; }
void Store::commit(const std::string& what) { exec("COMMIT", what + " (commit)"); }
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
    while ((rc = sqlite3_step(st)) == SQLITE_ROW) out += (out.empty() ? "" : "; ") + text(st, 0);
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
// INSERT ... ON CONFLICT DO NOTHING, then the id by its key.
template <class... Args>
std::int64_t ensure(sqlite3* db, sqlite3_stmt* ins, sqlite3_stmt* sel, const std::string& what, Args&&... keys) {
    {
        Reset r{ins};
        int i = 1;
        (bind(ins, i++, keys), ...);
        bind(ins, i, utc_now());
        const int rc = sqlite3_step(ins);
        if (rc != SQLITE_DONE) throw StoreError(what + ": " + sqlite3_errmsg(db), sqlite3_extended_errcode(db));
    }
    Reset r{sel};
    int i = 1;
    (bind(sel, i++, keys), ...);
    if (sqlite3_step(sel) != SQLITE_ROW) throw StoreError(what + ": " + sqlite3_errmsg(db), sqlite3_extended_errcode(db));
    return sqlite3_column_int64(sel, 0);
}
}  // namespace

std::int64_t Store::ensure_station(const std::string& name) {
    check_text("station name", name);
    return ensure(db_, prepare("INSERT INTO stations(name, created_utc) VALUES (?1, ?2) ON CONFLICT(name) DO NOTHING"),
                  prepare("SELECT id FROM stations WHERE name = ?1"), "add station '" + name + "'", name);
}

std::int64_t Store::ensure_fixture(std::int64_t station_id, const std::string& name) {
    check_text("fixture name", name);
    auto* ins = prepare("INSERT INTO fixtures(station_id, name) VALUES (?1, ?2) ON CONFLICT DO NOTHING");
    {
        Reset r{ins};
        bind(ins, 1, station_id);
        bind(ins, 2, name);
        if (sqlite3_step(ins) != SQLITE_DONE) fail("add fixture '" + name + "'", 0);
    }
    auto* sel = prepare("SELECT id FROM fixtures WHERE station_id = ?1 AND name = ?2");
    Reset r{sel};
    bind(sel, 1, station_id);
    bind(sel, 2, name);
    if (sqlite3_step(sel) != SQLITE_ROW) fail("add fixture '" + name + "'", 0);
    return sqlite3_column_int64(sel, 0);
}

std::int64_t Store::ensure_lot(const std::string& name, const std::string& part_number) {
    check_text("lot name", name);
    check_text("part number", part_number);
    auto* ins = prepare("INSERT INTO lots(name, part_number, created_utc) VALUES (?1, ?2, ?3) ON CONFLICT(name) DO NOTHING");
    {
        Reset r{ins};
        bind(ins, 1, name);
        bind(ins, 2, part_number);
        bind(ins, 3, utc_now());
        if (sqlite3_step(ins) != SQLITE_DONE) fail("add lot '" + name + "'", 0);
    }
    auto* sel = prepare("SELECT id, part_number FROM lots WHERE name = ?1");
    Reset r{sel};
    bind(sel, 1, name);
    if (sqlite3_step(sel) != SQLITE_ROW) fail("add lot '" + name + "'", 0);
    if (text(sel, 1) != part_number)
        throw StoreError("lot '" + name + "' is of part number '" + text(sel, 1) + "', not '" + part_number + "'");
    return sqlite3_column_int64(sel, 0);
}

std::int64_t Store::ensure_device(const std::string& serial, std::optional<std::int64_t> lot_id,
                                  const std::string& part_number, const std::string& notes) {
    check_text("serial", serial);
    check_text("part number", part_number);
    if (notes.size() > 16 * kMaxTextBytes) throw StoreError("notes of " + serial + " are longer than 4096 bytes");
    auto* ins = prepare(
        "INSERT INTO devices(serial, lot_id, part_number, notes, created_utc) VALUES (?1, ?2, ?3, ?4, ?5) "
        "ON CONFLICT(serial) DO UPDATE SET lot_id = COALESCE(excluded.lot_id, lot_id)");
    {
        Reset r{ins};
        bind(ins, 1, serial);
        bind(ins, 2, lot_id);
        bind(ins, 3, part_number);
        bind(ins, 4, notes);
        bind(ins, 5, utc_now());
        if (const int rc = sqlite3_step(ins); rc != SQLITE_DONE) fail("add device '" + serial + "'", rc);
    }
    const auto id = device_id(serial);
    if (!id) throw StoreError("add device '" + serial + "': not found after insert");
    return *id;
}

std::optional<std::int64_t> Store::device_id(const std::string& serial) {
    auto* sel = prepare("SELECT id FROM devices WHERE serial = ?1");
    Reset r{sel};
    bind(sel, 1, serial);
    if (sqlite3_step(sel) != SQLITE_ROW) return std::nullopt;
    return sqlite3_column_int64(sel, 0);
}

// ---- runs, sweeps, points ---------------------------------------------------------------

std::int64_t Store::begin_run(const RunInfo& run) {
    check_text("operator", run.operator_name, true);
    check_text("profile", run.profile, true);
    auto* st = prepare(
        "INSERT INTO runs(station_id, fixture_id, operator, profile, config_json, config_hash, software_version, "
        "started_utc, points_planned) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)");
    Reset r{st};
    bind(st, 1, run.station_id);
    bind(st, 2, run.fixture_id);
    bind(st, 3, run.operator_name);
    bind(st, 4, run.profile);
    bind(st, 5, run.config_json);
    bind(st, 6, text_hash(run.config_json));
    bind(st, 7, run.software_version);
    bind(st, 8, when(run.started_utc));
    bind(st, 9, run.points_planned);
    if (const int rc = sqlite3_step(st); rc != SQLITE_DONE) fail("begin a run on station " + std::to_string(run.station_id), rc);
    return sqlite3_last_insert_rowid(db_);
}

std::int64_t Store::begin_sweep(const SweepInfo& s) {
    check_text("channel", s.channel);
    auto* st = prepare(
        "INSERT INTO sweeps(run_id, device_id, channel, orientation_deg, status, started_utc, partner_sweep_id) "
        "VALUES (?1, ?2, ?3, ?4, 'running', ?5, ?6)");
    Reset r{st};
    bind(st, 1, s.run_id);
    bind(st, 2, s.device_id);
    bind(st, 3, s.channel);
    bind(st, 4, s.orientation_deg);
    bind(st, 5, when(s.started_utc));
    bind(st, 6, s.partner_sweep_id);
    if (const int rc = sqlite3_step(st); rc != SQLITE_DONE)
        fail("begin the sweep of device " + std::to_string(s.device_id) + " in run " + std::to_string(s.run_id), rc);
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
    }
    if (points.empty()) return;
    const std::string what = "insert point " + std::to_string(points.front().seq) + " of sweep " +
                             std::to_string(points.front().sweep_id) +
                             (points.size() > 1 ? " and " + std::to_string(points.size() - 1) + " more" : "");
    auto* st = prepare(
        "INSERT INTO points(sweep_id, seq, target_deg, angle_deg, angle_std_deg, output_v, output_std_v, samples, "
        "time_utc) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)");
    transaction(what, [&] {
        const std::string now = utc_now();
        for (const auto& p : points) {
            Reset r{st};
            bind(st, 1, p.sweep_id);
            bind(st, 2, p.seq);
            bind(st, 3, p.target_deg);
            bind(st, 4, p.angle_deg);
            bind(st, 5, p.angle_std_deg);
            bind(st, 6, p.output_v);
            bind(st, 7, p.output_std_v);
            bind(st, 8, p.samples);
            bind(st, 9, p.time_utc.empty() ? now : p.time_utc);
            if (const int rc = sqlite3_step(st); rc != SQLITE_DONE) fail(what, rc);
        }
    });
}

int Store::last_point_seq(std::int64_t sweep_id) {
    auto* st = prepare("SELECT MAX(seq) FROM points WHERE sweep_id = ?1");
    Reset r{st};
    bind(st, 1, sweep_id);
    if (sqlite3_step(st) != SQLITE_ROW || sqlite3_column_type(st, 0) == SQLITE_NULL) return -1;
    return sqlite3_column_int(st, 0);
}

std::vector<PointRow> Store::points(std::int64_t sweep_id) {
    auto* st = prepare(
        "SELECT seq, target_deg, angle_deg, angle_std_deg, output_v, output_std_v, samples, time_utc FROM points "
        "WHERE sweep_id = ?1 ORDER BY seq");
    Reset r{st};
    bind(st, 1, sweep_id);
    std::vector<PointRow> out;
    for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc != SQLITE_ROW) fail("read the points of sweep " + std::to_string(sweep_id), rc);
        out.push_back({sweep_id, sqlite3_column_int(st, 0), sqlite3_column_double(st, 1), sqlite3_column_double(st, 2),
                       sqlite3_column_double(st, 3), sqlite3_column_double(st, 4), sqlite3_column_double(st, 5),
                       sqlite3_column_int(st, 6), text(st, 7)});
    }
    return out;
}

void Store::complete_sweep(std::int64_t sweep_id, const std::vector<EstimateRow>& estimates,
                           const std::optional<Verdict>& verdict, const std::string& finished_utc,
                           const std::optional<OffsetRecord>& offset) {
    const std::string what = "store the estimates of sweep " + std::to_string(sweep_id);
    for (const auto& e : estimates) check_text("estimator name", e.estimator);
    if (verdict) check_text("verdict estimator", verdict->estimator);
    if (offset) {
        check_finite("fixture offset", offset->offset_deg);
        check_finite("fixture offset uncertainty", offset->uncertainty_deg);
    }
    transaction(what, [&] {
        if (offset) insert_fixture_offset(offset->fixture_id, offset->offset_deg, offset->uncertainty_deg, sweep_id,
                                          offset->partner_sweep_id, when(finished_utc));
        auto* del = prepare("DELETE FROM estimates WHERE sweep_id = ?1");
        {
            Reset r{del};
            bind(del, 1, sweep_id);
            if (const int rc = sqlite3_step(del); rc != SQLITE_DONE) fail(what, rc);
        }
        auto* ins = prepare(
            "INSERT INTO estimates(sweep_id, estimator, ok, misalignment_deg, uncertainty_deg, result_json) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6)");
        for (const auto& e : estimates) {
            Reset r{ins};
            bind(ins, 1, sweep_id);
            bind(ins, 2, e.estimator);
            bind(ins, 3, e.ok ? 1 : 0);
            bind(ins, 4, e.misalignment_deg);
            bind(ins, 5, e.uncertainty_deg);
            bind(ins, 6, e.result_json);
            if (const int rc = sqlite3_step(ins); rc != SQLITE_DONE) fail(what + ": " + e.estimator, rc);
        }
        const std::string now = when(finished_utc);
        if (verdict) {
            auto* v = prepare(
                "INSERT OR REPLACE INTO verdicts(sweep_id, pass, limit_deg, estimator, misalignment_deg, decided_utc) "
                "VALUES (?1, ?2, ?3, ?4, ?5, ?6)");
            Reset r{v};
            bind(v, 1, sweep_id);
            bind(v, 2, verdict->pass ? 1 : 0);
            bind(v, 3, verdict->limit_deg);
            bind(v, 4, verdict->estimator);
            bind(v, 5, verdict->misalignment_deg);
            bind(v, 6, now);
            if (const int rc = sqlite3_step(v); rc != SQLITE_DONE) fail(what + ": verdict", rc);
        }
        auto* up = prepare("UPDATE sweeps SET status = 'completed', reason = '', finished_utc = ?2 WHERE id = ?1");
        Reset r{up};
        bind(up, 1, sweep_id);
        bind(up, 2, now);
        if (const int rc = sqlite3_step(up); rc != SQLITE_DONE) fail(what, rc);
        if (sqlite3_changes(db_) != 1) throw NotFound("no sweep " + std::to_string(sweep_id));
    });
}

void Store::set_status(std::int64_t sweep_id, SweepStatus status, const std::string& reason, const std::string& when_utc) {
    const bool terminal = status == SweepStatus::completed || status == SweepStatus::aborted || status == SweepStatus::failed;
    auto* st = prepare(
        "UPDATE sweeps SET status = ?2, reason = ?3, finished_utc = CASE WHEN ?4 THEN ?5 ELSE finished_utc END "
        "WHERE id = ?1");
    Reset r{st};
    bind(st, 1, sweep_id);
    bind(st, 2, std::string(to_string(status)));
    bind(st, 3, reason.substr(0, 4 * kMaxTextBytes));
    bind(st, 4, terminal ? 1 : 0);
    bind(st, 5, when(when_utc));
    if (const int rc = sqlite3_step(st); rc != SQLITE_DONE)
        fail("mark sweep " + std::to_string(sweep_id) + " " + to_string(status), rc);
    if (sqlite3_changes(db_) != 1) throw NotFound("no sweep " + std::to_string(sweep_id));
}

void Store::resume_sweep(std::int64_t sweep_id) {
    const auto s = sweep(sweep_id);
    if (s.status != "interrupted")
        throw StoreError("sweep " + std::to_string(sweep_id) + " is " + s.status + ", only an interrupted sweep resumes");
    set_status(sweep_id, SweepStatus::running, "resumed after point " + std::to_string(last_point_seq(sweep_id)));
}

namespace {
constexpr const char* kSweepColumns =
    "s.id, s.run_id, s.device_id, d.serial, s.channel, s.status, s.reason, s.started_utc, COALESCE(s.finished_utc, ''), "
    "s.orientation_deg, s.partner_sweep_id, st.name, r.operator, r.profile, r.config_hash, r.software_version, "
    "d.part_number, r.points_planned, (SELECT COUNT(*) FROM points p WHERE p.sweep_id = s.id), "
    "EXISTS (SELECT 1 FROM estimates e WHERE e.sweep_id = s.id)";
constexpr int kSweepColumnCount = 20;

SweepRow sweep_row(sqlite3_stmt* s) {
    SweepRow w;
    w.id = sqlite3_column_int64(s, 0);
    w.run_id = sqlite3_column_int64(s, 1);
    w.device_id = sqlite3_column_int64(s, 2);
    w.serial = text(s, 3);
    w.channel = text(s, 4);
    w.status = text(s, 5);
    w.reason = text(s, 6);
    w.started_utc = text(s, 7);
    w.finished_utc = text(s, 8);
    w.orientation_deg = sqlite3_column_int(s, 9);
    w.partner_sweep_id = opt_int(s, 10);
    w.station = text(s, 11);
    w.operator_name = text(s, 12);
    w.profile = text(s, 13);
    w.config_hash = text(s, 14);
    w.software_version = text(s, 15);
    w.part_number = text(s, 16);
    if (const auto planned = opt_int(s, 17)) w.points_planned = static_cast<int>(*planned);
    w.points = sqlite3_column_int(s, 18);
    w.analysed = sqlite3_column_int(s, 19) != 0;
    return w;
}
}  // namespace

// The statement helper: binds `args` to ?1, ?2, ... in order, steps to the
// end, and returns how many rows it changed; any failure names `what`.
template <class... A>
int Store::execute(const char* sql, const std::string& what, const A&... args) {
    auto* st = prepare(sql);
    Reset r{st};
    int i = 1;
    (bind(st, i++, args), ...);
    if (const int rc = sqlite3_step(st); rc != SQLITE_DONE) fail(what, rc);
    return sqlite3_changes(db_);
}

// Every row of a bound sweep query (kSweepColumns).
std::vector<SweepRow> Store::sweep_rows(sqlite3_stmt* st, const std::string& what) {
    std::vector<SweepRow> out;
    for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc != SQLITE_ROW) fail(what, rc);
        out.push_back(sweep_row(st));
    }
    return out;
}

SweepRow Store::sweep(std::int64_t sweep_id) {
    static const std::string sql = std::string("SELECT ") + kSweepColumns +
                                   " FROM sweeps s JOIN devices d ON d.id = s.device_id JOIN runs r ON r.id = s.run_id "
                                   "JOIN stations st ON st.id = r.station_id WHERE s.id = ?1";
    auto* st = prepare(sql.c_str());
    Reset r{st};
    bind(st, 1, sweep_id);
    const int rc = sqlite3_step(st);
    if (rc == SQLITE_DONE) throw NotFound("no sweep " + std::to_string(sweep_id));
    if (rc != SQLITE_ROW) fail("read sweep " + std::to_string(sweep_id), rc);
    return sweep_row(st);
}

std::vector<SweepRow> Store::sweeps_of_run(std::int64_t run_id) {
    static const std::string sql = std::string("SELECT ") + kSweepColumns +
                                   " FROM sweeps s JOIN devices d ON d.id = s.device_id JOIN runs r ON r.id = s.run_id "
                                   "JOIN stations st ON st.id = r.station_id WHERE s.run_id = ?1 ORDER BY s.id";
    auto* st = prepare(sql.c_str());
    Reset r{st};
    bind(st, 1, run_id);
    auto out = sweep_rows(st, "read the sweeps of run " + std::to_string(run_id));
    if (out.empty()) throw NotFound("no run " + std::to_string(run_id));
    return out;
}

std::vector<SweepRow> Store::sweeps_with_status(SweepStatus status) {
    static const std::string sql = std::string("SELECT ") + kSweepColumns +
                                   " FROM sweeps s JOIN devices d ON d.id = s.device_id JOIN runs r ON r.id = s.run_id "
                                   "JOIN stations st ON st.id = r.station_id WHERE s.status = ?1 ORDER BY s.id";
    auto* st = prepare(sql.c_str());
    Reset r{st};
    bind(st, 1, std::string(to_string(status)));
    return sweep_rows(st, std::string("list the ") + to_string(status) + " sweeps");
}

void Store::record_fixture_offset(std::int64_t fixture_id, double offset_deg, double uncertainty_deg,
                                  std::int64_t sweep_id, std::int64_t partner_sweep_id, const std::string& when_utc) {
    check_finite("fixture offset", offset_deg);
    check_finite("fixture offset uncertainty", uncertainty_deg);
    transaction("record the zero offset of fixture " + std::to_string(fixture_id), [&] {
        insert_fixture_offset(fixture_id, offset_deg, uncertainty_deg, sweep_id, partner_sweep_id, when(when_utc));
    });
}

// Inside a transaction: the latest on the fixture (which must exist), then the history.
void Store::insert_fixture_offset(std::int64_t fixture_id, double offset_deg, double uncertainty_deg,
                                  std::int64_t sweep_id, std::int64_t partner_sweep_id, const std::string& now) {
    const std::string what = "record the zero offset of fixture " + std::to_string(fixture_id);
    if (execute("UPDATE fixtures SET zero_offset_deg = ?2, zero_offset_uncertainty_deg = ?3, zero_offset_utc = ?4 "
                "WHERE id = ?1",
                what, fixture_id, offset_deg, uncertainty_deg, now) != 1)
        throw NotFound("no fixture " + std::to_string(fixture_id));
    execute("INSERT INTO fixture_offsets(fixture_id, offset_deg, uncertainty_deg, measured_utc, sweep_id, partner_sweep_id) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            what, fixture_id, offset_deg, uncertainty_deg, now, sweep_id, partner_sweep_id);
}

// ---- queries --------------------------------------------------------------------------------

std::vector<FixtureOffset> Store::fixture_offsets(std::int64_t fixture_id) {
    auto* st = prepare(
        "SELECT offset_deg, uncertainty_deg, measured_utc, COALESCE(sweep_id, 0), COALESCE(partner_sweep_id, 0) "
        "FROM fixture_offsets WHERE fixture_id = ?1 ORDER BY measured_utc, id");
    Reset r{st};
    bind(st, 1, fixture_id);
    std::vector<FixtureOffset> out;
    for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc != SQLITE_ROW) fail("read the offsets of fixture " + std::to_string(fixture_id), rc);
        out.push_back({sqlite3_column_double(st, 0), sqlite3_column_double(st, 1), text(st, 2),
                       sqlite3_column_int64(st, 3), sqlite3_column_int64(st, 4)});
    }
    return out;
}

std::optional<Verdict> Store::verdict(std::int64_t sweep_id) {
    auto* st = prepare("SELECT pass, limit_deg, estimator, misalignment_deg FROM verdicts WHERE sweep_id = ?1");
    Reset r{st};
    bind(st, 1, sweep_id);
    const int rc = sqlite3_step(st);
    if (rc == SQLITE_DONE) return std::nullopt;
    if (rc != SQLITE_ROW) fail("read the verdict of sweep " + std::to_string(sweep_id), rc);
    return Verdict{sqlite3_column_int(st, 0) != 0, sqlite3_column_double(st, 1), text(st, 2), opt_double(st, 3)};
}

std::vector<EstimateRow> Store::estimates_of(std::int64_t sweep_id, bool with_json) {
    auto* st = with_json ? prepare("SELECT estimator, ok, misalignment_deg, uncertainty_deg, result_json FROM estimates "
                                   "WHERE sweep_id = ?1 ORDER BY estimator")
                         : prepare("SELECT estimator, ok, misalignment_deg, uncertainty_deg, '' FROM estimates "
                                   "WHERE sweep_id = ?1 ORDER BY estimator");
    Reset r{st};
    bind(st, 1, sweep_id);
    std::vector<EstimateRow> out;
    while (sqlite3_step(st) == SQLITE_ROW)
        out.push_back({text(st, 0), sqlite3_column_int(st, 1) != 0, opt_double(st, 2), opt_double(st, 3), text(st, 4)});
    return out;
}

// One read transaction (one snapshot, one lock): the device, its sweeps with
// their verdicts in one statement, and the estimates of each.
std::vector<HistoryEntry> Store::device_history(const std::string& serial, const Page& page) {
    std::vector<HistoryEntry> out;
    const std::string what = "read the history of '" + serial + "'";
    read_transaction(what, [&] {
        if (!device_id(serial)) throw NotFound("no device with serial '" + serial + "'");
        static const std::string sql =
            std::string("SELECT ") + kSweepColumns +
            ", l.name, v.pass, v.limit_deg, v.estimator, v.misalignment_deg FROM devices d "
            "JOIN sweeps s ON s.device_id = d.id JOIN runs r ON r.id = s.run_id "
            "JOIN stations st ON st.id = r.station_id LEFT JOIN lots l ON l.id = d.lot_id "
            "LEFT JOIN verdicts v ON v.sweep_id = s.id "
            "WHERE d.serial = ?1 ORDER BY s.started_utc DESC, s.id DESC LIMIT ?2 OFFSET ?3";
        const std::int64_t limit = std::max<std::int64_t>(0, page.limit), offset = std::max<std::int64_t>(0, page.offset);
        {
            auto* st = prepare(sql.c_str());
            Reset r{st};
            bind(st, 1, serial);
            bind(st, 2, limit);
            bind(st, 3, offset);
            for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
                if (rc != SQLITE_ROW) fail(what, rc);
                HistoryEntry h;
                h.sweep = sweep_row(st);
                constexpr int c = kSweepColumnCount;
                if (sqlite3_column_type(st, c) != SQLITE_NULL) h.lot = text(st, c);
                if (sqlite3_column_type(st, c + 1) != SQLITE_NULL)
                    h.verdict = Verdict{sqlite3_column_int(st, c + 1) != 0, sqlite3_column_double(st, c + 2), text(st, c + 3),
                                        opt_double(st, c + 4)};
                out.push_back(std::move(h));
            }
        }
        // The page's estimates: one prepared statement stepped per sweep (a
        // primary-key range each), inside the same transaction.
        auto* e = prepare("SELECT estimator, ok, misalignment_deg, uncertainty_deg FROM estimates WHERE sweep_id = ?1 ORDER BY estimator");
        for (auto& h : out) {
            Reset r{e};
            bind(e, 1, h.sweep.id);
            for (int rc; (rc = sqlite3_step(e)) != SQLITE_DONE;) {
                if (rc != SQLITE_ROW) fail(what, rc);
                h.estimates.push_back({text(e, 0), sqlite3_column_int(e, 1) != 0, opt_double(e, 2), opt_double(e, 3), std::string()});
            }
        }
    });
    return out;
}

LotStatistics Store::lot_statistics(const std::string& lot, const std::string& estimator, double outlier_k,
                                    const DateRange& range) {
    {
        auto* st = prepare("SELECT 1 FROM lots WHERE name = ?1");
        Reset r{st};
        bind(st, 1, lot);
        if (sqlite3_step(st) != SQLITE_ROW) throw NotFound("no lot '" + lot + "'");
    }
    // Each device counts once: its latest completed sweep in the range.
    auto* st = prepare(
        "SELECT d.serial, e.misalignment_deg, v.limit_deg FROM lots l "
        "JOIN devices d ON d.lot_id = l.id "
        "JOIN sweeps s ON s.id = (SELECT s2.id FROM sweeps s2 WHERE s2.device_id = d.id AND s2.status = 'completed' "
        "  AND (?3 = '' OR s2.started_utc >= ?3) AND (?4 = '' OR s2.started_utc <= ?4) "
        "  ORDER BY s2.started_utc DESC, s2.id DESC LIMIT 1) "
        "JOIN estimates e ON e.sweep_id = s.id AND e.estimator = ?2 AND e.ok = 1 AND e.misalignment_deg IS NOT NULL "
        "LEFT JOIN verdicts v ON v.sweep_id = s.id "
        "WHERE l.name = ?1");
    Reset r{st};
    bind(st, 1, lot);
    bind(st, 2, estimator);
    bind(st, 3, range.from_utc);
    bind(st, 4, range.to_utc);
    LotStatistics out;
    out.lot = lot;
    out.estimator = estimator;
    out.outlier_k = outlier_k;
    std::vector<std::pair<std::string, double>> rows;
    for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc != SQLITE_ROW) fail("statistics of lot '" + lot + "'", rc);
        const double e = sqlite3_column_double(st, 1);
        rows.emplace_back(text(st, 0), e);
        if (const auto limit = opt_double(st, 2)) {
            ++out.judged;
            if (std::fabs(e) <= *limit) ++out.passed;
        }
    }
    out.devices = static_cast<int>(rows.size());
    if (rows.empty()) return out;
    double sum = 0, sum_abs = 0;
    std::vector<double> v;
    for (const auto& [s, e] : rows) {
        sum += e;
        sum_abs += std::fabs(e);
        v.push_back(e);
    }
    const double n = static_cast<double>(rows.size());
    out.mean_deg = sum / n;
    out.mean_abs_deg = sum_abs / n;
    double ss = 0;
    for (double e : v) ss += (e - out.mean_deg) * (e - out.mean_deg);
    out.stddev_deg = rows.size() > 1 ? std::sqrt(ss / (n - 1)) : 0.0;
    std::sort(v.begin(), v.end());
    out.min_deg = v.front();
    out.max_deg = v.back();
    out.median_deg = v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
    if (out.judged > 0) out.yield = static_cast<double>(out.passed) / out.judged;
    if (out.stddev_deg > 0)
        for (const auto& [s, e] : rows)
            if (std::fabs(e - out.mean_deg) > outlier_k * out.stddev_deg) out.outliers.emplace_back(s, e);
    return out;
}

std::vector<LotSummary> Store::lots(const Page& page) {
    auto* st = prepare(
        "SELECT l.name, l.part_number, l.created_utc, COUNT(DISTINCT d.id), COUNT(s.id), "
        "COALESCE(MAX(s.started_utc), l.created_utc) AS last FROM lots l LEFT JOIN devices d ON d.lot_id = l.id "
        "LEFT JOIN sweeps s ON s.device_id = d.id GROUP BY l.id ORDER BY last DESC, l.name LIMIT ?1 OFFSET ?2");
    Reset r{st};
    bind(st, 1, std::max<std::int64_t>(0, page.limit));
    bind(st, 2, std::max<std::int64_t>(0, page.offset));
    std::vector<LotSummary> out;
    for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
        if (rc != SQLITE_ROW) fail("list the lots", rc);
        out.push_back({text(st, 0), text(st, 1), text(st, 2), text(st, 5), sqlite3_column_int(st, 3), sqlite3_column_int(st, 4)});
    }
    return out;
}

std::vector<SweepRow> Store::sweeps_by_station(const std::string& station, const DateRange& range, const Page& page) {
    static const std::string sql = std::string("SELECT ") + kSweepColumns +
                                   " FROM stations st JOIN runs r ON r.station_id = st.id JOIN sweeps s ON s.run_id = r.id "
                                   "JOIN devices d ON d.id = s.device_id WHERE st.name = ?1 "
                                   "AND (?2 = '' OR s.started_utc >= ?2) AND (?3 = '' OR s.started_utc <= ?3) "
                                   "ORDER BY s.started_utc DESC, s.id DESC LIMIT ?4 OFFSET ?5";
    auto* st = prepare(sql.c_str());
    Reset r{st};
    bind(st, 1, station);
    bind(st, 2, range.from_utc);
    bind(st, 3, range.to_utc);
    bind(st, 4, std::max<std::int64_t>(0, page.limit));
    bind(st, 5, std::max<std::int64_t>(0, page.offset));
    return sweep_rows(st, "list the sweeps of station '" + station + "'");
}

}  // namespace tiltbench::db
