// The text the `tiltbench` remote commands print (print.hpp): numbers,
// states, verdicts and determinations of the REST API's JSON, made safe for
// a terminal; a run's whole record.
#include "print.hpp"

#include <cctype>
#include <cmath>
#include <cstdio>
#include <ostream>

#include "client.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/result.hpp"

namespace tiltbench::daemon {

using nlohmann::json;

namespace cli_text {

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

// The estimates of a sweep with the judging one first, then the paper's order (as the daemon lists them).
std::vector<json> judging_first(const json& sweep) {
    std::vector<json> out;
    const auto& v = sweep["verdict"];
    const std::string judge = v.is_object() ? v.value("estimator", "") : "";
    for (const auto& e : sweep["estimates"])
        if (e.value("estimator", "") == judge) out.push_back(e);
    for (const auto& e : sweep["estimates"])
        if (e.value("estimator", "") != judge) out.push_back(e);
    return out;
}

// A stored text as a terminal may show it: controls (ESC, which would drive
// the terminal, NUL, CR...), C1 controls and the bidirectional controls
// become visible \uXXXX, so an older record that holds them (db check lists
// them) can neither recolour the screen nor reorder what is printed.
std::string terminal_safe(std::string_view v) {
    std::string out;
    char buf[12];
    for (std::size_t i = 0; i < v.size(); ++i) {
        const auto c = static_cast<unsigned char>(v[i]);
        const auto b1 = i + 1 < v.size() ? static_cast<unsigned char>(v[i + 1]) : 0u;
        const auto b2 = i + 2 < v.size() ? static_cast<unsigned char>(v[i + 2]) : 0u;
        unsigned cp = 0, len = 0;
        if (c < 0x20 || c == 0x7F) cp = c, len = 1;
        else if (c == 0xC2 && b1 >= 0x80 && b1 <= 0x9F) cp = b1, len = 2;                     // C1
        else if (c == 0xD8 && b1 == 0x9C) cp = 0x061C, len = 2;                                // ALM
        else if (c == 0xE2 && b1 == 0x80 && ((b2 >= 0x8E && b2 <= 0x8F) || (b2 >= 0xAA && b2 <= 0xAE)))
            cp = 0x2000u + (b2 - 0x80u), len = 3;                                               // LRM, RLM, LRE..RLO
        else if (c == 0xE2 && b1 == 0x81 && b2 >= 0xA6 && b2 <= 0xA9) cp = 0x2040u + (b2 - 0x80u), len = 3;  // LRI..PDI
        if (len == 0) {
            out += static_cast<char>(c);
            continue;
        }
        std::snprintf(buf, sizeof buf, "\\u%04X", cp);
        out += buf;
        i += len - 1;
    }
    return out;
}

std::string text_of(const json& j, const char* key) {
    return j.is_object() && j.contains(key) && j[key].is_string() ? terminal_safe(j[key].get<std::string>()) : "";
}

// A determination's state as a word (PASS, FAIL, NO_VERDICT, PENDING, REVIEW): of a state,
// or of a reference {"id", "state"}; '' for none.
std::string state_word(const json& d) {
    std::string w = d.is_string() ? d.get<std::string>() : text_of(d, "state");
    for (auto& ch : w) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
    return w;
}

// "determination 12 of SN7: FAIL, two_axis plan, magnitude +1.9812 +/- 0.0210 deg (U ...), limit 1 deg by simple — why"
std::string determination_line(const json& d) {
    std::string out = "determination " + std::to_string(d.value("id", 0LL)) + " of " + text_of(d, "serial") + ": " +
                      state_word(d) + ", " + text_of(d, "kind") + " plan";
    if (d["value_deg"].is_number())
        out += ", " + text_of(d, "quantity") + " " + num(d["value_deg"], "%+.4f") + " +/- " + num(d["u_deg"], "%.4f") + " deg (U " +
               num(d["U_deg"], "%.4f") + ", k " + num(d["k"], "%.2f") + ")";
    if (d["limit_deg"].is_number()) out += ", limit " + num(d["limit_deg"], "%g") + " deg by " + text_of(d, "rule");
    if (d["false_accept_probability"].is_number()) out += ", false-accept probability " + num(d["false_accept_probability"], "%.2g");
    if (!text_of(d, "reason").empty()) out += " — " + text_of(d, "reason");
    return out;
}

// "12 PASS": the determination that used a sweep, "-" for none.
std::string determination_text(const json& ref) {
    return ref.is_object() ? std::to_string(ref.value("id", 0LL)) + " " + state_word(ref) : "-";
}

std::string verdict_text(const json& v) {
    if (!v.is_object()) return "no verdict";
    if (!v["misalignment_deg"].is_number())  // nothing to judge: not passed, and why
        return "FAIL (" + v.value("estimator", "") + " has no value: " +
               (text_of(v, "reason").empty() ? std::string("it could not run") : text_of(v, "reason")) + "; limit " +
               num(v["limit_deg"], "%.3f") + " deg)";
    const bool pass = v.value("pass", false);
    const std::string e = num(json(std::fabs(v["misalignment_deg"].get<double>())), "%.4f");
    if (text_of(v, "rule") == "guard_band" && v["expanded_uncertainty_deg"].is_number())
        return strformat("%s (%s |E| %s + U %s %s limit %s deg, guard band)%s", pass ? "PASS" : "FAIL",
                         v.value("estimator", "").c_str(), e.c_str(), num(v["expanded_uncertainty_deg"], "%.4f").c_str(),
                         pass ? "<=" : ">", num(v["limit_deg"], "%.3f").c_str(),
                         text_of(v, "reason").empty() ? "" : (": " + text_of(v, "reason")).c_str());
    return strformat("%s (%s |E| %s %s limit %s deg)", pass ? "PASS" : "FAIL", v.value("estimator", "").c_str(), e.c_str(),
                     pass ? "<=" : ">", num(v["limit_deg"], "%.3f").c_str());
}

// "replication: to lab-db:5432 db tiltbench, connected; 0 row(s) waiting, 1204 sent", and the last error on a line of its own.
std::string replication_line(const json& r) {
    if (!r.is_object()) return "replication: none (the records stay on this station)";
    const auto backlog = r.value("backlog_rows", 0LL);
    std::string line = "replication: to " + r.value("server", "") +
                       (r.value("connected", false) ? ", connected; " : ", NOT connected; ") + std::to_string(backlog) + " row(s) waiting";
    if (backlog > 0 && r["oldest_age_s"].is_number()) line += " (oldest " + num(r["oldest_age_s"], "%.0f") + " s)";
    line += ", " + std::to_string(r.value("sent_rows", 0LL)) + " sent";
    if (!r.value("last_error", "").empty()) line += "\n    last error: " + r.value("last_error", "");
    return line;
}

// "publish mes: webhook to https://mes/hook, connected; 0 event(s) waiting, 1204 delivered, 0 dead letter(s)", the last error below.
std::string publisher_line(const json& p) {
    const auto backlog = p.value("backlog", 0LL);
    std::string line = "publish " + p.value("name", "") + ": " + p.value("kind", "") + " to " + p.value("target", "") +
                       (p.value("connected", false) ? ", connected; " : ", NOT connected; ") + std::to_string(backlog) + " event(s) waiting";
    if (backlog > 0 && p["oldest_age_s"].is_number()) line += " (oldest " + num(p["oldest_age_s"], "%.0f") + " s)";
    line += ", " + std::to_string(p.value("delivered", 0LL)) + " delivered";
    if (const auto dead = p.value("dead_letters", 0LL); dead > 0)
        line += ", " + std::to_string(dead) + " dead letter(s) (tiltbench publish dead-letters " + p.value("name", "") + ")";
    if (p["last_success_utc"].is_string()) line += "; last delivered " + p.value("last_success_utc", "");
    if (!p.value("last_error", "").empty()) line += "\n    last error: " + p.value("last_error", "");
    return line;
}

// The fixture's current zero offset, its age and whether sweeps apply it.
std::string fixture_offset_line(const json& f) {
    const auto& cur = f.value("current", json(nullptr));
    std::string use = f.value("apply", false) ? "applied to single-orientation sweeps" : "not applied (fixture_offset.apply is off)";
    if (f.value("unmeasured", false))
        use += "; every single sweep's budget carries an unmeasured fixture offset of up to +/-" + num(f["bound_deg"], "%.3f") +
               " deg (fixture_offset.bound_deg)";
    if (!cur.is_object()) return "fixture offset: never measured by a consistent reversal pair; " + use;
    return "fixture offset " + num(cur["offset_deg"], "%+.4f") + " +/- " + num(cur["uncertainty_deg"], "%.4f") + " deg, measured " +
           text_of(cur, "measured_utc") + " (" + num(cur["age_days"], "%.1f") + " days ago" +
           (cur.value("stale", false) ? ", older than the " + num(f["max_age_days"], "%.0f") + " days allowed: not applied" : "") +
           ") by runs " + (cur["partner_run_id"].is_number() ? std::to_string(cur["partner_run_id"].get<long long>()) : "?") + "+" +
           (cur["run_id"].is_number() ? std::to_string(cur["run_id"].get<long long>()) : "?") + "; " + use;
}

std::string query(std::initializer_list<std::pair<const char*, std::string>> params) {
    std::string q;
    for (const auto& [k, v] : params)
        if (!v.empty()) q += (q.empty() ? "?" : "&") + std::string(k) + "=" + path_segment(v);
    return q;
}
std::string count(long long v) { return v > 0 ? std::to_string(v) : ""; }

// The GUM budget of a judged result, as a certificate prints it.
void print_budget(const json& b, std::ostream& out) {
    out << "               uncertainty budget (GUM):\n";
    const char* row = "                 %-30s %4s %9s %6s %9s %6s  %s\n";
    out << strformat(row, "term", "type", "u deg", "c", "|c u| deg", "dof", "basis");
    for (const auto& t : b.value("terms", json::array()))
        out << strformat(row, text_of(t, "name").c_str(), text_of(t, "type").c_str(), num(t["u_deg"], "%.4f").c_str(),
                         num(t["sensitivity"], "%g").c_str(), num(t["contribution_deg"], "%.4f").c_str(),
                         t["dof"].is_number() ? num(t["dof"], "%.0f").c_str() : "inf", text_of(t, "basis").c_str());
    out << strformat("                 combined u_c %s deg, effective dof %s, k %s: expanded U %s deg (about 95 %%)\n",
                     num(b["combined_u_deg"], "%.4f").c_str(),
                     b["effective_dof"].is_number() ? num(b["effective_dof"], "%.0f").c_str() : "inf",
                     num(b["coverage_factor"], "%.3f").c_str(), num(b["expanded_u_deg"], "%.4f").c_str());
}

// A run's state, with why while the engine holds it: "paused (...)", "aborting (storage full: ...)".
std::string run_state_text(const json& run) {
    std::string s = run.value("state", "?");
    const std::string state = s;
    if ((state == "paused" || state == "aborting") && run.contains("progress") && !text_of(run["progress"], "reason").empty())
        s += " (" + text_of(run["progress"], "reason") + ")";
    return s;
}

}  // namespace cli_text

using namespace cli_text;

void remote::print_run(const json& run, std::ostream& out) {
    out << "run " << run["id"] << ": " << run_state_text(run) << ", lot " << text_of(run, "lot") << ", part "
        << text_of(run, "part_number") << ", profile " << text_of(run, "profile") << ", operator "
        << (text_of(run, "operator").empty() ? "-" : text_of(run, "operator")) << ", station " << text_of(run, "station") << "\n";
    out << "  started " << text_of(run, "started_utc") << ", tiltbench " << text_of(run, "software_version") << " (git "
        << text_of(run, "git_commit") << "), config " << text_of(run, "config_hash") << "\n";
    for (const char* role : {"inclinometer", "fixture_instrument"}) {
        const auto& i = run.value(role, json::object());
        if (text_of(i, "model").empty() && text_of(i, "serial").empty()) continue;
        out << "  " << (std::string(role) == "inclinometer" ? "inclinometer" : "fixture") << " " << text_of(i, "model")
            << (text_of(i, "serial").empty() ? "" : ", serial " + text_of(i, "serial"))
            << (text_of(i, "calibration_due").empty() ? "" : ", calibration due " + text_of(i, "calibration_due")) << "\n";
    }
    if (!text_of(run, "calibration_override").empty())
        out << "  calibration overdue, overridden: " << text_of(run, "calibration_override") << "\n";
    if (run.contains("judged") && !run.value("judged", true)) out << "  no verdict: started with --no-verdict\n";
    char buf[320];
    const char* row = "%-14s %-25s %9s %8s %9s %9s %8s  %s\n";
    std::snprintf(buf, sizeof buf, row, "device", "estimator", "E deg", "u(E) deg", "A V", "B V/g", "CRB deg", "");
    out << buf;
    for (const auto& s : run["sweeps"]) {
        const std::string judge = s["verdict"].is_object() ? s["verdict"].value("estimator", "") : "";
        for (const auto& e : judging_first(s)) {
            const auto& r = e.value("result", json::object());
            std::string name = e.value("estimator", "") + (e.value("estimator", "") == judge ? " (judged)" : "");
            std::string tail = e.value("ok", false) ? "" : "could not run: " + text_of(r, "error");
            if (e["informative"].is_boolean() && !e["informative"].get<bool>()) tail = "uninformative (u(E) no better than a guess over its zone)";
            for (const auto& f : e.value("flags", json::array()))
                if (f.is_string() && f.get<std::string>() != "uninformative") tail += (tail.empty() ? "" : "; ") + terminal_safe(f.get<std::string>());
            if (e["fixture_offset_applied_deg"].is_number())
                tail += (tail.empty() ? "" : "; ") + std::string("fixture offset ") + num(e["fixture_offset_applied_deg"], "%+.4f") +
                        " deg applied";
            std::snprintf(buf, sizeof buf, row, s.value("device", "").c_str(), name.c_str(),
                          num(e["misalignment_deg"], "%+.4f").c_str(), num(e["uncertainty_deg"], "%.4f").c_str(),
                          num(e.value("offset_v", json(nullptr)), "%.5f").c_str(),
                          num(e.value("sensitivity_v_per_g", json(nullptr)), "%.5f").c_str(),
                          num(r.is_object() ? r.value("crb_deg", json(nullptr)) : json(nullptr), "%.4f").c_str(), tail.c_str());
            out << buf;
            if (r.is_object() && r.contains("notes") && r["notes"].is_array())
                for (const auto& n : r["notes"])
                    if (n.is_string()) out << "               note: " << terminal_safe(n.get<std::string>()) << "\n";
            if (r.is_object() && r.contains("budget") && r["budget"].is_object()) print_budget(r["budget"], out);
        }
        out << s.value("device", "") << ": " << s.value("points", 0) << " points, " << s.value("status", "") << ", verdict "
            << verdict_text(s["verdict"]);
        if (!s.value("reason", "").empty()) out << " — " << s.value("reason", "");
        out << "\n";
    }
    // Each device's determination: the verdict of its plan (this sweep alone is its evidence).
    for (const auto& d : run.value("determinations", json::array())) {
        out << determination_line(d) << "\n";
    }
}

}  // namespace tiltbench::daemon
