// The Records reads that are several of the store's own in one read
// transaction (records.hpp): a run's record, its points, a device's sweep
// for its certificate, a determination with what supersedes it.
#include "statement.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::db {

RunRecord Store::run_record(std::int64_t run_id) {
    RunRecord out;
    read_transaction("read run " + std::to_string(run_id), [&] {
        const auto sweeps = sweeps_of_run(run_id);
        out.run = run(run_id);  // NotFound: no such run
        for (const auto& s : sweeps) out.sweeps.push_back({s, estimates(s.id), verdict(s.id)});
        out.determinations = run_determinations(run_id);
    });
    return out;
}

RunPoints Store::run_points(std::int64_t run_id) {
    RunPoints out;
    read_transaction("read the points of run " + std::to_string(run_id), [&] {
        out.sweeps = sweeps_of_run(run_id);
        out.run = run(run_id);
        for (const auto& s : out.sweeps) out.points.push_back(points(s.id));
    });
    return out;
}

DeviceSweep Store::device_sweep(const std::string& serial, std::int64_t sweep_id) {
    DeviceSweep out;
    const std::string what = "read the certificate of '" + serial + "'";
    read_transaction(what, [&] {
        // The device's sweep asked for, else its newest completed one (the history's order).
        std::optional<std::int64_t> id;
        first("SELECT s.id FROM sweeps s JOIN devices d ON d.id = s.device_id WHERE d.serial = ?1 "
              "AND (CASE WHEN ?2 = 0 THEN s.status = 'completed' ELSE s.id = ?2 END) "
              "ORDER BY s.started_utc DESC, s.id DESC LIMIT 1",
              what, [&](const sql::Row& c) { id = c.i64(0); }, serial, sweep_id);
        if (!id)
            throw NotFound(sweep_id ? "device '" + serial + "' has no sweep " + std::to_string(sweep_id)
                                    : "device '" + serial + "' has no completed sweep to certify");
        out.sweep = sweep(*id);
        out.estimates = estimates(*id);  // with their results (budgets, dof)
        out.verdict = verdict(*id);
        out.run = run(out.sweep.run_id);
        if (out.sweep.partner_sweep_id) out.partner = sweep(*out.sweep.partner_sweep_id);
        out.points = points(*id);
    });
    return out;
}

DeterminationRecord Store::determination_record(std::int64_t id) {
    DeterminationRecord out;
    read_transaction("read determination " + std::to_string(id), [&] {
        out.determination = determination(id);  // NotFound
        out.superseded_by = superseded_by(id);
        out.signatures = signatures("determination", std::to_string(id));
        out.certificate = determination_certificate(id);
    });
    return out;
}

}  // namespace tiltbench::db
