// tiltbench campaign start|list|show|follow|resume|abort: the REST calls and
// what a person reads of them. Following polls the campaign (its runs follow
// one another, each with its own events) and shows each remount prompt; on a
// terminal Enter answers it done and "a" + Enter aborts the campaign.
#include <poll.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <map>
#include <thread>

#include "client.hpp"
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/core/format.hpp"

namespace tiltbench::daemon::remote {

namespace {

std::string axis_text(const json& a) {
    if (!a.is_object()) return "-";
    return strformat("%+.4f +- %.4f", a.value("misalignment_deg", NAN), a.value("uncertainty_deg", NAN));
}

void print_campaign(const json& c, std::ostream& out) {
    std::string orient;
    for (const auto& o : c["orientations_deg"]) orient += (orient.empty() ? "" : ", ") + std::to_string(o.get<int>());
    out << "campaign " << c.value("id", 0LL) << ": " << c.value("state", "") << ", lot " << c.value("lot", "") << ", part "
        << c.value("part_number", "") << ", at " << orient << " deg";
    if (!c.value("reason", "").empty()) out << " (" << c.value("reason", "") << ")";
    out << "\n";
    for (const auto& r : c["runs"])
        out << strformat("  step %d: %3d deg  run %lld  %s\n", r.value("step", 0) + 1, r.value("orientation_deg", 0),
                         r.value("run_id", 0LL), r.value("state", "").c_str());
    if (c["prompt"].is_object())
        out << "  prompt " << c["prompt"].value("id", 0LL) << ": " << c["prompt"].value("text", "") << "\n";
    if (!c.contains("results")) return;
    out << "  device        E_x (0/180) deg          E_y (90/270) deg         |E| deg            direction deg\n";
    for (const auto& r : c["results"]) {
        std::string mag = "-", dir = "-";
        if (r["vector"].is_object()) {
            const auto& v = r["vector"];
            mag = strformat("%.4f +- %.4f", v.value("magnitude_deg", NAN), v.value("magnitude_u_deg", NAN));
            dir = v.value("resolved", false)
                      ? strformat("%+.1f +- %.1f", v.value("direction_deg", NAN), v.value("direction_u_deg", NAN))
                      : "unresolved";
        }
        out << strformat("  %-12s  %-23s  %-23s  %-17s  %s\n", r.value("serial", "").c_str(), axis_text(r["x"]).c_str(),
                         axis_text(r["y"]).c_str(), mag.c_str(), dir.c_str());
        if (!r["vector"].is_object() && c["orientations_deg"].size() == 4 && c.value("state", "") == "completed")
            out << "                no vector: " << r.value("reason", "") << " (an inconsistent pair is not used)\n";
    }
}

// A line on stdin within `timeout_ms`, if one came.
std::optional<std::string> line_within(int timeout_ms) {
    pollfd p{STDIN_FILENO, POLLIN, 0};
    if (::poll(&p, 1, timeout_ms) <= 0 || !(p.revents & POLLIN)) return std::nullopt;
    std::string line;
    char ch;
    while (::read(STDIN_FILENO, &ch, 1) == 1 && ch != '\n') line += ch;
    return line;
}

bool ended(const std::string& state) {
    return state == "completed" || state == "aborted" || state == "failed" || state == "interrupted";
}

// Until it ends: each run as it starts and ends, each remount prompt; then the results.
int follow_campaign(Client& c, const RemoteArgs& a, long long id, std::ostream& out) {
    const std::string path = "/api/v1/campaigns/" + std::to_string(id);
    std::map<long long, std::string> run_states;  // what was last printed of each run
    long long prompted = 0;
    for (;;) {
        const auto ans = c.call("GET", path);
        if (ans.exit != kRemoteOk) return ans.exit;
        const auto& j = ans.body;
        const std::string state = j.value("state", "");
        for (const auto& r : j["runs"]) {
            auto& printed = run_states[r.value("run_id", 0LL)];
            if (printed == r.value("state", "") || a.json) continue;
            printed = r.value("state", "");
            out << strformat("campaign %lld: step %d of %zu, run %lld at %d deg: %s\n", id, r.value("step", 0) + 1,
                             j["orientations_deg"].size(), r.value("run_id", 0LL), r.value("orientation_deg", 0),
                             printed.c_str());
        }
        if (j["prompt"].is_object() && j["prompt"].value("id", 0LL) != prompted) {
            prompted = j["prompt"].value("id", 0LL);
            if (!a.json)
                out << "prompt " << prompted << ": " << j["prompt"].value("text", "")
                    << (a.interactive ? " (Enter: done, a + Enter: abort)" : " (tiltbench prompt done " + std::to_string(prompted) + ")")
                    << "\n" << std::flush;
        }
        if (ended(state)) {
            if (a.json) out << json_text(j, 2) << "\n";
            else print_campaign(j, out);
            return state == "completed" ? kRemoteOk : kRemoteRunEnded;
        }
        out << std::flush;
        if (a.interactive && prompted && j["prompt"].is_object()) {
            if (const auto line = line_within(300)) {
                const std::string action = *line == "a" ? "abort" : "done";
                const auto r = c.call("POST", "/api/v1/prompts/" + std::to_string(prompted), json_text(json{{"action", action}}));
                if (r.exit != kRemoteOk) return r.exit;
            }
        } else {
            std::this_thread::sleep_for(std::chrono::milliseconds(300));
        }
    }
}

}  // namespace

int campaign_command(Client& c, const RemoteArgs& a, std::ostream& out) {
    const auto& cmd = a.command;
    const std::string path = "/api/v1/campaigns/" + std::to_string(a.id);
    auto emit = [&](const Answer& ans) {
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) out << json_text(ans.body, 2) << "\n";
        else print_campaign(ans.body, out);
        return kRemoteOk;
    };
    if (cmd == "campaign start") {
        std::string why;
        const auto devices = devices_field(a.devices, why);
        if (!devices) {
            c.error() << "tiltbench campaign start: " << why << "\n";
            return kRemoteUsage;
        }
        json body = {{"devices", *devices}, {"lot", a.lot}, {"part_number", a.part_number}, {"orientations", a.orientations}};
        if (!a.profile.empty()) body["profile"] = a.profile;
        if (!a.operator_name.empty()) body["operator"] = a.operator_name;
        if (!a.customer.empty()) body["customer"] = a.customer;
        if (!a.received_date.empty()) body["received_date"] = a.received_date;
        if (!a.item_condition.empty()) body["item_condition"] = a.item_condition;
        if (a.no_verdict) body["verdict"] = false;
        if (!a.calibration_override.empty()) body["calibration_override"] = a.calibration_override;
        const auto started = c.call("POST", "/api/v1/campaigns", json_text(body));
        if (started.exit != kRemoteOk) return started.exit;
        const auto id = started.body.value("id", 0LL);
        if (!a.follow) {
            if (a.json) out << json_text(started.body, 2) << "\n";
            else out << "campaign " << id << " started\n";
            return kRemoteOk;
        }
        if (!a.json) out << "campaign " << id << " started\n";
        return follow_campaign(c, a, id, out);
    }
    if (cmd == "campaign follow") return follow_campaign(c, a, a.id, out);
    if (cmd == "campaign show") return emit(c.call("GET", path));
    if (cmd == "campaign resume") return emit(c.call("POST", path + "/resume", "{}"));
    if (cmd == "campaign abort") return emit(c.call("POST", path + "/abort", "{}"));
    // campaign list
    const auto ans = c.call("GET", "/api/v1/campaigns" + (a.limit ? "?limit=" + std::to_string(a.limit) : std::string()));
    if (ans.exit != kRemoteOk) return ans.exit;
    if (a.json) {
        out << json_text(ans.body, 2) << "\n";
        return kRemoteOk;
    }
    for (const auto& j : ans.body["campaigns"]) {
        std::string orient;
        for (const auto& o : j["orientations_deg"]) orient += (orient.empty() ? "" : ",") + std::to_string(o.get<int>());
        out << strformat("campaign %lld  %-11s  %s  lot %s  part %s  at %s deg  %zu of %zu runs\n", j.value("id", 0LL),
                         j.value("state", "").c_str(), j.value("created_utc", "").c_str(), j.value("lot", "").c_str(),
                         j.value("part_number", "").c_str(), orient.c_str(), j["runs"].size(), j["orientations_deg"].size());
    }
    return kRemoteOk;
}

}  // namespace tiltbench::daemon::remote
