// Internal to the engine: the run in progress.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "tiltbench/daemon/engine.hpp"

namespace tiltbench::daemon {

// One DUT of a run: its sweep, and the slot of the station it sits in.
struct Engine::Run {
    struct Member {
        std::int64_t sweep = 0;
        std::string serial;
        std::size_t dut = 0;  // index in station_.duts
        bool analysed = false;
        bool failed = false;
        bool aborted = false;  // its abort is in the store
    };
    std::int64_t id = 0;
    std::string profile_name;
    std::vector<double> angles_deg;  // the plan; empty when only the analysis remains
    int points_total = 0;
    std::vector<Member> members;
    std::string part_number;
    bool judged = true;  // false: started with "verdict": false
    std::optional<std::int64_t> partner_run;
    int orientation_deg = 0;  // how the devices are mounted on the plate
    std::optional<SweepRequest::CampaignStep> campaign;  // a campaign's run: where in it
    int next_seq = 0;
    // The operator resumed past a failed gravity-consistency check: the analysis is stored as measured.
    bool gravity_resumed = false;
    double ran_s = 0;  // time spent running since it began (or was continued after a restart) or last timed out; pauses not counted
    std::vector<std::int64_t> sweep_ids() const {
        std::vector<std::int64_t> v;
        for (const auto& m : members) v.push_back(m.sweep);
        return v;
    }
};

}  // namespace tiltbench::daemon
