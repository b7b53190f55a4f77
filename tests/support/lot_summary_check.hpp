// Test helper: random lot histories made through the Store as the service
// makes them (runs of sweeps with determinations in any state, retests,
// reviews answered, several judging estimators, limits and quantities,
// values missing or equal), and the check that a Records' lots list and
// part trends, which read the lot summary (station schema 14, central
// schema 10), equal a full recomputation from every member (lot_statistics
// and lot_devices read the members one by one) and what was made.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "tiltbench/db/records.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::testing_support {

// What was made in a lot, on every station: its sweeps and their times.
struct MadeLot {
    int sweeps = 0;
    std::string first_run_utc, last_run_utc, first_sweep_utc, last_sweep_utc;
};
using MadeLots = std::map<std::string, MadeLot>;

inline std::string utc_at(long long s) {
    char b[96];
    std::snprintf(b, sizeof b, "2026-11-%02lldT%02lld:%02lld:%02lld.%03lldZ", 1 + s / 86400, s / 3600 % 24, s / 60 % 60, s % 60,
                  (s * 7) % 1000);
    return b;
}

inline void widen(std::string& first, std::string& last, const std::string& t) {
    if (first.empty() || t < first) first = t;
    if (last.empty() || t > last) last = t;
}

// `runs` random runs of 1 to 3 of `devices` serials (shared by every station
// that uses the same names), each in one of 5 lots (L-4 of part MA-200), at
// times from `clock` on (seconds; `clock` moves on). Each sweep's
// determination is pass, fail, no verdict, pending or review, judged by
// sine_fit or reversal, E or magnitude, against 0.5 or 1.0 deg, its value
// random, missing, or 0.25 exactly; some are judged again (a review's
// answer, a retest of the same sweep). `decided_jitter_s`: each decision's
// time is its run's plus up to this much (the lab orders members by it: a
// station's decision can arrive after a later one of another station).
inline void add_random_lots(db::Store& s, const std::string& station, std::mt19937& rng, int runs, int devices,
                            long long& clock, MadeLots& made, int decided_jitter_s = 0) {
    std::uniform_real_distribution<double> u(0, 1);
    std::normal_distribution<double> value(0.3, 0.15);
    const auto st = s.ensure_station(station);
    const auto fx = s.ensure_fixture(st, "fixture-1");
    auto pick = [&](int n) { return static_cast<int>(rng() % static_cast<unsigned>(n)); };
    for (int r = 0; r < runs; ++r) {
        const std::string lot = "L-" + std::to_string(pick(5)), part = lot == "L-4" ? "MA-200" : "MA-100";
        db::RunInfo info;
        info.station_id = st;
        info.fixture_id = fx;
        info.lot_id = s.ensure_lot(lot, part);
        info.part_number = part;
        info.operator_name = "op";
        info.profile = "paper";
        info.started_utc = utc_at(clock += 10);
        const auto run = s.begin_run(info);
        auto& m = made[lot];
        widen(m.first_run_utc, m.last_run_utc, info.started_utc);
        std::vector<db::Store::SweepCompletion> done;
        std::vector<db::Determination> judged;
        const int n = 1 + pick(3);
        for (int k = 0; k < n; ++k) {
            char serial[16];
            std::snprintf(serial, sizeof serial, "D%03d", pick(devices));
            const auto dev = s.ensure_device(serial, part);
            const std::string at = utc_at(clock + k);
            const auto sweep = s.begin_sweep({run, dev, "ch" + std::to_string(k), 0, std::nullopt, at});
            ++m.sweeps;
            widen(m.first_sweep_utc, m.last_sweep_utc, at);
            if (u(rng) < 0.1) continue;  // a sweep left unfinished: counted, never judged
            db::Store::SweepCompletion c;
            c.sweep_id = sweep;
            c.estimates = {{"sine_fit", true, value(rng), 0.01, "", 2.5, 1.0}};
            done.push_back(c);
            db::Determination d;
            d.device_id = dev;
            d.lot_id = info.lot_id;
            d.run_id = run;
            d.part_number = part;
            const double x = u(rng);
            d.state = x < 0.4    ? db::DeterminationState::pass
                      : x < 0.6  ? db::DeterminationState::fail
                      : x < 0.75 ? db::DeterminationState::no_verdict
                      : x < 0.85 ? db::DeterminationState::pending
                                 : db::DeterminationState::review;
            d.estimator = u(rng) < 0.8 ? "sine_fit" : "reversal";
            d.quantity = u(rng) < 0.85 ? db::Quantity::E : db::Quantity::magnitude;
            if (const double y = u(rng); y < 0.8) {
                d.value_deg = value(rng);
            } else if (y < 0.9) {
                d.value_deg = 0.25;
            }
            d.u_deg = 0.01 + 0.01 * u(rng);
            if (d.state != db::DeterminationState::no_verdict) d.limit_deg = u(rng) < 0.9 ? 0.5 : 1.0;
            d.rule = d.limit_deg ? "simple" : "none";
            d.sweep_ids = {sweep};
            d.sweep_id = sweep;
            d.decided_utc = utc_at(clock + 5 + (decided_jitter_s ? pick(decided_jitter_s) : 0));
            judged.push_back(d);
        }
        s.complete_sweeps(done, std::nullopt, info.started_utc, judged);
        for (auto d : judged) {  // judged again: the review answered, a retest of the same sweep
            if (u(rng) >= 0.25) continue;
            {
                d.state = u(rng) < 0.5 ? db::DeterminationState::pass : db::DeterminationState::fail;
                if (!d.limit_deg) d.limit_deg = 0.5;
                d.rule = "simple";
                d.value_deg = u(rng) < 0.9 ? std::optional<double>(value(rng)) : std::nullopt;
                d.decided_utc = utc_at(clock + 7 + (decided_jitter_s ? pick(decided_jitter_s) : 0));
                s.add_determination(d);
            }
        }
        clock += 10;
    }
}

