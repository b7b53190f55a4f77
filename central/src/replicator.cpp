#include "tiltbench/central/replicator.hpp"

#include <tiltbench/core/worker.hpp>
#include <tiltbench/db/store.hpp>

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <future>
#include <mutex>
#include <thread>

#include "tiltbench/central/central.hpp"

namespace tiltbench::central {

namespace {

// The server's own limits on this session. A connection the network cut can
// live on at the server long after the client gave up on it (until TCP
// keepalive, hours), idle in its transaction and holding the row locks of
// the batch it was writing: every later batch of this station would wait on
// them. Idle in a transaction longer than a few statement deadlines, the
// server ends such a session itself; a statement (a lock wait) ends at the
// deadline the client keeps too.
void limit_session(Connection& pg, double timeout_s) {
    const auto ms = [](double s) { return std::to_string(static_cast<long long>(s * 1000.0)); };
    pg.exec("limit the session's statements", "SET statement_timeout = " + ms(timeout_s));
    pg.exec("limit the session's idle transactions", "SET idle_in_transaction_session_timeout = " + ms(3.0 * timeout_s));
    // A COPY straight into a table waits for no lock longer (central.cpp: apply_table).
    pg.exec("limit the session's lock waits", "SET lock_timeout = " + ms(0.25 * timeout_s));
}

}  // namespace

struct Replicator::State {
    ReplicatorSettings settings;
    core::Worker worker;
    std::atomic<bool> sweeping{false};  // in_run
    mutable std::mutex mu;  // guards status
    ReplicationStatus status;

    void say(int level, const std::string& m) const {
        if (settings.log) settings.log(level, m);
    }
    // Waits up to `seconds`, or until woken or stopped; false when stopped.
    // With the store, the lag is noted again every second of it (a long
    // wait for the lab database does not leave /health's backlog behind).
    bool rest(double seconds, db::Store* store = nullptr) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
        for (;;) {
            const double left = std::chrono::duration<double>(until - std::chrono::steady_clock::now()).count();
            if (left <= 0 || !worker.rest(std::min(left, store ? 1.0 : left))) return !worker.stopping();
            if (!store) return true;
            if (std::chrono::steady_clock::now() >= until) return true;
            try {
                note_lag(*store);
            } catch (const db::StoreError&) {
            }
        }
    }
    void note_lag(db::Store& store) {
        const auto lag = store.outbox_lag();
        const double now = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
        std::lock_guard<std::mutex> lock(mu);
        status.backlog_rows = lag.rows;
        status.oldest_age_s = lag.oldest_queued_s ? std::optional<double>(std::max(0.0, now - *lag.oldest_queued_s)) : std::nullopt;
    }
    void failed(const std::string& why) {
        std::lock_guard<std::mutex> lock(mu);
        ++status.failures;
        status.connected = false;
        status.last_error = why;
    }
    // While a run sweeps: rests (1 - share) / share of what the batch took,
    // woken only by a stop (a commit's wake() does not cut it short).
    void behind_the_sweep(std::chrono::steady_clock::duration took) {
        const double share = std::clamp(settings.share_in_run, 0.01, 1.0);
        const auto until = std::chrono::steady_clock::now() +
                           std::chrono::duration_cast<std::chrono::steady_clock::duration>(took * ((1 - share) / share));
        for (;;) {
            const double left = std::chrono::duration<double>(until - std::chrono::steady_clock::now()).count();
            if (left <= 0 || worker.stopping()) return;
            worker.rest(left);
        }
    }
    db::Store open_store() const;
    void connect(std::optional<Connection>& pg, const std::string& database_id);
    void sent(const db::OutboxBatch& batch);
    void run();
};

db::Store Replicator::State::open_store() const {
    db::OpenOptions o;
    o.check = false;             // the service checked the file when it opened it
    o.mark_interrupted = false;  // the service's running sweeps are its own
    return db::Store::open(settings.database_path, o);
}

void Replicator::State::connect(std::optional<Connection>& pg, const std::string& database_id) {
    pg.emplace(Connection::open(settings.conninfo, settings.timeout_s, &worker.stop_flag()));
    limit_session(*pg, settings.timeout_s);  // before the migrations too: a cut one would hold their lock
    migrate(*pg);
    claim_station(*pg, settings.station, database_id);
    {
        std::lock_guard<std::mutex> lock(mu);
        status.connected = true;
        status.server = pg->server();
    }
    say(6, "replication: connected to the lab database at " + pg->server() + " as station " + settings.station);
}

