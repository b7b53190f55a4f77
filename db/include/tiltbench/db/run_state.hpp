// A run's state from its sweeps' stored statuses: the one rule, for the
// station's store and the lab's database alike (their list queries are made
// from the same table, run_state_sql). The first status of the precedence
// that any sweep has is the run's: running (a station is sweeping it, as of
// the record), interrupted, failed, aborted; else completed. The station's
// engine says more about the run it holds (daemon/engine.hpp).
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "tiltbench/db/rows.hpp"

namespace tiltbench::db {

enum class RunState { running, interrupted, failed, aborted, completed };
const char* to_string(RunState s);
std::optional<RunState> run_state(std::string_view word);

inline constexpr RunState kRunStatePrecedence[] = {RunState::running, RunState::interrupted, RunState::failed,
                                                   RunState::aborted};

RunState run_state_of(const std::vector<SweepStatus>& statuses);
RunState run_state_of(const std::vector<SweepRow>& sweeps);

// The rule as an SQL CASE over a run's sweeps `s`: `any` is the dialect's
// "some row of the group has this status", with %s for the status word
// (SQLite: "SUM(s.status = '%s') > 0", PostgreSQL: "bool_or(s.status = '%s')").
std::string run_state_sql(std::string_view any);

}  // namespace tiltbench::db
