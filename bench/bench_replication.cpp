// Replication at lab scale, on this machine, against a PostgreSQL of its own
// (initdb + pg_ctl, as the tests do; fsync on, as a lab database runs):
//
//  1. A station's SQLite with 1,000,000 points (3,334 runs of 3 sweeps of
//     100 points) made while its lab database was unreachable: a backlog of
//     1 M points in the outbox.
//  2. A sweep's point commit (3 devices' points in one transaction,
//     synchronous=FULL as the service commits), timed with the backlog
//     waiting and no replicator running: the baseline.
//  2b. Where a batch's time goes: read, sent and committed, deleted.
//  3. The replicator (binary COPY, central.hpp: apply) drains the backlog:
//     a. while the same commits go on, told a run sweeps (in_run: it keeps
//        to share_in_run of the time): the commit times during it (the
//        figure, issue 34: median less than 10 % above the baseline);
//     b. then idle, batch after batch: the drain rate (the figure: at
//        least 100,000 points/s).
//  4. The peer: the same points sent by one raw libpq COPY into a scratch
//     table without indexes, the ceiling of what the server takes here.
//
//  0. First, what the outbox's triggers cost a commit (replication off/on).
//
//   build/bench/bench_replication [points=1000000] [batch entries=the replicator's default]
#include <libpq-fe.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "pg_server.hpp"
#include "temp_dir.hpp"
#include "tiltbench/central/central.hpp"
#include "tiltbench/central/replicator.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using clk = std::chrono::steady_clock;

