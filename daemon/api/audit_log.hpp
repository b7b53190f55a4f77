// The API's audit log: its own connection to the database, under its own
// lock, and what the database refused of it (a full disk, a lock held too
// long): kept in order and written before anything newer, by the next entry
// or the service loop's tick (write_kept), so a refusal loses no entry.
#pragma once

#include <cstddef>
#include <deque>
#include <mutex>

#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon {

class AuditLog {
public:
    explicit AuditLog(db::Store store) : store_(std::move(store)) {}
    // f(store) under the log's lock: its connection, for the API's other
    // writes that are not the engine's (a review of a determination).
    template <class F>
    decltype(auto) with_store(F&& f) {
        std::lock_guard<std::mutex> lock(mu_);
        return f(store_);
    }
    // Records `a`, stamped now unless it has a time, after whatever is kept.
    void add(db::AuditEntry a);
    // Writes what is kept; how many entries are still kept.
    std::size_t write_kept();
    std::size_t kept() const;

    static constexpr std::size_t kMaxKept = 10000;  // beyond: an entry is logged, not kept

private:
    void write_kept_locked();
    mutable std::mutex mu_;
    db::Store store_;
    std::deque<db::AuditEntry> kept_;
    bool refusing_ = false;  // the last write was refused (logged once until one succeeds)
};

}  // namespace tiltbench::daemon
