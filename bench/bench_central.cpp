// The lab's read API at lab scale, on this machine, against a PostgreSQL of
// its own (initdb + pg_ctl, fsync on):
//
//  1. 20 stations x 5,000 runs of 3 devices (300,000 sweeps, 10 points and
//     6 estimates, a verdict and a determination each) loaded into the lab database with
//     the central schema (central::migrate), the lab ids given as the
//     replicator's inserts would give them. 100,000 serials, each swept 3
//     times on different stations; 100 lots of 1,000 devices, every lot
//     on every station.
//  2. central::Lab's device history (what GET /devices/{serial}/history
//     asks) for random serials, and lot statistics (GET /lots/{lot}: the
//     members lab-wide, their estimates and retests, the statistics) for
//     random lots: medians and 90th percentiles. The figures (issue 34):
//     history < 2 ms, lot statistics < 30 ms.
//     Also the lots list's first page and the part's trend (every lot),
//     which read the lot summary (central schema 10): figures < 20 ms and
//     < 50 ms.
//  3. The peer: one prepared primary-key lookup by raw libpq, the floor of
//     a round trip on this machine.
//
//   build/bench/bench_central [stations=20] [runs=5000]
//   build/bench/bench_central 20 5000 explain 'SELECT ...' ...   (the statements' warm plans instead)
#include <libpq-fe.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "pg_server.hpp"
#include "tiltbench/central/central.hpp"
#include "tiltbench/central/lab.hpp"

using namespace tiltbench;
using clk = std::chrono::steady_clock;

