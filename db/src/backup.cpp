// Store::backup_to: SQLite's online backup into a temporary file, checked,
// synced and renamed into place.
#include <fcntl.h>
#include <sqlite3.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "tiltbench/db/store.hpp"

namespace tiltbench::db {

namespace {

// fsync of a file or a folder by path: the copy's bytes, then its name, reach the disk.
void sync_path(const std::string& path, const std::string& what) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0 || ::fsync(fd) != 0) {
        const std::string why = std::strerror(errno);
        if (fd >= 0) ::close(fd);
        throw StoreError(what + ": fsync " + path + ": " + why);
    }
    ::close(fd);
}

class Destination {
public:
    explicit Destination(const std::string& path) {
        const int rc = sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
        if (rc != SQLITE_OK) {
            // A failed open still holds a handle (SQLite's rule): closed here, as no destructor runs.
            const std::string why = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
            close();
            throw StoreError("back up the database to " + path + ": " + why, rc);
        }
    }
    ~Destination() { close(); }
    Destination(const Destination&) = delete;
    Destination& operator=(const Destination&) = delete;
    sqlite3* get() const { return db_; }
    void close() {
        if (db_) sqlite3_close_v2(db_);
        db_ = nullptr;
    }

private:
    sqlite3* db_ = nullptr;
};

}  // namespace

Store::Backup Store::backup_to(const std::string& path) {
    namespace fs = std::filesystem;
    const std::string what = "back up the database to " + path;
    const std::string part = path + ".part";
    std::error_code ec;
    fs::remove(part, ec);  // a cut-off earlier attempt
    Backup out;
    try {
        Destination dest(part);
        sqlite3_backup* b = sqlite3_backup_init(dest.get(), "main", db_, "main");
        if (!b) throw StoreError(what + ": " + sqlite3_errmsg(dest.get()), sqlite3_extended_errcode(dest.get()));
        // Every page in one step: one read transaction on the source, so the copy is one commit's
        // state; writers in WAL mode go on meanwhile. Busy or locked: wait and try again.
        int rc;
        for (int tries = 0;; ++tries) {
            rc = sqlite3_backup_step(b, -1);
            if ((rc != SQLITE_BUSY && rc != SQLITE_LOCKED) || tries >= 500) break;
            sqlite3_sleep(10);
        }
        out.pages = sqlite3_backup_pagecount(b);
        const int finished = sqlite3_backup_finish(b);
        if (rc != SQLITE_DONE) throw StoreError(what + ": " + sqlite3_errstr(rc), rc);
        if (finished != SQLITE_OK) throw StoreError(what + ": " + sqlite3_errmsg(dest.get()), finished);
        // A standalone file: no -wal beside it to copy or lose.
        char* err = nullptr;
        if (sqlite3_exec(dest.get(), "PRAGMA journal_mode = DELETE", nullptr, nullptr, &err) != SQLITE_OK) {
            const std::string msg = err ? err : "?";
            sqlite3_free(err);
            throw StoreError(what + ": " + msg);
        }
        dest.close();
        OpenOptions o;
        o.read_only = true;
        o.check = false;
        auto copy = Store::open(part, o);
        const auto found = copy.integrity_check(true);
        if (found != "ok") throw StoreError(what + ": the copy fails the integrity check: " + found);
        out.schema_version = copy.schema_version();
    } catch (...) {
        fs::remove(part, ec);
        throw;
    }
    sync_path(part, what);
    fs::rename(part, path, ec);
    if (ec) {
        fs::remove(part, ec);
        throw StoreError(what + ": rename " + part + ": " + ec.message());
    }
    const auto dir = fs::path(path).parent_path();
    sync_path(dir.empty() ? "." : dir.string(), what);
    out.bytes = static_cast<std::int64_t>(fs::file_size(path, ec));
    return out;
}

}  // namespace tiltbench::db
