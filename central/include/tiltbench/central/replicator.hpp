// A station's replicator: a thread that sends the station's outbox
// (db/migrations/007_outbox.sql) to the lab's PostgreSQL, batch by batch,
// each in one PostgreSQL transaction (central.hpp: apply), and deletes the
// entries only once PostgreSQL committed them. A batch cut off by a crash
// is sent again; PostgreSQL keeps each row once.
//
// It has its own connection to the station's SQLite (WAL: it never holds a
// sweep's commit up for longer than deleting the entries it sent), and it
// never stops a sweep: with the lab database down it waits, from
// retry_min_s doubling up to retry_max_s, and tries again, while the
// outbox holds the backlog on the station's disk.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace tiltbench::central {

struct ReplicatorSettings {
    std::string conninfo;       // libpq's ("host=lab-db dbname=tiltbench user=bench-a"); the password from the libpq environment
    std::string station;        // the station's name: its key in the lab database
    std::string database_path;  // the station's SQLite file
    double timeout_s = 10;      // to connect, and for each statement
    std::int64_t batch_entries = 20000;  // outbox entries a batch (bench_replication: 20,000 drain twice as fast as 5,000)
    double idle_s = 0.25;  // how soon an empty outbox is looked at again (wake() sooner)
    double retry_min_s = 0.5, retry_max_s = 30;
    // While a run sweeps (in_run(true)), the share of the time it sends: after
    // a batch that took t it rests t (1 - share) / share, so a backlog drains
    // behind the sweep's own commits (each batch's reads, fsyncs and the lab
    // server's work cost a point commit time on the same disk and cores);
    // idle, it sends batch after batch.
    double share_in_run = 0.25;
    // Where it says what happened: connected, lost, refused (not every retry). level: 3 error, 4 warning, 6 info.
    std::function<void(int level, const std::string& message)> log;
};

struct ReplicationStatus {
    bool running = false, connected = false;
    std::string server;                // as libpq resolved it; the connection string before the first connection
    // Outbox entries not yet sent, as of the replicator's last look: after
    // each batch, and at most idle_s (1 s while it waits to retry) old.
    std::int64_t backlog_rows = 0;
    std::optional<double> oldest_age_s;  // of the oldest of them
    std::int64_t sent_rows = 0, sent_batches = 0, failures = 0;  // sent_rows: outbox entries, as backlog_rows
    std::string last_error;            // the latest failure ("" since the last batch went)
    std::optional<double> last_sent_unix_s;
};

class Replicator {
public:
    explicit Replicator(ReplicatorSettings settings);
    ~Replicator();  // stops
    Replicator(const Replicator&) = delete;
    Replicator& operator=(const Replicator&) = delete;

    void start();
    void stop();  // within about 50 ms, a statement under way cut off (PostgreSQL rolls it back)
    void wake();  // rows were committed: look now
    void in_run(bool sweeping);  // a run sweeps (share_in_run) or not
    ReplicationStatus status() const;

private:
    struct State;
    std::unique_ptr<State> s_;
};

}  // namespace tiltbench::central
