// The HTTP helpers every handler of both services uses (http.hpp): JSON
// answers and errors, the route pattern match, the Bearer check.
#include "http.hpp"

#include <algorithm>
#include <cctype>
#include <nlohmann/json.hpp>

#include "server.hpp"                     // percent_decode
#include "tiltbench/daemon/analysis.hpp"  // json_text

namespace tiltbench::daemon::http {

Response json_reply(int status, const nlohmann::json& body) {
    Response r;
    r.status = status;
    r.body = json_text(body);
    return r;
}
Response error(int status, const std::string& code, const std::string& detail) {
    return json_reply(status, {{"error", code}, {"detail", detail}});
}
const char* to_string(Privilege p) {
    switch (p) {
        case Privilege::open: return "open";
        case Privilege::read: return "read";
        case Privilege::operate: return "operate";
        case Privilege::engineer: return "engineer";
        case Privilege::admin: return "admin";
        case Privilege::own: return "own";
    }
    return "admin";
}

// The 415 for a body that is not JSON by its Content-Type (none given: not
// JSON either; a client says what it sends).
std::optional<Response> not_json(const http::Request& rq) {
    if (rq.body.empty()) return std::nullopt;
    const auto type = rq.header("Content-Type");
    if (!type)
        return error(415, "unsupported_media_type",
                     rq.method + " " + rq.path + " takes a JSON body: say so with Content-Type: application/json");
    std::string t = type->substr(0, type->find(';'));
    while (!t.empty() && t.back() == ' ') t.pop_back();
    std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (t == "application/json") return std::nullopt;
    return error(415, "unsupported_media_type",
                 rq.method + " " + rq.path + " takes a JSON body (Content-Type: application/json), not " + t);
}

std::optional<std::string> bearer_token(std::string_view h) {
    constexpr std::string_view kScheme = "bearer";
    if (h.size() <= kScheme.size() || h[kScheme.size()] != ' ') return std::nullopt;
    for (std::size_t i = 0; i < kScheme.size(); ++i)
        if (std::tolower(static_cast<unsigned char>(h[i])) != kScheme[i]) return std::nullopt;
    h.remove_prefix(kScheme.size());
    while (!h.empty() && h.front() == ' ') h.remove_prefix(1);
    while (!h.empty() && h.back() == ' ') h.remove_suffix(1);
    if (h.empty()) return std::nullopt;
    return std::string(h);
}

bool bearer_matches(std::string_view h, const std::string& token) {
    constexpr std::string_view kScheme = "bearer";
    if (h.size() <= kScheme.size() || h[kScheme.size()] != ' ') return false;
    for (std::size_t i = 0; i < kScheme.size(); ++i)
        if (std::tolower(static_cast<unsigned char>(h[i])) != kScheme[i]) return false;
    h.remove_prefix(kScheme.size());
    while (!h.empty() && h.front() == ' ') h.remove_prefix(1);
    if (h.size() != token.size()) return false;
    unsigned char d = 0;
    for (std::size_t i = 0; i < h.size(); ++i) d |= static_cast<unsigned char>(h[i] ^ token[i]);
    return d == 0;
}

// A route's path ("/api/v1/sweeps/{id}/pause") against a request's as sent:
// equal segment by segment, each {name} taking one non-empty segment as a
// capture, percent-decoded only then (so an escaped "/" stays in it).
bool path_matches(std::string_view pattern, std::string_view path, std::vector<std::string>& captures) {
    captures.clear();
    while (!pattern.empty() || !path.empty()) {
        if (pattern.empty() || path.empty() || pattern[0] != '/' || path[0] != '/') return false;
        pattern.remove_prefix(1);
        path.remove_prefix(1);
        const auto pe = std::min(pattern.find('/'), pattern.size()), qe = std::min(path.find('/'), path.size());
        const auto p = pattern.substr(0, pe), q = path.substr(0, qe);
        if (!p.empty() && p.front() == '{') {
            auto decoded = q.empty() ? std::nullopt : percent_decode(q, false);
            if (!decoded) return false;
            captures.push_back(std::move(*decoded));
        } else if (p != q) {
            return false;
        }
        pattern.remove_prefix(pe);
        path.remove_prefix(qe);
    }
    return true;
}

}  // namespace tiltbench::daemon::http
