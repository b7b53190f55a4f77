// The `tiltbench` commands that talk to tiltbenchd over its REST API.
#include <cctype>
#include <cstdio>
#include <ostream>

#include "client.hpp"
#include "tiltbench/daemon/analysis.hpp"

namespace tiltbench::daemon {

using nlohmann::json;
using remote::Answer;
using remote::Client;

namespace {

// Percent-encode one path segment (serials and lots are arbitrary text).
std::string path_segment(const std::string& s) {
    std::string out;
    char buf[4];
    for (unsigned char c : s) {
        if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~') {
            out += static_cast<char>(c);
        } else {
            std::snprintf(buf, sizeof buf, "%%%02X", c);
            out += buf;
        }
    }
    return out;
}

std::string num(const json& v, const char* fmt) {
    if (!v.is_number()) return "-";
    char b[32];
    std::snprintf(b, sizeof b, fmt, v.get<double>());
    return b;
}

}  // namespace

void remote::print_run(const json& run, std::ostream& out) {
    out << "run " << run["id"] << ": " << run.value("state", "?") << ", profile " << run.value("profile", "") << "\n";
    char buf[256];
    std::snprintf(buf, sizeof buf, "%-16s %-26s %10s %10s  %s\n", "device", "estimator", "E deg", "u(E) deg", "");
    out << buf;
    for (const auto& s : run["sweeps"]) {
        for (const auto& e : s["estimates"]) {
            std::snprintf(buf, sizeof buf, "%-16s %-26s %10s %10s  %s\n", s.value("device", "").c_str(),
                          e.value("estimator", "").c_str(), num(e["misalignment_deg"], "%+.4f").c_str(),
                          num(e["uncertainty_deg"], "%.4f").c_str(), e.value("ok", false) ? "" : "could not run");
            out << buf;
        }
        const auto& v = s["verdict"];
        out << s.value("device", "") << ": " << s.value("points", 0) << " points, " << s.value("status", "");
        if (v.is_object())
            out << ", verdict " << (v.value("pass", false) ? "PASS" : "FAIL") << " (" << v.value("estimator", "") << " |E| "
                << num(v["misalignment_deg"], "%.4f") << " vs limit " << num(v["limit_deg"], "%.3f") << " deg)";
        if (!s.value("reason", "").empty()) out << " — " << s.value("reason", "");
        out << "\n";
    }
}


