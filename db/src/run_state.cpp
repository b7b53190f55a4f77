#include "tiltbench/db/run_state.hpp"

#include <algorithm>

namespace tiltbench::db {

const char* to_string(RunState s) {
    switch (s) {
        case RunState::running: return "running";
        case RunState::interrupted: return "interrupted";
        case RunState::failed: return "failed";
        case RunState::aborted: return "aborted";
        case RunState::completed: return "completed";
    }
    return "?";
}

std::optional<RunState> run_state(std::string_view word) {
    for (auto s : {RunState::running, RunState::interrupted, RunState::failed, RunState::aborted, RunState::completed})
        if (word == to_string(s)) return s;
    return std::nullopt;
}

RunState run_state_of(const std::vector<SweepStatus>& statuses) {
    for (const auto s : kRunStatePrecedence)
        if (std::find(statuses.begin(), statuses.end(), *sweep_status(to_string(s))) != statuses.end()) return s;
    return RunState::completed;
}

RunState run_state_of(const std::vector<SweepRow>& sweeps) {
    std::vector<SweepStatus> statuses;
    for (const auto& s : sweeps) statuses.push_back(s.status);
    return run_state_of(statuses);
}

std::string run_state_sql(std::string_view any) {
    std::string out = "CASE";
    for (const auto s : kRunStatePrecedence) {
        std::string when(any);
        const auto at = when.find("%s");
        if (at != std::string::npos) when.replace(at, 2, to_string(s));
        out += " WHEN " + when + " THEN '" + to_string(s) + "'";
    }
    return out + " ELSE '" + to_string(RunState::completed) + "' END";
}

}  // namespace tiltbench::db
