// tiltbench user list|whoami|add|passwd|disable|enable|token, determination
// sign, lot sign, db verify --url: the station's people, their signatures and
// the records' trail through the REST API (daemon/api/people.hpp, signing.hpp).
#include <termios.h>
#include <unistd.h>

#include <iostream>

#include "client.hpp"
#include "tiltbench/daemon/analysis.hpp"  // json_text

namespace tiltbench::daemon::remote {

namespace {

std::string text_of(const json& j, const char* key) { return j.contains(key) && j[key].is_string() ? j[key].get<std::string>() : ""; }

// A line of stdin, not echoed when it is a terminal.
std::optional<std::string> read_secret(const std::string& ask, bool terminal, std::ostream& err) {
    termios old {};
    const bool hide = terminal && tcgetattr(STDIN_FILENO, &old) == 0;
    if (terminal) err << ask << std::flush;
    if (hide) {
        termios quiet = old;
        quiet.c_lflag &= ~static_cast<tcflag_t>(ECHO);
        tcsetattr(STDIN_FILENO, TCSAFLUSH, &quiet);
    }
    std::string line;
    const bool got = static_cast<bool>(std::getline(std::cin, line));
    if (hide) {
        tcsetattr(STDIN_FILENO, TCSAFLUSH, &old);
        err << "\n";
    }
    if (!got) return std::nullopt;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    return line;
}

// The password (and PIN) of user add / passwd: stdin's lines with
// --password-stdin, else asked twice on the terminal. `error` says why not.
bool secrets(const RemoteArgs& a, json& body, std::ostream& err) {
    const bool terminal = !a.password_stdin && isatty(STDIN_FILENO);
    if (!a.password_stdin && !terminal) {
        err << "tiltbench " << a.command << ": stdin is not a terminal: give --password-stdin and the password on stdin\n";
        return false;
    }
    const auto ask = [&](const std::string& what, const char* key) {
        const auto first = read_secret(what + " for " + a.user_name + ": ", terminal, err);
        if (!first) {
            err << "tiltbench " << a.command << ": no " << what << " on stdin\n";
            return false;
        }
        if (terminal) {
            const auto again = read_secret("the same again: ", terminal, err);
            if (!again || *again != *first) {
                err << "tiltbench " << a.command << ": the two differ; nothing changed\n";
                return false;
            }
        }
        body[key] = *first;
        return true;
    };
    const bool password = a.command == "user add" || !a.with_pin;  // passwd --pin: the PIN only
    if (password && !ask("password", "password")) return false;
    if (a.with_pin && !ask("PIN", "pin")) return false;
    return true;
}

void print_user(const json& u, std::ostream& out) {
    out << text_of(u, "name") << (text_of(u, "full_name") != text_of(u, "name") ? " (" + text_of(u, "full_name") + ")" : "") << "  "
        << text_of(u, "role") << (u.value("pin", false) ? "  PIN" : "")
        << (u.value("disabled", false) ? "  DISABLED" : "");
    if (u["locked_until_utc"].is_string()) out << "  locked until " << text_of(u, "locked_until_utc");
    out << "  last sign-in " << (u["last_login_utc"].is_string() ? text_of(u, "last_login_utc") : "never") << "\n";
}

}  // namespace

void print_signatures(const json& signatures, std::ostream& out) {
    if (!signatures.is_array() || signatures.empty()) {
        out << "  not signed\n";
        return;
    }
    for (const auto& g : signatures) {
        out << "  signed " << text_of(g, "meaning") << " by " << text_of(g, "printed_name") << " (" << text_of(g, "user") << ", "
            << text_of(g, "role") << ") " << text_of(g, "signed_utc");
        if (!text_of(g, "comment").empty()) out << ": " << text_of(g, "comment");
        out << (g.value("valid", false) ? "" : "  [VOID: the record changed since]") << "\n";
    }
}

int people_command(Client& c, const RemoteArgs& a, std::ostream& out, std::ostream& err) {
    const auto emit = [&](const Answer& ans, auto&& human) {
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) out << json_text(ans.body, 2) << "\n";
        else human(ans.body);
        return kRemoteOk;
    };
    const std::string path = "/api/v1/users/" + a.user_name;
    if (a.command == "user list")
        return emit(c.call("GET", "/api/v1/users"), [&](const json& j) {
            for (const auto& u : j["users"]) print_user(u, out);
            if (j["users"].empty()) out << "(no users: the token file is the admin's; tiltbench user add NAME --role R)\n";
        });
    if (a.command == "user whoami")
        return emit(c.call("GET", "/api/v1/sessions/current"), [&](const json& j) {
            if (!j["name"].is_string()) out << "no one (no token given; reads are open)\n";
            else out << text_of(j, "name") << ", " << text_of(j, "role") << " (acting as " << text_of(j, "acting_role") << "), by "
                     << text_of(j, "via") << "\n";
        });
    if (a.command == "user add" || a.command == "user passwd") {
        json body = json::object();
        if (a.command == "user add") body = {{"name", a.user_name}, {"role", a.role}};
        if (a.command == "user add" && !a.full_name.empty()) body["full_name"] = a.full_name;
        if (!secrets(a, body, err)) return kRemoteUsage;
        return emit(c.call("POST", a.command == "user add" ? "/api/v1/users" : path + "/password", json_text(body)),
                    [&](const json& u) { print_user(u, out); });
    }
    if (a.command == "user disable" || a.command == "user enable")
        return emit(c.call("POST", path + (a.command == "user disable" ? "/disable" : "/enable"), "{}"),
                    [&](const json& u) { print_user(u, out); });
    if (a.command == "determination sign" || a.command == "lot sign") {
        json body = {{"meaning", a.meaning}};
        if (!a.note.empty()) body["comment"] = a.note;
        const bool terminal = !a.password_stdin && isatty(STDIN_FILENO);
        if (!a.password_stdin && !terminal) {
            err << "tiltbench " << a.command << ": stdin is not a terminal: give --password-stdin and your password on stdin\n";
            return kRemoteUsage;
        }
        const auto pw = read_secret("your password, to sign: ", terminal, err);
        if (!pw) {
            err << "tiltbench " << a.command << ": no password on stdin\n";
            return kRemoteUsage;
        }
        body["password"] = *pw;
        const auto path = a.command == "lot sign" ? "/api/v1/lots/" + a.lot + "/signatures" : "/api/v1/determinations/" + std::to_string(a.id) + "/signatures";
        return emit(c.call("POST", path, json_text(body)), [&](const json& j) {
            out << (a.command == "lot sign" ? "lot " + a.lot : "determination " + std::to_string(a.id)) << " (SHA-256 "
                << text_of(j["record"], "sha256") << "):\n";
            print_signatures(j["signatures"], out);
        });
    }
    if (a.command == "db verify") {
        const auto ans = c.call("GET", "/api/v1/verify");
        if (ans.exit != kRemoteOk) return ans.exit;
        if (a.json) out << json_text(ans.body, 2) << "\n";
        bool intact = true;
        for (const auto& s : ans.body["stations"]) {
            if (s.value("intact", false)) {
                if (!a.json)
                    out << "station " << text_of(s, "station") << ": intact, " << s.value("links", 0LL) << " links, "
                        << s.value("rows", 0LL) << " rows as chained\n";
                continue;
            }
            intact = false;
            const auto& b = s["break"];
            err << "station " << text_of(s, "station") << ": the chain is broken at table " << text_of(b, "table") << ", row "
                << text_of(b, "row") << ": " << text_of(b, "problem") << "\n";
        }
        return intact ? kRemoteOk : kRemoteRefused;
    }
    if (a.command == "user token") {
        json body = json::object();
        if (!a.label.empty()) body["label"] = a.label;
        return emit(c.call("POST", path + "/tokens", json_text(body)), [&](const json& j) {
            out << text_of(j, "token") << "\n";
            err << "a new API token of " << a.user_name << " (shown once: keep it in a file only they can read, "
                << "and give it with --token-file)\n";
        });
    }
    err << "tiltbench: unknown command '" << a.command << "'\n";
    return kRemoteUsage;
}

}  // namespace tiltbench::daemon::remote