namespace {

double since_s(clk::time_point t0) { return std::chrono::duration<double>(clk::now() - t0).count(); }

double quantile(std::vector<double> v, double q) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

struct Sweep3 {
    std::int64_t run = 0;
    std::vector<std::int64_t> sweeps;
};

Sweep3 begin_run(db::Store& s, std::int64_t station, std::int64_t lot, int k) {
    db::RunInfo info;
    info.station_id = station;
    info.lot_id = lot;
    info.part_number = "MA-100";
    info.operator_name = "bench";
    info.profile = "paper";
    info.software_version = "bench";
    info.config_json = std::string(2000, 'c');  // about the size of a real effective config
    Sweep3 r;
    r.run = s.begin_run(info);
    for (int d = 0; d < 3; ++d)
        r.sweeps.push_back(s.begin_sweep({r.run, s.ensure_device("D" + std::to_string(k % 1000) + "-" + std::to_string(d), "MA-100"),
                                          "ch" + std::to_string(d), 0, std::nullopt, ""}));
    return r;
}

void commit_point(db::Store& s, const Sweep3& r, int seq) {
    std::vector<db::PointRow> pts;
    for (const auto sw : r.sweeps) pts.push_back({sw, seq, -110.0 + seq, -110.0 + seq + 0.00123, 0.0011, 2.512345678, 0.000321, 16, ""});
    s.add_points(pts);
}

// Commits a point every 20 ms (a fast sweep's pace), timing each, until `stop`.
std::vector<double> commit_times(db::Store& s, std::int64_t station, std::int64_t lot, const std::atomic<bool>& stop, std::size_t at_most) {
    std::vector<double> t;
    Sweep3 r = begin_run(s, station, lot, 999999);
    int seq = 0;
    while (!stop && t.size() < at_most) {
        if (seq == 200) {
            r = begin_run(s, station, lot, 999998);
            seq = 0;
        }
        const auto t0 = clk::now();
        commit_point(s, r, seq++);
        t.push_back(since_s(t0));
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return t;
}

}  // namespace

int main(int argc, char** argv) {
    const long points = argc > 1 ? std::stol(argv[1]) : 1000000;
    const std::int64_t batch_entries = argc > 2 ? std::stoll(argv[2]) : central::ReplicatorSettings{}.batch_entries;
    const int per_sweep = 100, runs = static_cast<int>((points + 3 * per_sweep - 1) / (3 * per_sweep));
    testing_support::PgServer pg(/*fsync=*/true);
    testing_support::TempDir dir("tiltbench-bench-repl");
    const auto path = (dir / "station.db").string();

    // 0. What the outbox costs a commit: the same commits with replication off, then on (a small database).
    {
        const auto small = (dir / "small.db").string();
        auto s0 = db::Store::open(small);
        const auto st0 = s0.ensure_station("bench-0");
        const auto lot0 = s0.ensure_lot("L-0", "MA-100");
        std::atomic<bool> never{false};
        const auto off = commit_times(s0, st0, lot0, never, 500);
        s0.set_replication("host=/nonexistent");
        const auto on = commit_times(s0, st0, lot0, never, 500);
        std::printf("point commit, replication off: median %.3f ms; on (outbox rows): median %.3f ms; ratio %.3f\n",
                    1e3 * quantile(off, 0.5), 1e3 * quantile(on, 0.5), quantile(on, 0.5) / quantile(off, 0.5));
    }

    // 1. The backlog.
    auto t0 = clk::now();
    std::int64_t station = 0, lot = 0;
    {
        db::OpenOptions o;
        o.durable = false;  // the load only
        auto s = db::Store::open(path, o);
        s.set_replication(pg.conninfo());
        station = s.ensure_station("bench-a");
        lot = s.ensure_lot("L-1", "MA-100");
        for (int k = 0; k < runs; ++k) {
            const auto r = begin_run(s, station, lot, k);
            for (int p = 0; p < per_sweep; ++p) commit_point(s, r, p);
            s.set_status(r.sweeps[0], db::SweepStatus::aborted, "bench");
        }
    }
    auto s = db::Store::open(path);  // synchronous=FULL, as the service
    auto backlog = s.outbox_lag().rows;
    std::printf("backlog: %lld outbox entries (%d runs, %ld points) made in %.1f s\n", static_cast<long long>(backlog), runs,
                static_cast<long>(runs) * 3 * per_sweep, since_s(t0));

    // 2. Baseline commits: the backlog waiting, no replicator.
    std::atomic<bool> never{false};
    const auto base = commit_times(s, station, lot, never, 500);
    std::printf("point commit, no replicator:   median %.3f ms, p90 %.3f ms (%zu commits)\n", 1e3 * quantile(base, 0.5),
                1e3 * quantile(base, 0.9), base.size());

    // 2b. Where a batch's time goes: 10 batches by hand (the replicator's
    // size), each step timed: read the outbox, send and commit in
    // the lab database, delete the sent entries at the station.
    {
        auto conn = central::Connection::open(pg.conninfo(), 60);
        central::migrate(conn);
        double read_s = 0, apply_s = 0, sent_s = 0;
        std::int64_t entries = 0;
        for (int i = 0; i < 10; ++i) {
            auto t = clk::now();
            const auto b = s.outbox_batch(batch_entries);
            read_s += since_s(t);
            t = clk::now();
            central::apply(conn, "bench-a", b);
            apply_s += since_s(t);
            t = clk::now();
            s.outbox_sent(b.last_seq);
            sent_s += since_s(t);
            entries += b.entries;
        }
        backlog -= entries;
        std::printf("a batch of %lld entries: read %.1f ms, sent and committed %.1f ms, deleted %.1f ms (means of 10)\n",
                    static_cast<long long>(entries / 10), 100 * read_s, 100 * apply_s, 100 * sent_s);
    }

    // 3. The drain, with the same commits beside it.
    central::ReplicatorSettings rs;
    rs.conninfo = pg.conninfo();
    rs.station = "bench-a";
    rs.database_path = path;
    rs.idle_s = 0.05;
    rs.batch_entries = batch_entries;
    central::Replicator rep(rs);
    // 3a. While a run sweeps (the service says so: in_run), the drain keeps
    // to its share of the time, the commits beside it: until a quarter of
    // the backlog is sent.
    std::atomic<bool> stop_commits{false};
    std::vector<double> during;
    std::thread committer([&] { during = commit_times(s, station, lot, stop_commits, std::size_t(1) << 30); });
    rep.in_run(true);
    t0 = clk::now();
    rep.start();
    const auto sent_now = [&] {
        const auto st = rep.status();
        if (!st.last_error.empty()) std::printf("  replicator: %s\n", st.last_error.c_str());
        return st.sent_rows;
    };
    while (sent_now() < backlog / 4) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const double in_run_s = since_s(t0);
    const auto in_run_rows = rep.status().sent_rows;
    stop_commits = true;
    committer.join();
    // 3b. Idle: the rest of the backlog, batch after batch.
    rep.in_run(false);
    t0 = clk::now();
    double drain_s = 0;
    for (;;) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        const auto st = rep.status();
        if (st.sent_rows >= backlog && st.backlog_rows < 50) {  // caught up: what is left is the last commits' points
            drain_s = since_s(t0);
            break;
        }
    }
    const auto idle_rows = rep.status().sent_rows - in_run_rows;
    rep.stop();
    const double points_per_row = static_cast<double>(runs) * 3 * per_sweep / static_cast<double>(backlog);
    std::printf("drain while a run sweeps (share %.2f): %lld rows in %.1f s: %.0f rows/s, %.0f points/s\n", rs.share_in_run,
                static_cast<long long>(in_run_rows), in_run_s, static_cast<double>(in_run_rows) / in_run_s,
                points_per_row * static_cast<double>(in_run_rows) / in_run_s);
    std::printf("point commit, while draining:  median %.3f ms, p90 %.3f ms (%zu commits); median ratio %.3f (figure < 1.10)\n",
                1e3 * quantile(during, 0.5), 1e3 * quantile(during, 0.9), during.size(), quantile(during, 0.5) / quantile(base, 0.5));
    std::printf("drain, idle: %lld rows in %.1f s: %.0f rows/s, %.0f points/s (figure >= 100,000 points/s)\n",
                static_cast<long long>(idle_rows), drain_s, static_cast<double>(idle_rows) / drain_s,
                points_per_row * static_cast<double>(idle_rows) / drain_s);
    const double idle_points_per_s = points_per_row * static_cast<double>(idle_rows) / drain_s;

