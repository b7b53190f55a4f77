#include "tiltbench/config/changes.hpp"

#include <filesystem>

namespace tiltbench::config {

using nlohmann::json;

namespace {

// The array element whose `key` is `name`, else a new one at its end.
json& element(json& array, const char* key, const std::string& name) {
    for (auto& e : array)
        if (e.is_object() && e.value(key, "") == name) return e;
    array.push_back(json::object());
    return array.back();
}

}  // namespace

json with_change(json changes, ChangeKind kind, const std::string& key, json value, std::string& error) {
    if (!changes.is_object()) changes = json::object();
    if (!value.is_object()) {
        error = std::string("the change must be a JSON object, not ") + value.type_name();
        return changes;
    }
    switch (kind) {
        case ChangeKind::part:
            value.erase("part_number");  // the path names it
            changes["parts"][key] = std::move(value);
            break;
        case ChangeKind::profile:
            value.erase("name");
            changes["profiles"][key] = std::move(value);
            break;
        case ChangeKind::instrument:
            if (key != "inclinometer" && key != "fixture") {
                error = "instrument '" + key.substr(0, 40) + "' is not one of inclinometer, fixture";
                return changes;
            }
            changes["instruments"][key] = std::move(value);
            break;
        case ChangeKind::laboratory: changes["laboratory"] = std::move(value); break;
        case ChangeKind::station:
            for (const auto& [k, v] : value.items()) {
                for (const char* file_only : kFileOnlyKeys)
                    if (k == file_only) {
                        error = "\"" + k + "\" is the config file's to say (it names the station, its records or its API), "
                                "not a change through the API";
                        return changes;
                    }
                if (k == "limits" || k == "profiles" || k == "instruments" || k == "laboratory") {
                    error = "\"" + k + "\" changes by its own route (PUT /api/v1/config/" +
                            (k == "limits" ? std::string("parts/{part}") : k == "profiles" ? std::string("profiles/{name}")
                                                                         : k == "instruments" ? std::string("instruments/{role}") : k) +
                            ")";
                    return changes;
                }
                changes["station"][k] = v;
            }
            break;
    }
    return changes;
}

json merged_with_changes(json config, const json& changes, const std::string& source, std::vector<std::string>& errors) {
    if (!changes.is_object()) {
        errors.push_back(source + ": must be a JSON object of parts, profiles, instruments and laboratory");
        return config;
    }
    const auto section = [&](const char* name) -> const json* {
        const auto it = changes.find(name);
        if (it == changes.end()) return nullptr;
        if (it->is_object()) return &*it;
        errors.push_back(source + ": " + name + ": must be an object");
        return nullptr;
    };
    for (const auto& [key, _] : changes.items())
        if (key != "parts" && key != "profiles" && key != "instruments" && key != "laboratory" && key != "station")
            errors.push_back(source + ": " + key + ": is not a change the API makes (parts, profiles, instruments, laboratory, station)");
    if (const json* parts = section("parts")) {
        if (!config["limits"].is_array()) config["limits"] = json::array();
        for (const auto& [part, limit] : parts->items()) {
            json& e = element(config["limits"], "part_number", part);
            e = limit;
            e["part_number"] = part;
        }
    }
    if (const json* profiles = section("profiles")) {
        if (!config["profiles"].is_array()) config["profiles"] = json::array();
        for (const auto& [name, profile] : profiles->items()) {
            json& e = element(config["profiles"], "name", name);
            e = profile;
            e["name"] = name;
        }
    }
    if (const json* instruments = section("instruments"))
        for (const auto& [role, block] : instruments->items()) config["instruments"][role] = block;
    if (changes.contains("laboratory")) config["laboratory"] = changes["laboratory"];
    if (const json* station = section("station"))
        for (const auto& [key, value] : station->items()) config[key] = value;
    return config;
}

std::string changes_path(const std::string& database_path) {
    const auto dir = std::filesystem::path(database_path).parent_path();
    return (dir.empty() ? std::filesystem::path("config-changes.json") : dir / "config-changes.json").string();
}

}  // namespace tiltbench::config
