// The simulated bench: one world, shared by the sim fixture, inclinometer
// and accelerometer built from one BuildContext, so that the DUT outputs
// follow the fixture angle. Runs on any Clock; on a VirtualClock a whole
// sweep takes no wall time.
//
// Fixture motion: from the start angle to the target at the slew rate, then a
// decaying ring  target + R·e^(−t/τ)·cos(2π f t)  (R = ringing_deg, the
// amplitude after a full-speed stop), in position once the ring is below
// in_position_deg.
#pragma once

#include <memory>
#include <mutex>
#include <optional>

#include "tiltbench/drivers/io.hpp"

namespace tiltbench::drv {

struct BuildContext;

// A knock on the bench: the plate vibrates by deg·sin(2π hz t) for
// duration_s from the first time the DUTs are sampled within 0.5 deg of at_deg
// (after settling: what the station's vibration check must catch). Once.
struct SimKnock {
    double at_deg = 0.0, deg = 1.0, hz = 7.0, duration_s = 0.2;
};

struct SimMotion {
    double slew_deg_per_s = 20.0;
    double ringing_deg = 0.05;
    double ringing_hz = 2.0;
    double settle_time_constant_s = 0.2;
    double in_position_deg = 0.005;
    double min_deg = -180.0, max_deg = 180.0;
    std::optional<SimKnock> knock;
    // A jammed stage: a move across this angle stops there and never comes
    // into position (the drive still says it moves); a move back is free.
    std::optional<double> jam_at_deg;
};

class SimWorld {
public:
    explicit SimWorld(Clock& clock) : clock_(clock) {}
    Clock& clock() { return clock_; }

    void set_motion(const SimMotion& m);
    SimMotion motion() const;
    // The true angle of the tilt plate now / at time t.
    double angle_deg() const { return angle_at(clock_.now_s()); }
    double angle_at(double t_s) const;
    // The DUTs were sampled at t_s, the plate at angle_deg: a knock due there starts.
    void sampled_at(double angle_deg, double t_s);
    // Command a move from wherever the plate is now.
    void move_to(double target_deg);
    void stop();
    double target_deg() const;
    // When the last move's slew ends (it rings after), and when it will be in position.
    double arrives_at_s() const;
    double in_position_at_s() const;
    bool moving() const;
    // Put the plate at an angle at once (an operator tilting a manual fixture).
    void place(double angle_deg);

private:
    Clock& clock_;
    mutable std::mutex mu_;
    SimMotion m_;
    double from_ = 0.0, to_ = 0.0, t0_ = 0.0, arrive_ = 0.0, ring_ = 0.0;
    double angle_locked(double t) const;
    bool jammed_ = false;  // the last move stopped at jam_at_deg
    int jam_side_ = 0;     // which side of the jam the plate came from
    std::optional<double> knock_start_s_;  // when the knock began; the plate rings with it from then
};

// The world of a BuildContext (made on first use).
std::shared_ptr<SimWorld> sim_world(BuildContext& ctx);

}  // namespace tiltbench::drv