inline void expect_near_or_none(const std::optional<double>& got, const std::optional<double>& want, const std::string& what) {
    ASSERT_EQ(got.has_value(), want.has_value()) << what;
    if (got) {
        EXPECT_NEAR(*got, *want, 1e-9 * std::max(1.0, std::fabs(*want))) << what;
    }
}

// Every lot of the lots list and of the two parts' trends against the
// recomputation from its members and against what was made.
inline void expect_summaries_match(db::Records& r, const MadeLots& made, const std::string& where) {
    db::LotFilter all;
    all.page.limit = 1000;
    std::map<std::string, db::LotSummary> listed;
    for (auto& l : r.lots(all)) listed[l.name] = l;
    EXPECT_EQ(listed.size(), made.size()) << where;
    int trended = 0;
    for (const std::string part : {"MA-100", "MA-200"})
        for (const auto& t : r.part_trend(part)) {
            ++trended;
            const std::string what = where + ", lot " + t.lot;
            const auto st = r.lot_statistics(t.lot, {});
            std::map<db::Quantity, int> quantities;
            for (const auto& row : r.lot_devices(t.lot))
                if (row.verdict && row.determination) ++quantities[row.determination->quantity];
            std::string quantity = "E";
            int most = 0;
            for (const auto& [q, n] : quantities)
                if (n > most) {
                    most = n;
                    quantity = db::to_string(q);
                }
            EXPECT_EQ(t.devices, st.devices) << what;
            EXPECT_EQ(t.judged, st.judged) << what;
            EXPECT_EQ(t.passed, st.passed) << what;
            EXPECT_EQ(t.estimator, st.judging_estimator) << what;
            EXPECT_EQ(t.quantity, quantity) << what;
            expect_near_or_none(t.limit_deg, st.limit_deg, what + ": limit");
            expect_near_or_none(t.yield, st.yield, what + ": yield");
            expect_near_or_none(t.mean_deg, st.judged_values.mean_deg, what + ": mean");
            expect_near_or_none(t.stddev_deg, st.judged_values.stddev_deg, what + ": sd");
            expect_near_or_none(t.cpk, st.cpk, what + ": Cpk");
            const auto& m = made.at(t.lot);
            EXPECT_EQ(t.first_utc, m.first_sweep_utc) << what;
            EXPECT_EQ(t.last_utc, m.last_sweep_utc) << what;
            ASSERT_TRUE(listed.count(t.lot)) << what;
            const auto& l = listed[t.lot];
            EXPECT_EQ(l.part_number, part) << what;
            EXPECT_EQ(l.devices, st.devices) << what;
            EXPECT_EQ(l.judged, st.judged) << what;
            EXPECT_EQ(l.passed, st.passed) << what;
            EXPECT_EQ(l.sweeps, m.sweeps) << what;
            EXPECT_EQ(l.first_utc, m.first_run_utc) << what;
            EXPECT_EQ(l.last_utc, m.last_run_utc) << what;
        }
    EXPECT_EQ(trended, static_cast<int>(made.size())) << where;
}

}  // namespace tiltbench::testing_support
