// The `tiltbench` commands that talk to tiltbenchd over its REST API.
#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <cmath>
#include <cstdio>
#include <ostream>

#include "client.hpp"
#include "print.hpp"
#include "spawn.hpp"
#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/result.hpp"

namespace tiltbench::daemon {

using nlohmann::json;
using remote::Answer;
using remote::Client;

using namespace cli_text;

int cmd_plan_from_station(PlanArgs plan, const RemoteArgs& a, std::ostream& out, std::ostream& err) {
    Client c(a, err);
    if (const int v = c.check_version(); v != kRemoteOk) return v;
    const auto st = c.call("GET", "/api/v1/station");
    if (st.exit != kRemoteOk) return st.exit;
    const auto& t = st.body["timing"];
    if (!t.is_object()) {
        err << "tiltbench plan: the station has no completed sweep to measure its pace from: give --point-s\n";
        return kExitBadInput;
    }
    const double per_point = t.value("seconds_per_point", 0.0);
    const int m = t.value("samples_per_point", 0);
    plan.point_s = std::max(0.0, per_point - m * plan.sample_s);
    out << strformat("timing from run %lld: %.3f s a point at %d samples (median gap), so %.3f s to move a step and "
                     "settle at %g s a sample\n",
                     t.value("run_id", 0LL), per_point, m, plan.point_s, plan.sample_s);
    return cmd_plan(plan, out, err);
}

// tiltbench certificate SERIAL -o FILE [--sweep ID] [--pdf]: the service's
// HTML as it is, or printed to PDF by headless Chromium (Debian chromium).
int certificate(Client& c, const RemoteArgs& a, std::ostream& out, std::ostream& err) {
    const auto path = "/api/v1/devices/" + path_segment(a.serial) + "/certificate" + query({{"sweep", count(a.id)}});
    const auto r = c.call("GET", path);
    if (r.exit != kRemoteOk) return r.exit;
    const std::string html_path = a.pdf ? a.output + ".html" : a.output;
    {
        std::ofstream f(html_path, std::ios::binary);
        f << r.text;
        if (!f.flush()) {
            err << "tiltbench certificate: cannot write " << html_path << ": " << std::strerror(errno) << "\n";
            return kRemoteUsage;
        }
    }
    if (!a.pdf) {
        out << "wrote " << a.output << " (HTML, " << r.text.size() << " bytes)\n";
        return kRemoteOk;
    }
    std::string why;
    const auto absolute = std::filesystem::absolute(html_path).string();
    if (run_program({"chromium", "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--no-pdf-header-footer", "--print-to-pdf=" + a.output,
                     "file://" + absolute},
                    why) != 0 ||
        !std::filesystem::exists(a.output)) {
        err << "tiltbench certificate: --pdf prints through headless Chromium (apt-get install chromium), which failed: "
            << (why.empty() ? "no PDF written" : why) << "; the HTML is in " << html_path << "\n";
        return kRemoteUsage;
    }
    std::remove(html_path.c_str());
    out << "wrote " << a.output << " (PDF by headless Chromium)\n";
    return kRemoteOk;
}

namespace {

// What a remote command's handler works with: the client, the arguments,
// where it writes, and emit (the daemon's JSON with --json, else its own text).
struct Ctx {
    Client& c;
    const RemoteArgs& a;
    std::ostream& out;
    std::ostream& err;
    const std::string& cmd;
    template <class Human>
    int emit(const Answer& ans, Human&& human) {
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) out << json_text(ans.body, 2) << "\n";
        else human(ans.body);
        return kRemoteOk;
    }
};

int run_station(Ctx& x) {
    Client& c = x.c;
    std::ostream& out = x.out;
    return x.emit(c.call("GET", "/api/v1/station"), [&](const json& j) {
        out << "station " << j.value("name", "") << " (fixture " << j.value("fixture", "") << "), engine "
            << j.value("state", "") << "\n";
        for (const auto& d : j["drivers"]) {
            out << "  " << d.value("role", "") << ": " << d.value("type", "") << " " << d.value("make", "") << " "
                << d.value("model", "") << " at " << d.value("address", "") << (d.value("connected", false) ? ", connected" : ", NOT connected")
                << "\n";
            // What the driver checked when it opened the device (a preset's checks).
            for (const auto& c : d.value("checks", json::array()))
                out << "    " << (c.value("ok", false) ? "ok  " : "FAIL") << " " << c.value("name", "") << ": "
                    << c.value("detail", "") << "\n";
        }
        out << "  " << fixture_offset_line(j.value("fixture_offset", json::object())) << "\n";
        out << "  " << replication_line(j.value("replication", json())) << "\n";
        for (const auto& p : j.value("publish", json::array())) out << "  " << publisher_line(p) << "\n";
        if (!j.value("last_error", "").empty()) out << "  last error: " << j.value("last_error", "") << "\n";
    });
}

int run_fixture(Ctx& x) {
    Client& c = x.c;
    std::ostream& out = x.out;
    return x.emit(c.call("GET", "/api/v1/fixture"), [&](const json& j) {
        out << "fixture " << text_of(j, "name") << ": " << fixture_offset_line(j) << "\n";
        char buf[400];
        const char* row = "%-24s %10s %9s %8s %5s %8s %7s %9s  %s\n";
        std::snprintf(buf, sizeof buf, row, "measured", "f deg", "u(f) deg", "age d", "runs", "devices", "chi2", "p", "pair");
        out << buf;
        for (const auto& o : j.value("history", json::array())) {
            const std::string runs = o["run_id"].is_number() ? std::to_string(o["partner_run_id"].is_number() ? o["partner_run_id"].get<long long>() : 0) + "+" +
                                                                   std::to_string(o["run_id"].get<long long>())
                                                             : "-";
            const auto& ok = o["consistent"];
            std::snprintf(buf, sizeof buf, row, text_of(o, "measured_utc").c_str(), num(o["offset_deg"], "%+.4f").c_str(),
                          num(o["uncertainty_deg"], "%.4f").c_str(), num(o["age_days"], "%.1f").c_str(), runs.c_str(),
                          std::to_string(o.value("devices", 1)).c_str(), num(o["chi2"], "%.2f").c_str(),
                          num(o["p_value"], "%.3g").c_str(),
                          ok.is_boolean() ? (ok.get<bool>() ? "consistent" : "INCONSISTENT: not used") : "untested");
            out << buf;
        }
    });
}

int run_sweep_start(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    std::string why;
    const auto devices = remote::devices_field(a.devices, why);
    if (!devices) {
        c.error() << "tiltbench sweep start: " << why << "\n";
        return kRemoteUsage;
    }
    json body = {{"devices", *devices}, {"lot", a.lot}, {"part_number", a.part_number}, {"orientation", a.orientation}};
    if (!a.profile.empty()) body["profile"] = a.profile;
    if (!a.operator_name.empty()) body["operator"] = a.operator_name;
    if (!a.customer.empty()) body["customer"] = a.customer;
    if (!a.received_date.empty()) body["received_date"] = a.received_date;
    if (!a.item_condition.empty()) body["item_condition"] = a.item_condition;
    if (a.partner > 0) body["partner"] = a.partner;
    if (a.no_verdict) body["verdict"] = false;
    if (!a.calibration_override.empty()) body["calibration_override"] = a.calibration_override;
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

int run_sweep_follow(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    return remote::follow_run(c, a, a.id, out);
}

int run_campaign(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    return remote::campaign_command(c, a, out);
}

int run_prompt(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const std::string& cmd = x.cmd;
    long long pid = a.id;
    if (pid <= 0 || cmd == "prompt show") {
        const auto cur = c.call("GET", "/api/v1/prompts/current");
        if (cur.exit != kRemoteOk) return cur.exit;
        if (cmd == "prompt show") {
            if (a.json) out << json_text(cur.body, 2) << "\n";
            else if (cur.body.value("kind", "tilt") == "remount")
                out << "prompt " << cur.body.value("id", 0LL) << ": " << cur.body.value("text", "") << "\n";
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
    return x.emit(c.call("POST", "/api/v1/prompts/" + std::to_string(pid), json_text(json{{"action", action}})), [&](const json& j) {
        const bool remount = j.value("kind", "tilt") == "remount";
        out << "prompt " << pid << ": "
            << (action == "done" ? (remount ? "remounted, the next run starts" : "point taken")
                                 : (remount ? "aborted, the campaign ends" : "aborted, the run stops"))
            << "\n";
    });
}

int run_sweep_status(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const std::string& cmd = x.cmd;
    if (a.id <= 0) {
        return x.emit(c.call("GET", "/api/v1/station"), [&](const json& j) {
            const auto& p = j["progress"];
            out << "engine " << j.value("state", "") << ", run " << p.value("run_id", 0) << ", point " << p.value("point", 0)
                << " of " << p.value("points_total", 0) << (p.value("reason", "").empty() ? "" : ", " + p.value("reason", "")) << "\n";
        });
    }
    return x.emit(c.call("GET", "/api/v1/sweeps/" + std::to_string(a.id)), [&](const json& j) {
        if (cmd == "sweep show") return remote::print_run(j, out);
        out << "run " << a.id << ": " << run_state_text(j);
        for (const auto& s : j["sweeps"]) out << ", " << s.value("device", "") << " " << s.value("points", 0) << " points";
        out << "\n";
    });
}

int run_sweep_pause(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const std::string& cmd = x.cmd;
    const std::string action = cmd.substr(6);
    // What was asked, then the state the engine was in when it answered: an
    // abort of a paused run is taken at once, but the run says "aborted" only
    // once the fixture has stopped.
    return x.emit(c.call("POST", "/api/v1/sweeps/" + std::to_string(a.id) + "/" + action), [&](const json& j) {
        const std::string state = j.value("state", ""), was = j.value("was", state);
        out << "run " << a.id << ": ";
        if (action == "abort") out << "abort requested: the fixture stops, every point taken is kept (it was " << was << ")\n";
        else if (action == "pause" && state != "paused") out << "pause requested: it pauses after the point in progress (now " << state << ")\n";
        else if (action == "pause") out << "paused\n";
        else if (action == "resume") out << "resumed (now " << state << ")\n";
        else out << "analysis requested (now " << state << ")\n";
    });
}

int run_certificate(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    std::ostream& err = x.err;
    return certificate(c, a, out, err);
}

int run_sweep_points(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto r = c.call("GET", "/api/v1/sweeps/" + std::to_string(a.id) + "/points.csv" +
                                     query({{"metadata", a.with_metadata ? "comments" : ""}, {"bom", a.bom ? "1" : ""}}));
    if (r.exit != kRemoteOk) return r.exit;
    out << r.text;
    return kRemoteOk;
}

int run_sweep_list(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto path = "/api/v1/sweeps" + query({{"lot", a.lot}, {"device", a.device}, {"part", a.part_number},
                                                {"station", a.station}, {"state", a.state}, {"since", a.since},
                                                {"until", a.until}, {"limit", count(a.limit)}, {"before", count(a.before)}});
    return x.emit(c.call("GET", path), [&](const json& j) {
        char buf[400];
        const char* row = "%6s  %-24s %-12s %-12s %-10s %-12s %-9s %s\n";
        std::snprintf(buf, sizeof buf, row, "run", "started", "lot", "part", "profile", "operator", "state", "devices");
        out << buf;
        for (const auto& r : j["runs"]) {
            std::string devs;
            for (const auto& m : r["sweeps"]) {  // the state of the determination that used the sweep, else its status
                const auto word = state_word(m.value("determination", json(nullptr)));
                devs += (devs.empty() ? "" : " ") + m.value("device", "") + ":" + (word.empty() ? m.value("status", "") : word);
            }
            std::snprintf(buf, sizeof buf, row, std::to_string(r.value("id", 0LL)).c_str(), r.value("started_utc", "").c_str(),
                          r.value("lot", "").c_str(), r.value("part_number", "").c_str(), r.value("profile", "").c_str(),
                          r.value("operator", "").c_str(), r.value("state", "").c_str(), devs.c_str());
            out << buf;
        }
        if (j["next_before"].is_number()) out << "(more: --before " << j["next_before"].get<long long>() << ")\n";
    });
}

int run_device_list(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto path = "/api/v1/devices" + query({{"prefix", a.prefix}, {"after", a.after}, {"limit", count(a.limit)}});
    return x.emit(c.call("GET", path), [&](const json& j) {
        char buf[400];
        const char* row = "%-20s %-12s %6s  %-24s %-12s %s\n";
        std::snprintf(buf, sizeof buf, row, "serial", "part", "sweeps", "last sweep", "last lot", "last determination");
        out << buf;
        for (const auto& d : j["devices"]) {
            const auto last = state_word(d.value("last_state", json(nullptr)));
            std::snprintf(buf, sizeof buf, row, d.value("serial", "").c_str(), d.value("part_number", "").c_str(),
                          std::to_string(d.value("sweeps", 0)).c_str(), d.value("last_utc", "").c_str(),
                          d.value("last_lot", "").c_str(), last.empty() ? "-" : last.c_str());
            out << buf;
        }
        if (j["next_after"].is_string()) out << "(more: --after " << j["next_after"].get<std::string>() << ")\n";
    });
}

int run_device_history(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto base = "/api/v1/devices/" + path_segment(a.serial) + "/history";
    if (a.csv) {
        const auto r = c.call("GET", base + ".csv");
        if (r.exit != kRemoteOk) return r.exit;
        out << r.text;
        return kRemoteOk;
    }
    return x.emit(c.call("GET", base), [&](const json& j) {
        out << "device " << a.serial << ", newest first (E, u(E), A, B of the judging estimator)\n";
        char buf[400];
        const char* row = "%-24s %5s %-11s %-10s %-8s %-10s %-16s %9s %7s %8s %8s  %s\n";
        std::snprintf(buf, sizeof buf, row, "started", "run", "status", "lot", "profile", "operator", "estimator", "E deg",
                      "u(E)", "A V", "B V/g", "determination");
        out << buf;
        for (const auto& s : j["sweeps"]) {
            const auto& v = s["verdict"];
            const std::string judge = v.is_object() ? v.value("estimator", "sine_fit") : "sine_fit";
            json e = json::object();
            for (const auto& x : s["estimates"])
                if (x.value("estimator", "") == judge) e = x;
            std::snprintf(buf, sizeof buf, row, s.value("started_utc", "").c_str(), std::to_string(s.value("run_id", 0LL)).c_str(),
                          s.value("status", "").c_str(), text_of(s, "lot").c_str(), text_of(s, "profile").c_str(),
                          (text_of(s, "operator").empty() ? "-" : text_of(s, "operator")).c_str(), judge.c_str(),
                          num(e.value("misalignment_deg", json(nullptr)), "%+.4f").c_str(),
                          num(e.value("uncertainty_deg", json(nullptr)), "%.4f").c_str(),
                          num(e.value("offset_v", json(nullptr)), "%.4f").c_str(),
                          num(e.value("sensitivity_v_per_g", json(nullptr)), "%.4f").c_str(),
                          determination_text(s.value("determination", json(nullptr))).c_str());
            out << buf;
        }
    });
}

int run_device_vector(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    return x.emit(c.call("GET", "/api/v1/devices/" + path_segment(a.serial) + "/vector"), [&](const json& j) {
        const auto axis = [&](const char* name, const char* pair) {
            const auto& x = j[name];
            out << "  " << name << " (" << pair << " deg): "
                << (x.is_object() ? num(x["misalignment_deg"], "%+.4f") + " +/- " + num(x["uncertainty_deg"], "%.4f") +
                                        " deg, run " + std::to_string(x.value("run_id", 0LL)) + ", " + text_of(x, "started_utc")
                                  : std::string("no consistent reversal pair"))
                << "\n";
        };
        out << "device " << a.serial << "\n";
        axis("x", "0/180");
        axis("y", "90/270");
        const auto& v = j["vector"];
        if (!v.is_object()) {
            out << "  no vector: " << text_of(j, "reason") << "\n";
            return;
        }
        out << "  |E| " << num(v["magnitude_deg"], "%.4f") << " +/- " << num(v["magnitude_u_deg"], "%.4f") << " deg, direction "
            << num(v["direction_deg"], "%+.1f") << " +/- " << num(v["direction_u_deg"], "%.1f") << " deg from x towards y"
            << (v.value("resolved", false) ? "" : " (|E| within 3 u of zero: the direction is not resolved)") << "\n";
        out << "  cov(|E|, direction) " << num(v["cov_magnitude_direction_deg2"], "%+.3g") << " deg^2\n";
    });
}

int run_lot_list(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto path = "/api/v1/lots" + query({{"part", a.part_number}, {"since", a.since}, {"until", a.until},
                                              {"limit", count(a.limit)}, {"offset", count(a.offset)}});
    return x.emit(c.call("GET", path), [&](const json& j) {
        char buf[400];
        const char* row = "%-14s %-12s %7s %6s  %-24s %-24s %s\n";
        std::snprintf(buf, sizeof buf, row, "lot", "part", "devices", "sweeps", "first sweep", "last sweep", "yield");
        out << buf;
        for (const auto& l : j["lots"]) {
            const std::string yield = l["yield"].is_number()
                                          ? num(json(100.0 * l["yield"].get<double>()), "%.1f%%") + " (" +
                                                std::to_string(l.value("passed", 0)) + "/" + std::to_string(l.value("judged", 0)) + ")"
                                          : "-";
            std::snprintf(buf, sizeof buf, row, l.value("lot", "").c_str(), l.value("part_number", "").c_str(),
                          std::to_string(l.value("devices", 0)).c_str(), std::to_string(l.value("sweeps", 0)).c_str(),
                          (text_of(l, "first_utc").empty() ? "-" : text_of(l, "first_utc")).c_str(),
                          (text_of(l, "last_utc").empty() ? "-" : text_of(l, "last_utc")).c_str(), yield.c_str());
            out << buf;
        }
    });
}

int run_lot_show(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto path = "/api/v1/lots/" + path_segment(a.lot) + query({{"since", a.since}, {"until", a.until}});
    return x.emit(c.call("GET", path), [&](const json& j) {
        out << "lot " << a.lot << ", part " << text_of(j, "part_number") << ": " << j.value("devices", 0)
            << " devices (each device's latest determination in the lot)\n";
        const auto& sp = j["spec"];
        if (sp.value("judged", 0) > 0) {
            out << "spec: |E| <= " << num(sp["limit_deg"], "%.3f") << " deg by " << text_of(sp, "estimator") << ": "
                << sp.value("passed", 0) << " of " << sp.value("judged", 0) << " pass, yield "
                << num(sp["yield"].is_number() ? json(100.0 * sp["yield"].get<double>()) : json(nullptr), "%.1f%%")
                << ", Cpk " << num(sp["cpk"], "%.2f") << "\n";
            if (sp["limits_deg"].size() > 1) out << "  (the verdicts used " << sp["limits_deg"].size() << " limits: " << sp["limits_deg"].dump() << ")\n";
            for (const auto& f : sp["failures"])
                out << "  FAIL " << f.value("serial", "") << " (sweep " << f.value("sweep_id", 0LL) << "): E "
                    << num(f["misalignment_deg"], "%+.4f") << " deg\n";
        } else {
            out << "spec: no device of the lot was judged\n";
        }
        if (!sp["unjudged"].empty()) {
            out << "  not judged:";
            for (const auto& u : sp["unjudged"]) out << " " << u.get<std::string>();
            out << "\n";
        }
        char buf[400];
        const char* row = "%-26s %7s %9s %9s %9s %9s %9s %9s  %s\n";
        if (text_of(sp, "estimator") == est::kReversal)
            out << "(reversal: each device's pair; the methods' rows: its latest sweep as measured, at that sweep's "
                   "orientation)\n";
        std::snprintf(buf, sizeof buf, row, "estimator", "devices", "mean", "stddev", "median", "MAD", "min", "max",
                      "outliers (modified z > 3.5, lots of 5+)");
        out << buf;
        // The judging estimator first, then the paper's order.
        std::vector<std::string> order;
        if (!text_of(sp, "estimator").empty()) order.push_back(text_of(sp, "estimator"));
        for (const char* name : est::kResultNames)
            if (name != text_of(sp, "estimator")) order.push_back(name);
        for (const auto& name : order) {
            if (!j["estimators"].contains(name)) continue;
            const auto& e = j["estimators"][name];
            std::string outl;
            for (const auto& o : e["outliers"])
                outl += o.value("serial", "") + " (" + num(o["misalignment_deg"], "%+.3f") + ", z " + num(o["z"], "%+.1f") + ") ";
            std::snprintf(buf, sizeof buf, row, name.c_str(), std::to_string(e.value("devices", 0)).c_str(),
                          num(e["mean_deg"], "%+.4f").c_str(), num(e["stddev_deg"], "%.4f").c_str(),
                          num(e["median_deg"], "%+.4f").c_str(), num(e["mad_deg"], "%.4f").c_str(),
                          num(e["min_deg"], "%+.4f").c_str(), num(e["max_deg"], "%+.4f").c_str(), outl.c_str());
            out << buf;
        }
        for (const auto& r : j["retests"]) {
            out << "retest: " << r.value("serial", "") << " counts sweep " << r.value("used_sweep_id", 0LL) << "; earlier";
            for (const auto& id : r["earlier_sweep_ids"]) out << " " << id.get<long long>();
            out << "\n";
        }
        if (j.contains("release")) {
            out << "release:\n";
            remote::print_signatures(j["release"]["signatures"], out);
        }
    });
}

int run_lot_export(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto path = "/api/v1/lots/" + path_segment(a.lot) + (a.json ? "/devices.json" : "/devices.csv") +
                      query({{"estimator", a.estimator},
                             {"metadata", !a.json && a.with_metadata ? "comments" : ""},
                             {"bom", !a.json && a.bom ? "1" : ""}});
    const auto r = c.call("GET", path);
    if (r.exit != kRemoteOk) return r.exit;
    out << (a.json ? json_text(r.body, 2) + "\n" : r.text);
    return kRemoteOk;
}

int run_part_trend(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto path = "/api/v1/parts/" + path_segment(a.part_number) + "/lots" + query({{"since", a.since}, {"until", a.until}});
    return x.emit(c.call("GET", path), [&](const json& j) {
        out << "part " << a.part_number << ", limit " << num(j["limit_deg"], "%.3f") << " deg; lots in time order\n";
        char buf[400];
        const char* row = "%-14s %-24s %-14s %7s %9s %9s %8s %6s\n";
        std::snprintf(buf, sizeof buf, row, "lot", "first sweep", "estimator", "devices", "mean", "stddev", "yield", "Cpk");
        out << buf;
        for (const auto& t : j["lots"]) {
            std::snprintf(buf, sizeof buf, row, t.value("lot", "").c_str(), t.value("first_utc", "").c_str(),
                          (text_of(t, "estimator").empty() ? "-" : text_of(t, "estimator")).c_str(),
                          std::to_string(t.value("devices", 0)).c_str(), num(t["mean_deg"], "%+.4f").c_str(),
                          num(t["stddev_deg"], "%.4f").c_str(),
                          num(t["yield"].is_number() ? json(100.0 * t["yield"].get<double>()) : json(nullptr), "%.1f%%").c_str(),
                          num(t["cpk"], "%.2f").c_str());
            out << buf;
        }
    });
}

int run_determination_list(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    return x.emit(c.call("GET", "/api/v1/devices/" + path_segment(a.serial) + "/determinations"), [&](const json& j) {
        out << "device " << a.serial << ", newest first\n";
        for (const auto& d : j["determinations"]) {
            out << determination_line(d) << "\n    lot " << text_of(d, "lot") << ", decided " << text_of(d, "decided_utc")
                << ", sweeps";
            for (const auto& s : d["sweeps"]) out << " " << s.get<long long>();
            if (d["supersedes"].is_number()) out << ", supersedes " << d["supersedes"].get<long long>();
            out << "\n";
        }
        if (j["determinations"].empty()) out << "(none yet)\n";
    });
}

int run_determination_show(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    return x.emit(c.call("GET", "/api/v1/determinations/" + std::to_string(a.id)), [&](const json& d) {
        out << determination_line(d) << "\n  lot " << text_of(d, "lot") << ", part " << text_of(d, "part_number")
            << ", decided " << text_of(d, "decided_utc") << ", estimator " << text_of(d, "estimator") << "\n  sweeps";
        for (const auto& s : d["sweeps"]) out << " " << s.get<long long>();
        out << " (judged: " << d.value("sweep_id", 0LL) << ", run " << d.value("run_id", 0LL) << ")\n";
        if (d["supersedes"].is_number()) out << "  supersedes " << d["supersedes"].get<long long>() << "\n";
        if (d["superseded_by"].is_number()) out << "  superseded by " << d["superseded_by"].get<long long>() << "\n";
        if (text_of(d, "state") == "review")
            out << "  an engineer decides it: tiltbench determination review " << a.id << " --accept | --reject --note TEXT\n";
        if (d.contains("signatures")) remote::print_signatures(d["signatures"], out);
        if (d.contains("certificate") && d["certificate"].is_object()) {
            const auto& cert = d["certificate"];
            out << "  certificate " << text_of(cert, "number") << ", issued " << text_of(cert, "issued_utc");
            if (cert["replaces"].is_string()) out << ", replaces " << cert["replaces"].get<std::string>();
            if (cert["replaced_by"].is_string()) out << ", WITHDRAWN: replaced by " << cert["replaced_by"].get<std::string>();
            out << "\n";
        } else if (d.contains("certificate")) {
            out << "  no certificate issued yet (tiltbench certificate " << text_of(d, "serial") << " issues it)\n";
        }
    });
}

int run_determination_review(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    json body{{"decision", a.decision}};
    if (!a.note.empty()) body["note"] = a.note;
    return x.emit(c.call("POST", "/api/v1/determinations/" + std::to_string(a.id) + "/review", json_text(body)),
                [&](const json& d) { out << determination_line(d) << "\n"; });
}

int run_people(Ctx& x) { return remote::people_command(x.c, x.a, x.out, x.err); }
int run_config(Ctx& x) { return remote::config_command(x.c, x.a, x.out, x.err); }
int run_publish(Ctx& x) { return remote::publish_command(x.c, x.a, x.out, x.err); }

int run_audit(Ctx& x) {
    Client& c = x.c;
    const RemoteArgs& a = x.a;
    std::ostream& out = x.out;
    const auto path = "/api/v1/audit" + query({{"since", a.since}, {"until", a.until}, {"run", count(a.run)},
                                               {"limit", count(a.limit)}, {"before", count(a.before)}});
    return x.emit(c.call("GET", path), [&](const json& j) {
        for (const auto& e : j["entries"]) {
            out << text_of(e, "time_utc") << "  ";
            if (!text_of(e, "station").empty()) out << text_of(e, "station") << "  ";  // the lab's: whose entry
            out << (text_of(e, "user").empty() ? "-" : text_of(e, "user")) << "  " << text_of(e, "client") << "  " << text_of(e, "action") << "  "
                << text_of(e, "outcome") << " " << e.value("status", 0);
            if (e["run_id"].is_number()) out << "  run " << e["run_id"].get<long long>();
            if (!text_of(e, "reason").empty()) out << "  — " << text_of(e, "reason");
            out << "\n";
        }
        if (j["next_before"].is_number()) out << "(more: --before " << j["next_before"].get<long long>() << ")\n";
    });
}

// The commands that talk to tiltbenchd, by name (RemoteArgs::command, set by
// main's command table); `prefix`: every command that begins so.
struct RemoteCommand {
    const char* name;
    bool prefix;
    int (*run)(Ctx&);
};
constexpr RemoteCommand kRemoteCommands[] = {
    {"station", false, run_station},
    {"fixture", false, run_fixture},
    {"sweep start", false, run_sweep_start},
    {"sweep follow", false, run_sweep_follow},
    {"campaign ", true, run_campaign},
    {"prompt ", true, run_prompt},
    {"sweep status", false, run_sweep_status},
    {"sweep show", false, run_sweep_status},
    {"sweep pause", false, run_sweep_pause},
    {"sweep resume", false, run_sweep_pause},
    {"sweep abort", false, run_sweep_pause},
    {"sweep analyse", false, run_sweep_pause},
    {"certificate", false, run_certificate},
    {"sweep points", false, run_sweep_points},
    {"sweep list", false, run_sweep_list},
    {"device list", false, run_device_list},
    {"device history", false, run_device_history},
    {"device vector", false, run_device_vector},
    {"lot list", false, run_lot_list},
    {"lot show", false, run_lot_show},
    {"lot export", false, run_lot_export},
    {"part trend", false, run_part_trend},
    {"determination list", false, run_determination_list},
    {"determination show", false, run_determination_show},
    {"determination review", false, run_determination_review},
    {"audit", false, run_audit},
    {"user ", true, run_people},
    {"determination sign", false, run_people},
    {"lot sign", false, run_people},
    {"db verify", false, run_people},
    {"config ", true, run_config},
    {"publish ", true, run_publish},
};

}  // namespace

int cmd_remote(const RemoteArgs& a, std::ostream& out, std::ostream& err) {
    Client c(a, err);
    if (const int v = c.check_version(); v != kRemoteOk) return v;
    Ctx x{c, a, out, err, a.command};
    for (const auto& rc : kRemoteCommands)
        if (rc.prefix ? a.command.rfind(rc.name, 0) == 0 : a.command == rc.name) return rc.run(x);
    err << "tiltbench: unknown command '" << a.command << "'\n";
    return kRemoteUsage;
}

}  // namespace tiltbench::daemon
