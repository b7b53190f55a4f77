// tiltbench-sim's register layout: where each simulated device keeps what,
// read from the presets in config/devices at start (no address is written twice).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "tiltbench/drivers/modbus.hpp"

namespace tiltbench::sim {

inline constexpr int kInclinometerUnit = 80, kAnalogUnit = 1, kStageUnit = 2, kAdamUnit = 3;
// The XY-MD02 leaves the factory at address 1, the Waveshare's: on the
// simulated bus it is set to 4 (its holding register 0x0101), as a lab sets it.
inline constexpr int kEnvironmentUnit = 4;
inline constexpr int kAnalogChannels = 8;
inline constexpr double kShuntOhm = 249.0;  // Waveshare's current-sense resistor

struct Layout {
    int roll = 0, pitch = 0, temperature = 0;
    double angle_scale = 1.0, temperature_scale = 1.0;
    std::vector<int> analog_inputs, analog_types;  // per channel
    std::vector<int> adam_inputs, adam_ranges;
    std::vector<drv::modbus::RangeCode> adam_codes;
    double adam_span = 65535.0;
    int az_method = 0, az_position = 0, az_speed = 0, az_trigger = 0;  // the move block's slots
    int az_status = 0, az_feedback = 0, az_input = 0;
    std::uint16_t az_stop = 0, az_alarm_reset = 0;
    std::uint32_t az_ready = 0, az_alarm = 0, az_busy = 0, az_move = 0, az_in_pos = 0;
    int room_temperature = 0, room_humidity = 0;  // the XY-MD02's input registers
    double room_temperature_scale = 0.1, room_humidity_scale = 0.1;
};

// From the presets in `dir`, the drive's being `stage_preset`; throws naming what is missing.
Layout load_layout(const std::string& dir, const std::string& stage_preset);

}  // namespace tiltbench::sim
