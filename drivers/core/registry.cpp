#include <nlohmann/json.hpp>

#include "factories.hpp"
#include "tiltbench/core/json_reader.hpp"

namespace tiltbench::drv {

namespace {
// The table: one row per (role, type).
const DriverEntry kDrivers[] = {
    {Role::accelerometer, "sim", make_sim_accelerometer, "simulated DUT channels on the simulated fixture"},
    {Role::inclinometer, "sim", make_sim_inclinometer, "simulated inclinometer on the simulated fixture"},
    {Role::fixture, "sim", make_sim_fixture, "simulated tilt stage with slew rate and settling"},
    {Role::accelerometer, "modbus_tcp", make_modbus_accelerometer, "analog inputs by register map, Modbus TCP"},
    {Role::accelerometer, "modbus_rtu", make_modbus_accelerometer, "analog inputs by register map, Modbus RTU"},
    {Role::inclinometer, "modbus_tcp", make_modbus_inclinometer, "inclinometer by register map, Modbus TCP"},
    {Role::inclinometer, "modbus_rtu", make_modbus_inclinometer, "inclinometer by register map, Modbus RTU"},
    {Role::fixture, "modbus_tcp", make_modbus_fixture, "tilt drive (direct data operation), Modbus TCP"},
    {Role::fixture, "modbus_rtu", make_modbus_fixture, "tilt drive (direct data operation), Modbus RTU"},
    {Role::accelerometer, "mcp2221", make_mcp2221_accelerometer, "ADS1115 or bridge ADC behind an MCP2221A USB-I2C bridge"},
    {Role::fixture, "prompt", make_prompt_fixture, "manual fixture: the operator tilts, the inclinometer confirms"},
    {Role::environment, "sim", make_sim_environment, "simulated room: temperature and humidity"},
    {Role::environment, "modbus_tcp", make_modbus_environment, "temperature/humidity sensor by register map, Modbus TCP"},
    {Role::environment, "modbus_rtu", make_modbus_environment, "temperature/humidity sensor by register map, Modbus RTU"},
};
}  // namespace

const char* to_string(Role role) {
    switch (role) {
        case Role::accelerometer: return "accelerometer";
        case Role::inclinometer: return "inclinometer";
        case Role::fixture: return "fixture";
        case Role::environment: return "environment";
    }
    return "device";
}

std::span<const DriverEntry> driver_table() { return kDrivers; }

std::unique_ptr<Device> build_device(Role role, const nlohmann::json& block, const std::string& path,
                                     BuildContext& ctx, std::vector<std::string>& errors) {
    if (!block.is_object()) {
        errors.push_back(path + ": must be an object with a \"type\"");
        return nullptr;
    }
    auto it = block.find("type");
    if (it == block.end() || !it->is_string()) {
        errors.push_back(path + ".type: is required (a string)");
        return nullptr;
    }
    const std::string type = it->get<std::string>();
    std::string known;
    for (const auto& e : kDrivers) {
        if (e.role != role) continue;
        if (type == e.type) {
            const std::size_t before = errors.size();
            auto d = e.make(block, path, ctx, errors);
            if (errors.size() != before) return nullptr;
            if (d) d->set_name(std::string(to_string(role)) + " (" + d->describe().type + " " + d->describe().address + ")");
            return d;
        }
        known += (known.empty() ? "" : ", ") + std::string(e.type);
    }
    errors.push_back(path + ".type: unknown " + to_string(role) + " type '" + type + "' (known: " + known + ")");
    return nullptr;
}

}  // namespace tiltbench::drv
