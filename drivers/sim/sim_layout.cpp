#include "sim_layout.hpp"

#include <nlohmann/json.hpp>
#include <stdexcept>

namespace tiltbench::sim {

namespace {

nlohmann::json preset(const std::string& dir, const std::string& name) {
    nlohmann::json j;
    std::vector<std::string> errors;
    if (!drv::modbus::read_preset(dir, name, j, errors)) {
        std::string all;
        for (const auto& e : errors) all += (all.empty() ? "" : "; ") + e;
        throw std::runtime_error(all);
    }
    return j;
}

int bit_of(const nlohmann::json& bits, const char* name, const std::string& preset_name) {
    if (!bits.contains(name)) throw std::runtime_error(preset_name + ": status.bits has no " + name);
    return bits[name].get<int>();
}

}  // namespace

Layout load_layout(const std::string& dir, const std::string& stage_preset) {
    Layout l;
    const auto wit = preset(dir, "witmotion-wt901c-485");
    l.roll = wit["angle"]["address"];
    l.angle_scale = wit["angle"]["scale"];
    l.temperature = wit["temperature"]["address"];
    l.temperature_scale = wit["temperature"]["scale"];
    l.pitch = preset(dir, "witmotion-wt901c-485-pitch")["angle"]["address"];
    const auto ws = preset(dir, "waveshare-modbus-rtu-analog-input-8ch");
    for (const auto& ch : ws["channels"]) {
        l.analog_inputs.push_back(ch["address"]);
        int type_reg = -1;
        for (const auto& c : ws["checks"])
            if (c.value("channel", "") == ch["name"]) type_reg = c["address"];
        if (type_reg < 0) throw std::runtime_error("waveshare preset: no data type check for " + ch["name"].get<std::string>());
        l.analog_types.push_back(type_reg);
    }
    const auto adam = preset(dir, "advantech-adam-6017");
    std::vector<std::string> errors;
    l.adam_codes = drv::modbus::parse_range_codes(&adam["range_codes"], "range_codes", errors);
    l.adam_span = adam["raw_span"];
    for (const auto& ch : adam["channels"]) {
        l.adam_inputs.push_back(ch["address"]);
        l.adam_ranges.push_back(ch["range_register"]);
    }
    const auto az = preset(dir, stage_preset);
    const int base = az["move"]["address"];
    int offset = 0;
    for (const auto& w : az["move"]["words"]) {
        const std::string n = w.value("name", "");
        if (n == "method") l.az_method = base + offset;
        if (n == "position") l.az_position = base + offset;
        if (n == "speed") l.az_speed = base + offset;
        if (n == "trigger") l.az_trigger = base + offset;
        offset += drv::modbus::register_count(w.value("type", "i32") == "u16" || w.value("type", "i32") == "i16" ? drv::modbus::Type::u16
                                                                                                          : drv::modbus::Type::i32);
    }
    l.az_status = az["status"]["address"];
    l.az_feedback = az["position"]["address"];
    l.az_input = az["on_stop"][0]["address"];
    l.az_stop = az["on_stop"][0]["value"];
    l.az_alarm_reset = az["alarm_reset"][0]["value"];
    const auto& bits = az["status"]["bits"];
    l.az_ready = 1u << bit_of(bits, "READY", stage_preset);
    l.az_alarm = 1u << bit_of(bits, "ALM-A", stage_preset);
    l.az_busy = 1u << bit_of(bits, "SYS-BSY", stage_preset);
    l.az_move = 1u << bit_of(bits, "MOVE", stage_preset);
    l.az_in_pos = 1u << bit_of(bits, "IN-POS", stage_preset);
    const auto room = preset(dir, "xy-md02");
    l.room_temperature = room["temperature"]["address"];
    l.room_temperature_scale = room["temperature"]["scale"];
    l.room_humidity = room["humidity"]["address"];
    l.room_humidity_scale = room["humidity"]["scale"];
    if (!errors.empty()) throw std::runtime_error(errors.front());
    return l;
}

}  // namespace tiltbench::sim
