// The bench a station config builds (its drivers from the registry) and the
// words of the engine's states (engine.hpp).
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/db/run_state.hpp"
#include "tiltbench/drivers/prompt.hpp"

namespace tiltbench::daemon {

std::string stored_run_state(const std::vector<db::SweepRow>& sweeps) { return station_run_state(db::run_state_of(sweeps)); }

std::string station_run_state(db::RunState stored) {
    // "running" with no engine on it: the service stopped (it becomes interrupted at the next open).
    return db::to_string(stored == db::RunState::running ? db::RunState::interrupted : stored);
}

const char* to_string(State s) {
    switch (s) {
        case State::idle: return "idle";
        case State::preflight: return "preflight";
        case State::moving: return "moving";
        case State::settling: return "settling";
        case State::sampling: return "sampling";
        case State::analysing: return "analysing";
        case State::paused: return "paused";
        case State::aborting: return "aborting";
        case State::completed: return "completed";
        case State::failed: return "failed";
        case State::aborted: return "aborted";
        case State::interrupted: return "interrupted";
    }
    return "?";
}

Bench Bench::build(const config::Station& s, drv::Clock& clock, std::vector<std::string>& errors) {
    Bench b;
    b.ctx = std::make_unique<drv::BuildContext>(drv::BuildContext{clock, s.presets_dir, {}, {}, {}});
    b.fixture = drv::build<drv::Fixture>(drv::Role::fixture, s.fixture, "drivers.fixture", *b.ctx, errors);
    b.inclinometer = drv::build<drv::Inclinometer>(drv::Role::inclinometer, s.inclinometer, "drivers.inclinometer", *b.ctx, errors);
    b.accelerometer = drv::build<drv::Accelerometer>(drv::Role::accelerometer, s.accelerometer, "drivers.accelerometer", *b.ctx, errors);
    if (s.environment.is_object())
        b.environment = drv::build<drv::EnvironmentSensor>(drv::Role::environment, s.environment, "drivers.environment", *b.ctx, errors);
    // A manual fixture settles on the inclinometer even before a listener (the REST API) is attached.
    if (auto* f = dynamic_cast<drv::PromptFixture*>(b.fixture.get()); f && b.inclinometer) f->attach(b.inclinometer.get(), nullptr);
    return b;
}

}  // namespace tiltbench::daemon
