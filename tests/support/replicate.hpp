// Test helper: a replicator's settings for a test (short deadlines and
// retries, several batches for any test's history), and waiting until a
// station's outbox is sent.
#pragma once

#include <chrono>
#include <string>
#include <thread>

#include "raw_db.hpp"
#include "tiltbench/central/replicator.hpp"

namespace tiltbench::testing_support {

inline central::ReplicatorSettings replicator_settings(const std::string& conninfo, const std::string& station,
                                                       const std::string& db_path) {
    central::ReplicatorSettings s;
    s.conninfo = conninfo;
    s.station = station;
    s.database_path = db_path;
    s.timeout_s = 2;
    s.idle_s = 0.02;
    s.retry_min_s = 0.05;
    s.retry_max_s = 0.5;
    s.batch_entries = 500;
    return s;
}

inline std::int64_t outbox_rows(const std::string& db_path) { return std::stoll(RawDb(db_path).value("SELECT COUNT(*) FROM outbox")); }

// Until the station's outbox is empty (read in its SQLite: the status's
// backlog is as of the replicator's last look) and the last batch went
// without an error (true), or 60 s.
inline bool drained(const central::Replicator& r, const std::string& db_path) {
    for (int i = 0; i < 6000; ++i) {
        const auto st = r.status();
        if (st.sent_batches > 0 && st.last_error.empty() && outbox_rows(db_path) == 0) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
}

}  // namespace tiltbench::testing_support