void Replicator::State::sent(const db::OutboxBatch& batch) {
    const double now = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    std::lock_guard<std::mutex> lock(mu);
    status.sent_rows += batch.entries;  // outbox entries, as the backlog counts them
    ++status.sent_batches;
    status.last_error.clear();
    status.last_sent_unix_s = now;
}

// Batch after batch: while one is in flight to the lab database, the next
// is read ahead on a second connection to the station's SQLite (the entries
// after it); a batch that failed drops the one read ahead, and the outbox is
// read again from its oldest entry.
void Replicator::State::run() {
    // Behind the sweeps: the drain is work that can wait, a point's commit
    // is not (Linux: a thread's own nice value).
    setpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()), 10);
    std::optional<db::Store> store, ahead_store;
    std::future<db::OutboxBatch> ahead;
    std::optional<Connection> pg;
    std::string database_id, said;  // said: the last failure logged, so a retry loop logs it once
    double retry_s = settings.retry_min_s;
    const auto drop_ahead = [&] {
        if (!ahead.valid()) return;
        try {
            ahead.get();
        } catch (const db::StoreError&) {
            ahead_store.reset();
        }
    };
    const auto fail = [&](const std::string& why) {
        drop_ahead();
        failed(why);
        if (why != said) say(3, "replication to the lab database: " + why + " (trying again, backlog kept on the station)");
        said = why;
        pg.reset();
        rest(retry_s, store ? &*store : nullptr);
        retry_s = std::min(settings.retry_max_s, retry_s * 2);
    };
    while (!worker.stopping()) {
        try {
            if (!store) {
                store.emplace(open_store());
                database_id = store->database_id();
            }
            note_lag(*store);
            const auto began = std::chrono::steady_clock::now();
            auto batch = ahead.valid() ? ahead.get() : store->outbox_batch(settings.batch_entries);
            if (batch.entries == 0) {
                rest(settings.idle_s);
                continue;
            }
            if (!pg) connect(pg, database_id);
            if (!ahead_store) ahead_store.emplace(open_store());
            ahead = std::async(std::launch::async, [this, &ahead_store, after = batch.last_seq] {
                return ahead_store->outbox_batch(settings.batch_entries, after);
            });
            apply(*pg, settings.station, batch);
            // PostgreSQL committed the batch: only now are its entries gone from the outbox.
            store->outbox_sent(batch.last_seq);
            note_lag(*store);
            sent(batch);
            if (!said.empty()) say(6, "replication: sending again to " + pg->server());
            said.clear();
            retry_s = settings.retry_min_s;
            if (sweeping.load()) behind_the_sweep(std::chrono::steady_clock::now() - began);
        } catch (const PgError& e) {
            if (worker.stopping()) break;
            fail(e.what());
        } catch (const db::StoreError& e) {
            if (worker.stopping()) break;
            drop_ahead();  // the read ahead finished before its connection goes
            store.reset();
            ahead_store.reset();
            fail(std::string("the station's database: ") + e.what());
        }
    }
    drop_ahead();
    std::lock_guard<std::mutex> lock(mu);
    status.running = false;
    status.connected = false;
}

Replicator::Replicator(ReplicatorSettings settings) : s_(std::make_unique<State>()) {
    s_->settings = std::move(settings);
    s_->status.server = s_->settings.conninfo;  // until libpq has resolved it (the config allows no password in it)
}

Replicator::~Replicator() { stop(); }

void Replicator::start() {
    {
        std::lock_guard<std::mutex> lock(s_->mu);
        s_->status.running = true;
    }
    s_->worker.start([this] { s_->run(); });
}

void Replicator::stop() { s_->worker.stop(); }

void Replicator::wake() { s_->worker.wake(); }

void Replicator::in_run(bool sweeping) { s_->sweeping = sweeping; }

ReplicationStatus Replicator::status() const {
    std::lock_guard<std::mutex> lock(s_->mu);
    return s_->status;
}

}  // namespace tiltbench::central
