// Internal: the factory of every driver family, for the table in registry.cpp.
#pragma once

#include "tiltbench/drivers/registry.hpp"

namespace tiltbench::drv {

std::unique_ptr<Device> make_sim_accelerometer(const nlohmann::json&, const std::string&, BuildContext&,
                                               std::vector<std::string>&);
std::unique_ptr<Device> make_sim_inclinometer(const nlohmann::json&, const std::string&, BuildContext&,
                                              std::vector<std::string>&);
std::unique_ptr<Device> make_sim_fixture(const nlohmann::json&, const std::string&, BuildContext&,
                                         std::vector<std::string>&);

std::unique_ptr<Device> make_sim_environment(const nlohmann::json&, const std::string&, BuildContext&,
                                             std::vector<std::string>&);
std::unique_ptr<Device> make_modbus_environment(const nlohmann::json&, const std::string&, BuildContext&,
                                                std::vector<std::string>&);

std::unique_ptr<Device> make_modbus_accelerometer(const nlohmann::json&, const std::string&, BuildContext&,
                                                  std::vector<std::string>&);
std::unique_ptr<Device> make_modbus_inclinometer(const nlohmann::json&, const std::string&, BuildContext&,
                                                 std::vector<std::string>&);
std::unique_ptr<Device> make_modbus_fixture(const nlohmann::json&, const std::string&, BuildContext&,
                                            std::vector<std::string>&);

std::unique_ptr<Device> make_prompt_fixture(const nlohmann::json&, const std::string&, BuildContext&,
                                            std::vector<std::string>&);

std::unique_ptr<Device> make_mcp2221_accelerometer(const nlohmann::json&, const std::string&, BuildContext&,
                                                   std::vector<std::string>&);

}  // namespace tiltbench::drv
