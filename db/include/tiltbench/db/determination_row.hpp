// A determination from one row of a query that reads its columns in this
// order — id, device_id, lot_id, serial, lot, part_number, kind, state,
// reason, quantity, value_deg, u_deg, expanded_u_deg, k, limit_deg, rule,
// false_accept_probability, estimator, sweep_ids, sweep_id, run_id,
// supersedes, detail_json, decided_utc — through any row reader with
// text/i64/opt_real/opt_i64 by column: the station's SQLite reads and the
// lab database's (its ids the lab's) share it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "tiltbench/db/store.hpp"

namespace tiltbench::db {

// "12 13 14" (a determination's sweep_ids) back to its ids.
std::vector<std::int64_t> ids_of(const std::string& text);

template <class Row>
Determination determination_from(const Row& c) {
    Determination d;
    d.id = c.i64(0);
    d.device_id = c.i64(1);
    d.lot_id = c.i64(2);
    d.serial = c.text(3);
    d.lot = c.text(4);
    d.part_number = c.text(5);
    // The CHECK constraints allow no other words.
    d.kind = determination_kind(c.text(6)).value_or(DeterminationKind::single);
    d.state = determination_state(c.text(7)).value_or(DeterminationState::no_verdict);
    d.reason = c.text(8);
    d.quantity = quantity(c.text(9)).value_or(Quantity::E);
    d.value_deg = c.opt_real(10);
    d.u_deg = c.opt_real(11);
    d.expanded_u_deg = c.opt_real(12);
    d.k = c.opt_real(13);
    d.limit_deg = c.opt_real(14);
    d.rule = c.text(15);
    d.false_accept_probability = c.opt_real(16);
    d.estimator = c.text(17);
    d.sweep_ids = ids_of(c.text(18));
    d.sweep_id = c.i64(19);
    d.run_id = c.i64(20);
    d.supersedes = c.opt_i64(21);
    d.detail_json = c.text(22);
    d.decided_utc = c.text(23);
    return d;
}

// "12 pass" (a determination's id and state, as the lists of sweeps read
// them in one column) back to its reference; none from ''.
inline std::optional<DeterminationRef> determination_ref(const std::string& text) {
    const auto space = text.find(' ');
    if (space == std::string::npos) return std::nullopt;
    const auto state = determination_state(std::string_view(text).substr(space + 1));
    if (!state) return std::nullopt;
    return DeterminationRef{std::stoll(text.substr(0, space)), *state};
}

// A decided determination's verdict (pass or fail), as the lot reads give
// it to the statistics; none for the others.
inline std::optional<Verdict> verdict_of(const Determination& d) {
    if (!decided(d.state)) return std::nullopt;
    return Verdict{d.state == DeterminationState::pass, d.limit_deg.value_or(0.0), d.estimator, d.value_deg, d.reason,
                   d.rule == "none" ? std::string("simple") : d.rule, d.expanded_u_deg};
}

}  // namespace tiltbench::db
