// tiltbench publish status|dead-letters|retry: the station's publishers to
// the factory (GET /api/v1/publish, .../dead-letters, POST .../retry;
// daemon/api/include/tiltbench/daemon/publishing.hpp).
#include <nlohmann/json.hpp>

#include "client.hpp"
#include "print.hpp"

namespace tiltbench::daemon::remote {

using cli_text::path_segment;
using cli_text::publisher_line;
using cli_text::text_of;

int publish_command(Client& c, const RemoteArgs& a, std::ostream& out, std::ostream&) {
    if (a.command == "publish status") {
        const auto ans = c.call("GET", "/api/v1/publish");
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) {
            out << json_text(ans.body, 2) << "\n";
            return kRemoteOk;
        }
        const auto& list = ans.body["publishers"];
        if (list.empty()) out << "publish: none (the config has no \"publish\" block)\n";
        for (const auto& p : list) out << publisher_line(p) << "\n";
        return kRemoteOk;
    }
    const std::string base = "/api/v1/publish/" + path_segment(a.publisher);
    if (a.command == "publish dead-letters") {
        const auto ans = c.call("GET", base + "/dead-letters");
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) {
            out << json_text(ans.body, 2) << "\n";
            return kRemoteOk;
        }
        const auto& list = ans.body["dead_letters"];
        if (list.empty()) out << "publisher " << a.publisher << ": no dead letters\n";
        for (const auto& d : list)
            out << "event " << d.value("seq", 0LL) << " " << text_of(d, "event") << " (" << text_of(d, "occurred_utc") << ", delivery "
                << text_of(d, "delivery_id") << "): set aside " << text_of(d, "parked_utc") << " after " << d.value("attempts", 0)
                << " attempt(s): " << text_of(d, "last_error") << (d.value("retry", false) ? " [to be sent again]" : "") << "\n";
        return kRemoteOk;
    }
    const auto ans = c.call("POST", base + "/retry", "{}");
    if (ans.exit != kRemoteOk) return ans.exit;
    if (a.json) out << json_text(ans.body, 2) << "\n";
    else out << "publisher " << a.publisher << ": " << ans.body.value("dead_letters_retried", 0LL)
             << " dead letter(s) to be sent again, and its wait to retry ended\n";
    return kRemoteOk;
}

}  // namespace tiltbench::daemon::remote
