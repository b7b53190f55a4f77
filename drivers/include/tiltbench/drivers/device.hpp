// The small interfaces every driver implements. The sweep engine sees
// only these; it never knows whether a fixture is a motor, an operator or a
// simulation.
//
// The error rule: a driver reports every failure by throwing DriverError
// (error.hpp), naming itself and what failed. Whatever else escapes a driver
// call (std::bad_alloc, a std::out_of_range from a bug, anything at all) is
// still a fault of that device to the engine, never a crash: it is wrapped
// into DriverError(ErrorKind::unexpected, name(), ...), retried with backoff
// like any fault, and if it persists the run pauses with the reason. Every
// call takes an Io (deadline, cancel token, clock) and returns or throws by
// its deadline.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "tiltbench/drivers/io.hpp"

namespace tiltbench::drv {

struct DeviceInfo {
    std::string type;      // registry type ("sim", "modbus_tcp", ...)
    std::string make, model, firmware, serial;
    std::string address;   // where it is (host:port unit, /dev/ttyUSB0 slave, ...)
};

// One setting a driver checked on the device when it opened it (a preset's
// "checks", an input's range code): GET /api/v1/station and `tiltbench
// station` show them. A device with a failed check does not open.
struct CheckResult {
    std::string name;         // "ain3 data type"
    bool ok = false;
    bool configured = false;  // written by "configure": true, then read back
    std::string detail;       // what was read, what is needed, how to fix it
};

class Device {
public:
    virtual ~Device() = default;
    // open() connects (idempotent); close() never throws. Drivers re-open by
    // themselves after a lost link, with backoff, on the next call.
    virtual void open(const Io& io) = 0;
    virtual void close() = 0;
    virtual bool is_open() const = 0;
    virtual DeviceInfo describe() const = 0;
    // The checks of the last open (none before the first, or for a driver
    // that has none).
    virtual std::vector<CheckResult> check_results() const { return {}; }
    // "role (type address)": the name every error message starts with.
    const std::string& name() const { return name_; }
    void set_name(std::string name) { name_ = std::move(name); }

private:
    std::string name_ = "device";
};

struct AccelSample {
    std::vector<double> volts;  // one per channel
    double time_s = 0.0;        // monotonic, from the driver's clock
};

class Accelerometer : public Device {
public:
    virtual std::size_t channel_count() const = 0;
    virtual std::vector<std::string> channel_names() const = 0;
    virtual AccelSample read(const Io& io) = 0;
    // How the run's devices are mounted on the plate (0/90/180/270 deg about
    // its normal): a real board ignores it, the simulated one turns its DUTs'
    // misalignment vectors (docs/metrology.md).
    virtual void mounted_at(int /*orientation_deg*/) {}
};

struct TiltSample {
    double angle_deg = 0.0;  // an axis covering ±180°
    std::optional<double> temperature_c;
    double time_s = 0.0;
};

// The angles an inclinometer's axis can read, deg: beyond them it folds or
// saturates (a pitch axis covers only -90..+90).
struct AngleRange {
    double min_deg = -180.0, max_deg = 180.0;
};

class Inclinometer : public Device {
public:
    virtual TiltSample read(const Io& io) = 0;
    // None: not stated (the config's profiles are not checked against it).
    virtual std::optional<AngleRange> angle_range() const { return std::nullopt; }
};

// The air around the bench (ISO/IEC 17025 7.8.3.1 a: the conditions of a
// calibration): what an environment sensor reads once per point.
struct EnvironmentSample {
    double temperature_c = 0.0;
    std::optional<double> humidity_pct;  // relative humidity, %RH; none: the sensor has none
    double time_s = 0.0;
};

class EnvironmentSensor : public Device {
public:
    virtual EnvironmentSample read(const Io& io) = 0;
};

struct FixtureStatus {
    bool moving = false;
    bool in_position = false;
    bool alarm = false;
    std::optional<double> position_deg;  // when the fixture knows it
    std::string detail;
};

class Fixture : public Device {
public:
    // Start a move to the absolute angle; returns once it is commanded.
    virtual void move_to(double angle_deg, const Io& io) = 0;
    // Block until the last move is done, or throw (timeout, alarm, cancelled).
    virtual void wait_in_position(const Io& io) = 0;
    virtual void stop(const Io& io) = 0;
    virtual FixtureStatus status(const Io& io) = 0;
    // Before a run starts or resumes: clear a latched alarm if the drive has
    // a reset (and throw, naming it, if the alarm stays).
    virtual void reset_alarm(const Io&) {}
    // The speed its moves are made at, deg/s, where the fixture knows it (a
    // drive's commanded speed): the engine's motion timeout comes from it.
    // None: not known (a profile's move_speed_deg_per_s may say); 0: moved
    // by hand, never timed.
    virtual std::optional<double> speed_deg_per_s() const { return std::nullopt; }
};

}  // namespace tiltbench::drv
