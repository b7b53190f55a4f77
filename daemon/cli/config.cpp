// tiltbench config show|set: the station's config changes through tiltbenchd
// (GET /api/v1/config, PUT /api/v1/config/...; daemon/api/config_changes.hpp).
#include <nlohmann/json.hpp>

#include "client.hpp"
#include "print.hpp"
#include "tiltbench/core/file_text.hpp"

namespace tiltbench::daemon::remote {

using cli_text::path_segment;
using cli_text::text_of;

int config_command(Client& c, const RemoteArgs& a, std::ostream& out, std::ostream& err) {
    if (a.command == "config show") {
        const auto ans = c.call("GET", "/api/v1/config");
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) {
            out << json_text(ans.body, 2) << "\n";
            return kRemoteOk;
        }
        const auto& file = ans.body["changes_file"];
        out << "changes through the API: " << (file.is_string() ? file.get<std::string>() : "(none: the embedded default takes none)")
            << "\n" << json_text(ans.body["changes"], 2) << "\n";
        return kRemoteOk;
    }
    const bool keyed = a.config_kind != "laboratory" && a.config_kind != "station";
    if (keyed == a.config_key.empty()) {
        err << "tiltbench config set " << a.config_kind << ": "
            << (keyed ? "name the " + std::string(a.config_kind == "instrument" ? "instrument (inclinometer, fixture)"
                                                                                 : a.config_kind == "part" ? "part number" : "profile")
                      : "the " + a.config_kind + " takes no key")
            << "\n";
        return kRemoteUsage;
    }
    const auto file = core::read_text_file(a.config_file);
    if (!file.ok) {
        err << "tiltbench config set: " << file.error << "\n";
        return kRemoteUsage;
    }
    const auto block = nlohmann::json::parse(file.text, nullptr, false);
    if (!block.is_object()) {
        err << "tiltbench config set: " << a.config_file << " is not a JSON object\n";
        return kRemoteUsage;
    }
    const std::string plural = a.config_kind == "part" ? "parts/" : a.config_kind == "profile" ? "profiles/" : "instruments/";
    const std::string path = "/api/v1/config/" + (keyed ? plural + path_segment(a.config_key) : a.config_kind);
    const auto ans = c.call("PUT", path, json_text(block));
    if (ans.exit != kRemoteOk) return ans.exit;
    if (a.json) out << json_text(ans.body, 2) << "\n";
    else out << "changed " << a.config_kind << (keyed ? " " + a.config_key : "") << " in " << text_of(ans.body, "changes_file")
             << "; " << text_of(ans.body, "reload") << "\n";
    return kRemoteOk;
}

}  // namespace tiltbench::daemon::remote