int cmd_remote(const RemoteArgs& a, std::ostream& out, std::ostream& err) {
    Client c(a, err);
    if (const int v = c.check_version(); v != kRemoteOk) return v;
    const auto& cmd = a.command;
    auto emit = [&](const Answer& ans, auto&& human) {
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) out << json_text(ans.body, 2) << "\n";
        else human(ans.body);
        return kRemoteOk;
    };
    if (cmd == "station") {
        return emit(c.call("GET", "/api/v1/station"), [&](const json& j) {
            out << "station " << j.value("name", "") << " (fixture " << j.value("fixture", "") << "), engine "
                << j.value("state", "") << "\n";
            for (const auto& d : j["drivers"])
                out << "  " << d.value("role", "") << ": " << d.value("type", "") << " " << d.value("make", "") << " "
                    << d.value("model", "") << " at " << d.value("address", "") << (d.value("connected", false) ? ", connected" : ", NOT connected")
                    << "\n";
            if (!j.value("last_error", "").empty()) out << "  last error: " << j.value("last_error", "") << "\n";
        });
    }
    if (cmd == "sweep start") {
        json body = {{"devices", a.devices}, {"lot", a.lot}, {"part_number", a.part_number}, {"orientation", a.orientation}};
        if (!a.profile.empty()) body["profile"] = a.profile;
        if (!a.operator_name.empty()) body["operator"] = a.operator_name;
        if (a.partner > 0) body["partner"] = a.partner;
        // Where the event stream stands before the run exists: following replays from there.
        long long events_after = -1;
        if (a.follow) {
            const auto h = c.call("GET", "/api/v1/health");
            if (h.exit == kRemoteOk && h.body.is_object()) events_after = h.body.value("last_event_id", -1LL);
        }
        const auto started = c.call("POST", "/api/v1/sweeps", json_text(body));
        if (started.exit != kRemoteOk) return started.exit;
        const auto id = started.body["id"].get<long long>();
        if (!a.follow) {
            if (a.json) out << json_text(started.body, 2) << "\n";
            else out << "run " << id << " started\n";
            return kRemoteOk;
        }
        if (!a.json) out << "run " << id << " started\n";
        return remote::follow_run(c, a, id, out, events_after);
    }
    if (cmd == "sweep follow") return remote::follow_run(c, a, a.id, out);
    if (cmd.rfind("prompt ", 0) == 0) {  // show, done, abort
        long long pid = a.id;
        if (pid <= 0 || cmd == "prompt show") {
            const auto cur = c.call("GET", "/api/v1/prompts/current");
            if (cur.exit != kRemoteOk) return cur.exit;
            if (cmd == "prompt show") {
                if (a.json) out << json_text(cur.body, 2) << "\n";
                else {
                    char buf[200];
                    std::snprintf(buf, sizeof buf, "prompt %lld: %s (now %+.2f deg, within %.2f deg for %.1f s takes the point)\n",
                                  cur.body.value("id", 0LL), cur.body.value("text", "").c_str(), cur.body.value("angle_deg", 0.0),
                                  cur.body.value("tolerance_deg", 0.0), cur.body.value("settle_s", 0.0));
                    out << buf;
                }
                return kRemoteOk;
            }
            pid = cur.body.value("id", 0LL);
        }
        const std::string action = cmd == "prompt done" ? "done" : "abort";
        return emit(c.call("POST", "/api/v1/prompts/" + std::to_string(pid), json_text(json{{"action", action}})), [&](const json&) {
            out << "prompt " << pid << ": " << (action == "done" ? "point taken" : "aborted, the run stops") << "\n";
        });
    }
    if (cmd == "sweep status" || cmd == "sweep show") {
        if (a.id <= 0) {
            return emit(c.call("GET", "/api/v1/station"), [&](const json& j) {
                const auto& p = j["progress"];
                out << "engine " << j.value("state", "") << ", run " << p.value("run_id", 0) << ", point " << p.value("point", 0)
                    << " of " << p.value("points_total", 0) << (p.value("reason", "").empty() ? "" : ", " + p.value("reason", "")) << "\n";
            });
        }
        return emit(c.call("GET", "/api/v1/sweeps/" + std::to_string(a.id)), [&](const json& j) {
            if (cmd == "sweep show") return remote::print_run(j, out);
            out << "run " << a.id << ": " << j.value("state", "");
            for (const auto& s : j["sweeps"]) out << ", " << s.value("device", "") << " " << s.value("points", 0) << " points";
            out << "\n";
        });
    }
    if (cmd == "sweep pause" || cmd == "sweep resume" || cmd == "sweep abort" || cmd == "sweep analyse") {
        const std::string action = cmd.substr(6);
        return emit(c.call("POST", "/api/v1/sweeps/" + std::to_string(a.id) + "/" + action),
                    [&](const json& j) { out << "run " << a.id << ": " << j.value("state", "") << "\n"; });
    }
    if (cmd == "sweep points") {
        const auto r = c.call("GET", "/api/v1/sweeps/" + std::to_string(a.id) + "/points.csv");
        if (r.exit != kRemoteOk) return r.exit;
        out << r.text;
        return kRemoteOk;
    }
    if (cmd == "device history") {
        return emit(c.call("GET", "/api/v1/devices/" + path_segment(a.serial) + "/history"), [&](const json& j) {
            out << "device " << a.serial << "\n";
            for (const auto& s : j["sweeps"]) {
                std::string sine = "-";
                for (const auto& e : s["estimates"])
                    if (e.value("estimator", "") == "sine_fit") sine = num(e["misalignment_deg"], "%+.4f") + " deg";
                const auto& v = s["verdict"];
                out << "  " << s.value("started_utc", "") << "  run " << s.value("run_id", 0) << "  " << s.value("status", "")
                    << "  lot " << (s["lot"].is_string() ? s["lot"].get<std::string>() : "-") << "  sine_fit " << sine << "  "
                    << (v.is_object() ? (v.value("pass", false) ? "PASS" : "FAIL") : "no verdict") << "\n";
            }
        });
    }
    if (cmd == "lot list") {
        return emit(c.call("GET", "/api/v1/lots"), [&](const json& j) {
            for (const auto& l : j["lots"])
                out << l.value("lot", "") << "  " << l.value("part_number", "") << "  " << l.value("devices", 0) << " devices, "
                    << l.value("sweeps", 0) << " sweeps, last " << l.value("last_activity_utc", "") << "\n";
        });
    }
    if (cmd == "lot show") {
        return emit(c.call("GET", "/api/v1/lots/" + path_segment(a.lot)), [&](const json& j) {
            out << "lot " << a.lot << "\n";
            char buf[256];
            std::snprintf(buf, sizeof buf, "%-26s %7s %9s %9s %9s %9s %9s %7s  %s\n", "estimator", "devices", "mean", "stddev",
                          "mean|E|", "median", "max", "yield", "outliers");
            out << buf;
            for (auto it = j["estimators"].begin(); it != j["estimators"].end(); ++it) {
                const auto& s = it.value();
                std::string outl;
                for (const auto& o : s["outliers"]) outl += o.value("serial", "") + " ";
                std::snprintf(buf, sizeof buf, "%-26s %7d %9s %9s %9s %9s %9s %7s  %s\n", it.key().c_str(), s.value("devices", 0),
                              num(s["mean_deg"], "%+.4f").c_str(), num(s["stddev_deg"], "%.4f").c_str(),
                              num(s["mean_abs_deg"], "%.4f").c_str(), num(s["median_deg"], "%+.4f").c_str(),
                              num(s["max_deg"], "%+.4f").c_str(), num(s["yield"], "%.3f").c_str(), outl.c_str());
                out << buf;
            }
        });
    }
    err << "tiltbench: unknown command '" << cmd << "'\n";
    return kRemoteUsage;
}

}  // namespace tiltbench::daemon
