// Test helper: a station's record made through the Store as the service
// makes it (a lot, devices, runs of sweeps with points, estimates and
// verdicts, a reversal pair's fixture offset, audit entries, a campaign),
// with numbers that are not round (every digit of a double must travel),
// and the comparison of a station's SQLite with the lab database's rows.
#pragma once

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cstdint>
#include <memory>
#include <random>
#include <string>

#include "raw_db.hpp"
#include "tiltbench/central/pg.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::testing_support {

struct HistoryShape {
    int runs = 3, devices = 2, points = 5;
    std::uint32_t seed = 1;
    std::string lot = "L-1", part = "MA-100";
};

// Appends `shape.runs` runs to the store (as station `station`); the sweeps made.
inline std::vector<std::int64_t> add_history(db::Store& s, const std::string& station, const HistoryShape& shape) {
    std::mt19937 rng(shape.seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    const auto st = s.ensure_station(station);
    const auto fx = s.ensure_fixture(st, "fixture-1");
    const auto lot = s.ensure_lot(shape.lot, shape.part);
    std::vector<std::int64_t> made;
    const auto campaign = s.create_campaign(st, {0, 180}, "{\"lot\": \"" + shape.lot + "\"}");
    for (int r = 0; r < shape.runs; ++r) {
        db::RunInfo info;
        info.station_id = st;
        info.fixture_id = fx;
        info.lot_id = lot;
        info.part_number = shape.part;
        info.operator_name = "op";
        info.profile = "paper";
        info.software_version = "0.1.0";
        info.points_planned = shape.points;
        const auto run = s.begin_run(info);
        std::vector<db::Store::SweepCompletion> done;
        std::vector<std::int64_t> sweeps;
        for (int d = 0; d < shape.devices; ++d) {
            const std::string serial = station + "-D" + std::to_string(d);
            const auto dev = s.ensure_device(serial, shape.part);
            sweeps.push_back(s.begin_sweep({run, dev, "ch" + std::to_string(d), r % 2 ? 180 : 0, std::nullopt, ""}));
        }
        if (r < 2) s.add_campaign_run(campaign, r, run);
        if (r == 0) {  // a sweep's status moves on: interrupted, resumed
            s.set_status(sweeps[0], db::SweepStatus::interrupted, "the service stopped during the sweep");
            s.resume_sweep(sweeps[0]);
        }
        for (int k = 0; k < shape.points; ++k) {
            std::vector<db::PointRow> pts;
            for (const auto sw : sweeps) {
                const double a = -110.0 + 200.0 * k / std::max(1, shape.points - 1);
                pts.push_back({sw, k, a, a + 0.01 * u(rng), 0.001 + 1e-4 * u(rng), 2.5 + 0.987654321 * u(rng), 1e-4 * (1.5 + u(rng)),
                               16, ""});
            }
            s.add_points(pts);
        }
        for (const auto sw : sweeps) {
            db::Store::SweepCompletion c;
            c.sweep_id = sw;
            db::EstimateRow e;
            e.estimator = "sine_fit";
            e.ok = true;
            e.misalignment_deg = 0.3 + 0.1 * u(rng);
            e.uncertainty_deg = 0.01 + 0.001 * u(rng);
            e.offset_v = 2.5 + 1e-3 * u(rng);
            e.sensitivity_v_per_g = 1.0 + 1e-3 * u(rng);
            e.informative = true;
            db::EstimateRow p = e;
            p.estimator = "peak_search";
            p.ok = false;
            p.misalignment_deg.reset();
            c.estimates = {e, p};
            db::Verdict v;
            v.pass = true;
            v.limit_deg = 0.5;
            v.estimator = "sine_fit";
            v.misalignment_deg = e.misalignment_deg;
            c.verdict = v;
            done.push_back(c);
            made.push_back(sw);
        }
        std::vector<db::Determination> judged;  // schema 8 on: each device's determination, with the sweeps
        if (s.schema_version() >= 8)
            for (std::size_t d = 0; d < done.size(); ++d) {
                db::Determination j;
                j.device_id = s.sweep(done[d].sweep_id).device_id;
                j.lot_id = lot;
                j.run_id = run;
                j.part_number = shape.part;
                j.kind = db::DeterminationKind::single;
                j.state = d % 2 ? db::DeterminationState::no_verdict : db::DeterminationState::pass;
                j.reason = d % 2 ? "within U of the limit" : "";
                j.value_deg = done[d].estimates[0].misalignment_deg;
                j.u_deg = done[d].estimates[0].uncertainty_deg;
                j.expanded_u_deg = 2.01 * *j.u_deg;
                j.k = 2.01;
                j.limit_deg = 0.5;
                j.rule = "guard_band";
                if (d % 2 == 0) j.false_accept_probability = 1e-7 * (1.5 + u(rng));
                j.estimator = "sine_fit";
                j.sweep_ids = {done[d].sweep_id};
                j.sweep_id = done[d].sweep_id;
                judged.push_back(j);
            }
        s.complete_sweeps(done, std::nullopt, "", judged);
        if (r % 2 == 1) {  // a reversal pair with the run before: the fixture's offset (the fixture row changes)
            db::FixtureOffset o;
            o.fixture_id = fx;
            o.offset_deg = 0.01 * u(rng);
            o.uncertainty_deg = 0.002 + 1e-4 * u(rng);
            o.sweep_id = sweeps[0];
            o.partner_sweep_id = made[made.size() - 2 * sweeps.size()];
            s.record_fixture_offset(o);
        }
        db::AuditEntry a;
        a.client = "127.0.0.1:5000";
        a.action = "POST /api/v1/sweeps";
        a.run_id = run;
        a.status = 201;
        s.add_audit(a);
    }
    s.end_campaign(campaign, "completed", "");
    return made;
}

// Every replicated table of the station's SQLite at `db_path` against the
// lab database's rows of `station`: the same rows, each once, every value
// the same (reals exactly: PostgreSQL's text reads back as the same double).
inline void expect_replicated(const std::string& db_path, central::Connection& pg, const std::string& station) {
    RawDb raw(db_path);
    for (const auto& t : db::replicated_tables()) {
        std::string order;
        for (const auto& k : t.key) order += (order.empty() ? "" : ", ") + k;
        sqlite3_stmt* st = nullptr;
        ASSERT_EQ(sqlite3_prepare_v2(raw.db, ("SELECT * FROM " + t.name + " ORDER BY " + order).c_str(), -1, &st, nullptr), SQLITE_OK);
        const std::unique_ptr<sqlite3_stmt, int (*)(sqlite3_stmt*)> finalize(st, sqlite3_finalize);  // an ASSERT returns early
        const int n = sqlite3_column_count(st);
        std::string cols;
        for (int c = 0; c < n; ++c) cols += std::string(c ? ", " : "") + "\"" + sqlite3_column_name(st, c) + "\"";
        const auto rows = pg.query("read " + t.name, "SELECT " + cols + " FROM " + t.name + " WHERE station = $1 ORDER BY " + order,
                                   {station});
        std::size_t i = 0;
        for (; sqlite3_step(st) == SQLITE_ROW; ++i) {
            ASSERT_LT(i, rows.rows.size()) << t.name << ": the lab database has fewer rows than station " << station;
            for (int c = 0; c < n; ++c) {
                const auto& got = rows.rows[i][static_cast<std::size_t>(c)];
                const std::string where = t.name + " row " + std::to_string(i) + " column " + sqlite3_column_name(st, c);
                switch (sqlite3_column_type(st, c)) {
                case SQLITE_NULL:
                    EXPECT_FALSE(got.has_value()) << where;
                    break;
                case SQLITE_INTEGER:
                    EXPECT_EQ(got, std::to_string(sqlite3_column_int64(st, c))) << where;
                    break;
                case SQLITE_FLOAT:
                    ASSERT_TRUE(got.has_value()) << where;
                    EXPECT_EQ(std::stod(*got), sqlite3_column_double(st, c)) << where << " (" << *got << ")";
                    break;
                default:
                    EXPECT_EQ(got, std::string(reinterpret_cast<const char*>(sqlite3_column_text(st, c)))) << where;
                }
            }
        }
        EXPECT_EQ(i, rows.rows.size()) << t.name << ": the lab database has rows of station " << station << " the station has not";
    }
}

}  // namespace tiltbench::testing_support
