// Internal to the `tiltbench` remote commands: the REST client that turns
// every failure into the exit code and a message saying what to do, and the
// follower of a run (progress bar, operator prompts) that uses it.
// (httplib.h pulls in <resolv.h>: keep it out of the public headers.)
#pragma once

#include <httplib.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "tiltbench/daemon/build_info.hpp"
#include "tiltbench/daemon/remote.hpp"

namespace tiltbench::daemon::remote {

using nlohmann::json;

inline const char* const kCliVersion = software_version();  // project(VERSION)

// "1.12.3" -> {1, 12}; {-1, -1} if it does not start with two numbers.
inline std::pair<int, int> major_minor(const std::string& v) {
    int major = -1, minor = -1;
    return std::sscanf(v.c_str(), "%d.%d", &major, &minor) == 2 ? std::pair{major, minor} : std::pair{-1, -1};
}

struct Answer {
    int exit = kRemoteOk;
    int status = 0;
    json body;
    std::string text;
};

class Client {
public:
    std::ostream& error() { return err_; }  // where a command says why it refused before asking
    Client(const RemoteArgs& a, std::ostream& err) : a_(a), err_(err), cli_(a.url) {
        cli_.set_connection_timeout(3, 0);
        cli_.set_read_timeout(30, 0);
        cli_.set_tcp_nodelay(true);
    }
    const std::string& url() const { return a_.url; }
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
            err_ << "tiltbench: tiltbenchd " << v << " is " << (major_minor(v) > major_minor(kCliVersion) ? "newer" : "older") << " than this tiltbench "
                 << kCliVersion << ": install matching versions\n";
            return kRemoteVersion;
        }
        return kRemoteOk;
    }
    // quiet: say nothing of a 4xx (the caller handles it, e.g. 404 "no prompt").
    Answer call(const std::string& method, const std::string& path, const std::string& body = "", bool quiet = false) {
        httplib::Headers h;
        if (!token_.empty() || load_token()) h.emplace("Authorization", "Bearer " + token_);
        auto r = method == "GET"   ? cli_.Get(path.c_str(), h)
                 : method == "PUT" ? cli_.Put(path.c_str(), h, body, "application/json")
                                   : cli_.Post(path.c_str(), h, body, "application/json");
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
        // 409 "busy": another run holds the bench (exit 5); any other refusal,
        // a 409 "conflict" (nothing to resume, ...) included, exits 1.
        const bool busy = r->status == 409 && a.body.is_object() && a.body.value("error", "") == "busy";
        if (quiet) {
            a.exit = r->status == 401 ? kRemoteAuth : busy ? kRemoteBusy : kRemoteRefused;
        } else if (r->status == 401) {
            err_ << "tiltbench: tiltbenchd refused the request: " << detail << "\n"
                 << "  give a token with --token-file: the service's token file, or a user's (tiltbench user token NAME) ("
                 << (a_.token_file.empty() ? "none given" : a_.token_file) << ")\n";
            a.exit = kRemoteAuth;
        } else if (busy) {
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

// Follow run `id` to its end from the event stream: a progress bar on a
// terminal (plain lines otherwise), operator prompts with the live reading,
// keys when stdin is a terminal (Enter takes the point, `a` aborts, Ctrl-C
// asks abort or detach). Prints the result table (or JSON) at the end.
// Returns kRemoteOk (completed), kRemoteRunEnded, kRemoteDetached or a
// client error's code (the client has said why on its error stream).
// `events_after`: the daemon's last event id read before the run was started,
// so that the stream replays everything of the run (its first prompt too).
int follow_run(Client& c, const RemoteArgs& a, long long id, std::ostream& out, long long events_after = -1);

// The request's "devices" from --device options: all SLOT=SERIAL ({"G": "SN7"}, each in its slot) or all
// plain serials (an array, in slot order). None when they mix the two or a side is empty: `error` says why.
inline std::optional<json> devices_field(const std::vector<std::string>& given, std::string& error) {
    json slotted = json::object(), ordered = json::array();
    for (const auto& d : given) {
        const auto eq = d.find('=');
        if (eq == std::string::npos) {
            ordered.push_back(d);
            continue;
        }
        if (eq == 0 || eq + 1 == d.size()) {
            error = "--device " + d + ": give SLOT=SERIAL (G=SN7) or a serial alone";
            return std::nullopt;
        }
        if (slotted.contains(d.substr(0, eq))) {
            error = "--device " + d + ": slot " + d.substr(0, eq) + " is given twice";
            return std::nullopt;
        }
        slotted[d.substr(0, eq)] = d.substr(eq + 1);
    }
    if (!slotted.empty() && !ordered.empty()) {
        error = "--device: give every device as SLOT=SERIAL, or every one as a serial alone (in slot order), not both";
        return std::nullopt;
    }
    return slotted.empty() ? ordered : slotted;
}

// tiltbench campaign start|list|show|follow|resume|abort (daemon/cli/campaign.cpp).
int campaign_command(Client& c, const RemoteArgs& a, std::ostream& out);
// tiltbench user ..., determination sign, lot sign (users.cpp)
int people_command(Client& c, const RemoteArgs& a, std::ostream& out, std::ostream& err);
// tiltbench config show|set (daemon/cli/config.cpp).
int config_command(Client& c, const RemoteArgs& a, std::ostream& out, std::ostream& err);
// tiltbench publish status|dead-letters|retry (daemon/cli/publish.cpp).
int publish_command(Client& c, const RemoteArgs& a, std::ostream& out, std::ostream& err);
// A record's signatures as lines ("  signed approved by Ada Lovelace (ada, engineer) 2026-...: comment").
void print_signatures(const nlohmann::json& signatures, std::ostream& out);

// The result table of a run: every estimator per device, points, verdict.
void print_run(const json& run, std::ostream& out);

}  // namespace tiltbench::daemon::remote