namespace {

double since_ms(clk::time_point t0) { return std::chrono::duration<double, std::milli>(clk::now() - t0).count(); }

double quantile(std::vector<double> v, double q) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

// Station s's rows, made by the server (generate_series): run r (1..runs)
// is global run g = (r - 1) * stations + (s - 1) in time order; it sweeps
// serials 3g, 3g+1, 3g+2 (mod 100,000) of lot (3g mod 100,000) / 1,000.
void load(central::Connection& pg, int stations, int runs) {
    const std::string n = std::to_string(stations), R = std::to_string(runs);
    for (int s = 1; s <= stations; ++s) {
        const std::string st = "'bench-" + std::to_string(s) + "'", S = std::to_string(s);
        const std::string g = "((r - 1) * " + n + " + " + S + " - 1)";
        pg.exec("load station " + S,
                "BEGIN;"
                "INSERT INTO station_databases VALUES (" + st + ", md5(" + st + "), '2026-01-01T00:00:00Z');"
                "INSERT INTO stations VALUES (" + st + ", 1, " + st + ", '2026-01-01T00:00:00Z');"
                "INSERT INTO lots SELECT " + st + ", l + 1, 'LOT-' || lpad(l::text, 3, '0'), 'MA-100', '2026-01-01T00:00:00Z' "
                "  FROM generate_series(0, 99) l;"
                "INSERT INTO devices SELECT DISTINCT " + st + ", d + 1, 'SN' || lpad(d::text, 6, '0'), 'MA-100', '', '2026-01-01T00:00:00Z' "
                "  FROM generate_series(1, " + R + ") r, generate_series(0, 2) j, LATERAL (SELECT (3 * " + g + " + j) % 100000 AS d) x;"
                "INSERT INTO runs (station, id, station_id, fixture_id, operator, profile, config_json, config_hash, software_version, "
                "  started_utc, points_planned, lot_id, part_number, judged, git_commit, inclinometer_model, inclinometer_serial, "
                "  inclinometer_calibration_due, fixture_model, fixture_serial, fixture_calibration_due, calibration_override) "
                "SELECT " + st + ", r, 1, NULL, 'op', 'quick', '{}', md5(r::text), 'bench', "
                "  to_char(timestamp '2026-01-01' + " + g + " * interval '10 seconds', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), 10, "
                "  ((3 * " + g + ") % 100000) / 1000 + 1, 'MA-100', 1, 'abc', 'inc', 'I1', '', 'fx', 'F1', '', '' "
                "  FROM generate_series(1, " + R + ") r;"
                "INSERT INTO sweeps (station, id, run_id, device_id, channel, orientation_deg, status, reason, started_utc, "
                "  finished_utc, partner_sweep_id) "
                "SELECT " + st + ", 3 * (r - 1) + j + 1, r, (3 * " + g + " + j) % 100000 + 1, 'ch' || j, 0, 'completed', '', "
                "  to_char(timestamp '2026-01-01' + " + g + " * interval '10 seconds', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), "
                "  to_char(timestamp '2026-01-01' + " + g + " * interval '10 seconds' + interval '8 seconds', "
                "  'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), NULL FROM generate_series(1, " + R + ") r, generate_series(0, 2) j "
                "  ORDER BY r, j;"
                "INSERT INTO points SELECT " + st + ", w.id, k, -110 + 20 * k, -110 + 20 * k, 0.001, 2.5, 0.0001, 100, w.started_utc "
                "  FROM sweeps w, generate_series(0, 9) k WHERE w.station = " + st + ";"
                "INSERT INTO estimates SELECT " + st + ", w.id, e, 1, 0.3 + 0.2 * sin(w.id * 7 + length(e)), 0.01, '{}', 2.5, 1.0, 1, '', "
                "  NULL, NULL FROM sweeps w, unnest(ARRAY['sine_fit', 'analytical_fit', 'harmonic_fit', 'differential', "
                "  'reciprocal_differential', 'reversal']) e WHERE w.station = " + st + ";"
                "INSERT INTO verdicts SELECT " + st + ", w.id, CASE WHEN abs(0.3 + 0.2 * sin(w.id * 7 + 8)) <= 0.45 THEN 1 ELSE 0 END, "
                "  0.45, 'sine_fit', 0.3 + 0.2 * sin(w.id * 7 + 8), w.finished_utc, '', 'simple', NULL FROM sweeps w "
                "  WHERE w.station = " + st + ";"
                // Each sweep's determination as the engine makes one (its verdict's value and limit): a
                // serial's 3 sweeps on 3 stations make it a member of its lot 3 times, each replacing the last.
                "INSERT INTO determinations (station, id, device_id, lot_id, part_number, kind, state, reason, quantity, "
                "  value_deg, u_deg, expanded_u_deg, k, limit_deg, rule, false_accept_probability, estimator, sweep_ids, "
                "  sweep_id, run_id, supersedes, detail_json, decided_utc) "
                "SELECT " + st + ", w.id, w.device_id, r.lot_id, 'MA-100', 'single', "
                "  CASE WHEN abs(x.v) <= 0.45 THEN 'pass' ELSE 'fail' END, '', 'E', x.v, 0.01, 0.02, 2, 0.45, 'simple', NULL, "
                "  'sine_fit', w.id::text, w.id, w.run_id, NULL, '{}', w.finished_utc "
                "  FROM sweeps w JOIN runs r ON r.station = w.station AND r.id = w.run_id, "
                "  LATERAL (SELECT 0.3 + 0.2 * sin(w.id * 7 + 8) AS v) x WHERE w.station = " + st + " ORDER BY w.id;"
                "COMMIT;");
    }
    pg.exec("analyze", "ANALYZE");
}

}  // namespace

