// Replication at lab scale, on this machine, against a PostgreSQL of its own
// (initdb + pg_ctl, as the tests do; fsync on, as a lab database runs):
//
//  1. A station's SQLite with 1,000,000 points (3,334 runs of 3 sweeps of
//     100 points) made while its lab database was unreachable: a backlog of
//     1 M points in the outbox.
//  2. A sweep's point commit (3 devices' points in one transaction,
//     synchronous=FULL as the service commits), timed with the backlog
//     waiting and no replicator running: the baseline.
//  3. The replicator drains the backlog while the same commits go on: the
//     drain rate (points/s, the figure: >= 5,000) and the commit times
//     during it (the figure: median no more than 10 % above the baseline).
//  4. The peer: the same points sent by one raw libpq COPY into a scratch
//     table, the ceiling of what the server takes on this machine.
//
//  0. First, what the outbox's triggers cost a commit (replication off/on).
//
//   build/bench/bench_replication [points=1000000]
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
    const auto backlog = s.outbox_lag().rows;
    std::printf("backlog: %lld outbox entries (%d runs, %ld points) made in %.1f s\n", static_cast<long long>(backlog), runs,
                static_cast<long>(runs) * 3 * per_sweep, since_s(t0));

    // 2. Baseline commits: the backlog waiting, no replicator.
    std::atomic<bool> never{false};
    const auto base = commit_times(s, station, lot, never, 500);
    std::printf("point commit, no replicator:   median %.3f ms, p90 %.3f ms (%zu commits)\n", 1e3 * quantile(base, 0.5),
                1e3 * quantile(base, 0.9), base.size());

    // 3. The drain, with the same commits beside it.
    central::ReplicatorSettings rs;
    rs.conninfo = pg.conninfo();
    rs.station = "bench-a";
    rs.database_path = path;
    rs.idle_s = 0.05;
    central::Replicator rep(rs);
    std::atomic<bool> caught_up{false};
    std::vector<double> during;
    std::thread committer([&] { during = commit_times(s, station, lot, caught_up, std::size_t(1) << 30); });
    t0 = clk::now();
    rep.start();
    double drain_s = 0;
    for (;;) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        const auto st = rep.status();
        if (!st.last_error.empty()) std::printf("  replicator: %s\n", st.last_error.c_str());
        // Caught up: what is left is the committer's last few points.
        if (st.sent_rows >= backlog && st.backlog_rows < 50) {
            drain_s = since_s(t0);
            break;
        }
    }
    caught_up = true;
    committer.join();
    const auto sent = rep.status().sent_rows;
    rep.stop();
    std::printf("drain: %lld rows (%ld points) in %.1f s: %.0f rows/s, %.0f points/s\n", static_cast<long long>(sent),
                static_cast<long>(runs) * 3 * per_sweep, drain_s, static_cast<double>(sent) / drain_s,
                static_cast<double>(runs) * 3 * per_sweep / drain_s);
    std::printf("point commit, while draining:  median %.3f ms, p90 %.3f ms (%zu commits); median ratio %.3f\n",
                1e3 * quantile(during, 0.5), 1e3 * quantile(during, 0.9), during.size(), quantile(during, 0.5) / quantile(base, 0.5));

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
    std::printf("peer, one raw COPY of %ld points: %.1f s, %.0f points/s; the replicator reaches %.2f of it\n", n, copy_s,
                static_cast<double>(n) / copy_s, copy_s / drain_s);
    return 0;
}
