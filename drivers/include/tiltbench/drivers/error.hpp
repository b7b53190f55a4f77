// Typed driver errors, libmodbus-style: every failure says which device and
// what failed ("inclinometer (modbus_tcp 127.0.0.1:1502 unit 80): read of 1
// register at 0x003D: Connection timed out").
#pragma once

#include <stdexcept>
#include <string>

namespace tiltbench::drv {

enum class ErrorKind {
    timeout,           // no answer before the deadline
    disconnected,      // the link is down (and could not be re-opened in time)
    protocol,          // a malformed or unexpected answer (bad CRC, wrong length, ...)
    device_exception,  // the device answered with an error (Modbus exception, alarm, NACK)
    configuration,     // the driver cannot work as configured
    cancelled,         // the caller cancelled the operation
    unexpected,        // the driver threw something else (a bug): the engine wraps it, naming the device
    stalled,           // a fixture did not reach its target within its motion timeout (the engine's, from speed and distance)
};

const char* to_string(ErrorKind kind);

class DriverError : public std::runtime_error {
public:
    DriverError(ErrorKind kind, const std::string& device, const std::string& what)
        : std::runtime_error(device + ": " + what), kind_(kind), device_(device) {}
    ErrorKind kind() const { return kind_; }
    const std::string& device() const { return device_; }

private:
    ErrorKind kind_;
    std::string device_;
};

}  // namespace tiltbench::drv