    // 4. The peer: the same number of points through one COPY.
    PGconn* c = PQconnectdb(pg.conninfo().c_str());
    PQclear(PQexec(c, "CREATE TABLE points_copy (LIKE points)"));
    t0 = clk::now();
    PQclear(PQexec(c, "COPY points_copy FROM STDIN"));
    std::string chunk;
    const long n = static_cast<long>(runs) * 3 * per_sweep;
    for (long k = 0; k < n; ++k) {
        char row[200];
        std::snprintf(row, sizeof row, "bench-a\t%ld\t%ld\t%.17g\t%.17g\t0.0011\t2.512345678\t0.000321\t16\t2026-12-17T20:00:00.000Z\n",
                      k / per_sweep + 10000000, k % per_sweep, -110.0 + static_cast<double>(k % per_sweep),
                      -110.0 + static_cast<double>(k % per_sweep) + 0.00123);
        chunk += row;
        if (chunk.size() > (1 << 16) || k + 1 == n) {
            PQputCopyData(c, chunk.data(), static_cast<int>(chunk.size()));
            chunk.clear();
        }
    }
    PQputCopyEnd(c, nullptr);
    PQclear(PQgetResult(c));
    const double copy_s = since_s(t0);
    PQfinish(c);
    std::printf("peer, one raw COPY of %ld points into a table without indexes: %.1f s, %.0f points/s; the idle drain reaches %.3f of it\n",
                n, copy_s, static_cast<double>(n) / copy_s, idle_points_per_s / (static_cast<double>(n) / copy_s));
    return 0;
}
