// The `tiltbench` commands that talk to tiltbenchd over its REST API.
// (httplib.h pulls in <resolv.h>: no Eigen in this file.)
#include "tiltbench/daemon/remote.hpp"

#include <httplib.h>

#include <cctype>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <ostream>
#include <thread>

namespace tiltbench::daemon {

using nlohmann::json;

namespace {

constexpr const char* kCliVersion = "0.1.0";
constexpr double kFollowPollS = 0.25;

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

std::string major_minor(const std::string& v) { return v.substr(0, v.rfind('.')); }

struct Answer {
    int exit = kRemoteOk;
    int status = 0;
    json body;
    std::string text;
};

class Client {
public:
    Client(const RemoteArgs& a, std::ostream& err) : a_(a), err_(err), cli_(a.url) {
        cli_.set_connection_timeout(3, 0);
        cli_.set_read_timeout(30, 0);
        cli_.set_tcp_nodelay(true);
    }
    // The daemon's version must match this CLI's major.minor.
    int check_version() {
        auto r = cli_.Get("/api/v1/health");
        if (!r) return unreachable(r.error());
        const auto j = json::parse(r->body, nullptr, false);
        const std::string v = j.is_object() ? j.value("version", "") : "";
        if (v.empty()) {
            err_ << "tiltbench: " << a_.url << " does not answer like tiltbenchd (no version in /api/v1/health)\n";
            return kRemoteVersion;
        }
        if (major_minor(v) != major_minor(kCliVersion)) {
            err_ << "tiltbench: tiltbenchd " << v << " is " << (v > kCliVersion ? "newer" : "older") << " than this tiltbench "
                 << kCliVersion << ": install matching versions\n";
            return kRemoteVersion;
        }
        return kRemoteOk;
    }
    Answer call(const std::string& method, const std::string& path, const std::string& body = "") {
        httplib::Headers h;
        if (!token_.empty() || load_token()) h.emplace("Authorization", "Bearer " + token_);
        auto r = method == "GET" ? cli_.Get(path.c_str(), h) : cli_.Post(path.c_str(), h, body, "application/json");
        Answer a;
        if (!r) {
            a.exit = unreachable(r.error());
            return a;
        }
        a.status = r->status;
        a.text = r->body;
        a.body = json::parse(r->body, nullptr, false);
        if (r->status >= 200 && r->status < 300) return a;
        const std::string detail = a.body.is_object() ? a.body.value("detail", r->body) : r->body;
        if (r->status == 401) {
            err_ << "tiltbench: tiltbenchd refused the request: " << detail << "\n"
                 << "  give the service's token with --token-file (" << (a_.token_file.empty() ? "none given" : a_.token_file) << ")\n";
            a.exit = kRemoteAuth;
        } else if (r->status == 409) {
            err_ << "tiltbench: " << detail << "\n";
            a.exit = kRemoteBusy;
        } else {
            err_ << "tiltbench: " << detail << "\n";
            a.exit = kRemoteRefused;
        }
        return a;
    }

private:
    bool load_token() {
        if (a_.token_file.empty()) return false;
        std::ifstream in(a_.token_file);
        std::getline(in, token_);
        return !token_.empty();
    }
    int unreachable(httplib::Error e) {
        err_ << "tiltbench: cannot reach tiltbenchd at " << a_.url << " (" << httplib::to_string(e) << ")\n"
             << "  is it running? start it with `systemctl start tiltbenchd`, or `tiltbenchd` for the simulated bench\n";
        return kRemoteUnreachable;
    }
    const RemoteArgs& a_;
    std::ostream& err_;
    httplib::Client cli_;
    std::string token_;
};

std::string num(const json& v, const char* fmt) {
    if (!v.is_number()) return "-";
    char b[32];
    std::snprintf(b, sizeof b, fmt, v.get<double>());
    return b;
}

void print_run(const json& run, std::ostream& out) {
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

bool terminal(const std::string& state) {
    return state == "completed" || state == "failed" || state == "aborted" || state == "paused" || state == "interrupted";
}

}  // namespace

int cmd_remote(const RemoteArgs& a, std::ostream& out, std::ostream& err) {
    Client c(a, err);
    if (const int v = c.check_version(); v != kRemoteOk) return v;
    const auto& cmd = a.command;
    auto emit = [&](const Answer& ans, auto&& human) {
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) out << ans.body.dump(2) << "\n";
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
        const auto started = c.call("POST", "/api/v1/sweeps", body.dump());
        if (started.exit != kRemoteOk) return started.exit;
        const auto id = started.body["id"].get<long long>();
        if (!a.follow) {
            if (a.json) out << started.body.dump(2) << "\n";
            else out << "run " << id << " started\n";
            return kRemoteOk;
        }
        if (!a.json) out << "run " << id << " started\n";
        int last_point = -1;
        std::string last_state;
        for (;;) {
            const auto r = c.call("GET", "/api/v1/sweeps/" + std::to_string(id));
            if (r.exit != kRemoteOk) return r.exit;
            const std::string state = r.body.value("state", "");
            const auto& p = r.body.contains("progress") ? r.body["progress"] : json::object();
            const int point = p.value("point", 0);
            if (!a.json && (point != last_point || state != last_state)) {
                char buf[200];
                std::snprintf(buf, sizeof buf, "point %d of %d, target %+.2f deg, angle %+.3f deg, %s, %.1f s\n", point,
                              p.value("points_total", 0), p.value("target_deg", 0.0), p.value("angle_deg", 0.0), state.c_str(),
                              p.value("elapsed_s", 0.0));
                out << buf;
                last_point = point;
                last_state = state;
            }
            if (terminal(state)) {
                if (a.json) out << r.body.dump(2) << "\n";
                else {
                    if (!p.value("reason", "").empty()) out << "reason: " << p.value("reason", "") << "\n";
                    print_run(r.body, out);
                }
                return state == "completed" ? kRemoteOk : kRemoteRunEnded;
            }
            std::this_thread::sleep_for(std::chrono::duration<double>(kFollowPollS));
        }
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
            if (cmd == "sweep show") return print_run(j, out);
            out << "run " << a.id << ": " << j.value("state", "");
            for (const auto& s : j["sweeps"]) out << ", " << s.value("device", "") << " " << s.value("points", 0) << " points";
            out << "\n";
        });
    }
    if (cmd == "sweep pause" || cmd == "sweep resume" || cmd == "sweep abort") {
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