int main(int argc, char** argv) {
    const int stations = argc > 1 ? std::atoi(argv[1]) : 20;
    const int runs = argc > 2 ? std::atoi(argv[2]) : 5000;
    testing_support::PgServer server(/*fsync=*/true);
    auto pg = central::Connection::open(server.conninfo(), 600);
    central::migrate(pg);
    auto t0 = clk::now();
    load(pg, stations, runs);
    const auto counts = pg.query("count", "SELECT (SELECT COUNT(*) FROM runs), (SELECT COUNT(*) FROM sweeps), "
                                          "(SELECT COUNT(*) FROM points), (SELECT COUNT(*) FROM estimates)");
    std::printf("loaded %d stations x %d runs: %s runs, %s sweeps, %s points, %s estimates in %.1f s\n", stations, runs,
                counts.rows[0][0]->c_str(), counts.rows[0][1]->c_str(), counts.rows[0][2]->c_str(), counts.rows[0][3]->c_str(),
                since_ms(t0) / 1000);

    if (argc > 3 && std::string(argv[3]) == "explain") {  // each statement's plan, warm (the third run), to see where the time goes
        for (int i = 4; i < argc; ++i) {
            if (std::string(argv[i]).rfind("SELECT", 0) != 0 && std::string(argv[i]).rfind("EXECUTE", 0) != 0) {  // SET, PREPARE, CREATE INDEX: done, not explained
                pg.exec("prepare", argv[i]);
                continue;
            }
            for (int k = 0; k < 2; ++k) pg.query("warm", argv[i]);
            for (const auto& row : pg.query("explain", std::string("EXPLAIN (ANALYZE, BUFFERS) ") + argv[i]).rows)
                std::printf("%s\n", row[0]->c_str());
        }
        return 0;
    }
    central::Lab lab(pg);
    std::mt19937 rng(7);
    const int serials = std::min(100000, 3 * stations * runs);
    std::vector<double> hist_ms, lot_ms, peer_ms;
    std::size_t history_rows = 0, members = 0;
    for (int i = 0; i < 300; ++i) {
        char serial[16];
        std::snprintf(serial, sizeof serial, "SN%06d", static_cast<int>(rng() % static_cast<unsigned>(serials)));
        t0 = clk::now();
        history_rows += lab.device_history(serial).size();
        hist_ms.push_back(since_ms(t0));
    }
    for (int i = 0; i < 30; ++i) {
        char lot[16];
        std::snprintf(lot, sizeof lot, "LOT-%03d", static_cast<int>(rng() % static_cast<unsigned>(std::max(1, serials / 1000))));
        t0 = clk::now();
        const auto s = lab.lot_statistics(lot, {"sine_fit", "analytical_fit", "harmonic_fit", "differential",
                                                "reciprocal_differential", "reversal"});
        lot_ms.push_back(since_ms(t0));
        members += static_cast<std::size_t>(s.devices);
    }
    std::vector<double> lots_ms, trend_ms;
    std::size_t trend_lots = 0;
    int trend_devices = 0, page_devices = 0;
    for (int i = 0; i < 21; ++i) {
        t0 = clk::now();
        const auto page = lab.lots({});
        lots_ms.push_back(since_ms(t0));
        t0 = clk::now();
        const auto trend = lab.part_trend("MA-100");
        trend_ms.push_back(since_ms(t0));
        trend_lots = trend.size();
        trend_devices = page_devices = 0;
        for (const auto& t : trend) trend_devices += t.devices;
        for (const auto& l : page) page_devices += l.devices;
    }
    // The peer: a prepared primary-key lookup by raw libpq.
    PGconn* raw = PQconnectdb(server.conninfo().c_str());
    PQclear(PQprepare(raw, "pk", "SELECT lab_id, status FROM sweeps WHERE station = $1 AND id = $2", 2, nullptr));
    for (int i = 0; i < 300; ++i) {
        const std::string id = std::to_string(1 + rng() % static_cast<unsigned>(3 * runs));
        const char* v[2] = {"bench-1", id.c_str()};
        t0 = clk::now();
        PQclear(PQexecPrepared(raw, "pk", 2, v, nullptr, nullptr, 0));
        peer_ms.push_back(since_ms(t0));
    }
    PQfinish(raw);
    std::printf("device history:  median %.2f ms, p90 %.2f ms (%.1f sweeps each; figure < 2 ms)\n", quantile(hist_ms, 0.5),
                quantile(hist_ms, 0.9), static_cast<double>(history_rows) / 300.0);
    std::printf("lot statistics:  median %.2f ms, p90 %.2f ms (%.0f members each, 6 estimators; figure < 30 ms)\n",
                quantile(lot_ms, 0.5), quantile(lot_ms, 0.9), static_cast<double>(members) / 30.0);
    std::printf("lots list page (50 lots, %d members): median %.2f ms, p90 %.2f ms (figure < 20 ms)\n", page_devices,
                quantile(lots_ms, 0.5), quantile(lots_ms, 0.9));
    std::printf("part trend (%zu lots, %d members): median %.2f ms, p90 %.2f ms (figure < 50 ms)\n", trend_lots, trend_devices,
                quantile(trend_ms, 0.5), quantile(trend_ms, 0.9));
    std::printf("peer (raw libpq prepared primary-key lookup): median %.3f ms; history / peer %.1f, lot / peer %.0f\n",
                quantile(peer_ms, 0.5), quantile(hist_ms, 0.5) / quantile(peer_ms, 0.5), quantile(lot_ms, 0.5) / quantile(peer_ms, 0.5));
    return 0;
}
