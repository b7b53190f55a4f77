// What a REST handler sees and returns, apart from any HTTP server library:
// the server (server.hpp) fills a Request from the wire and writes the
// Response (or keeps it open as a stream). The route table pairs these with paths.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace tiltbench::daemon::http {

struct Request {
    std::string method;                 // "GET", "POST", ...
    std::string path;                   // as sent (percent escapes kept), without the query; captures are decoded
    std::vector<std::string> captures;  // the route's {name} segments, in order
    std::string body;
    std::string client;                 // the peer, "address:port" ("[v6]:port")
    std::function<std::optional<std::string>(const std::string&)> header, param;
};

// Where a stream's text goes. push() may be called from any thread, never
// blocks, and returns false once the client is gone or has fallen so far
// behind that it was dropped (a stalled client costs the others nothing).
class Sink {
public:
    virtual ~Sink() = default;
    virtual bool push(std::string text) = 0;
    virtual bool alive() const = 0;  // false once the client is gone or dropped
};

struct Response {
    int status = 200;
    std::string content_type = "application/json";
    std::string body;
    // The body when the answer cache shares it (a kept answer): sent as it
    // is, not copied; `body` is then empty.
    std::shared_ptr<const std::string> shared_body;
    std::vector<std::pair<std::string, std::string>> headers;
    // A stream (server-sent events): after the head is written the server
    // calls `open` once with the client's sink and keeps the connection; it
    // writes `heartbeat` whenever a second passes with nothing pushed.
    std::function<void(std::shared_ptr<Sink>)> open;
    std::string heartbeat;
    // Called once the answer is written (or could not be), on the server's
    // loop; its connection then closes. A config change reloads the service
    // only after its client has the answer.
    std::function<void()> written;
};

// What a route needs of the one asking. Each role has the privileges of the
// roles before it (db::Role: operator, engineer, admin); the token file is
// the admin's.
//   open      nothing: health, OpenAPI, the web page, signing in
//   read      any user (none when the config opens reads)
//   operate   an operator: start, pause, resume, abort, answer prompts
//   engineer  an engineer: review and sign determinations
//   admin     an admin: users, the station
//   own       the user the path names (/users/{name}/...), or an admin
enum class Privilege { open, read, operate, engineer, admin, own };
const char* to_string(Privilege p);

Response json_reply(int status, const nlohmann::json& body);
// {"error": code, "detail": text}
Response error(int status, const std::string& code, const std::string& detail);
// The 415 for a body that is not JSON by its Content-Type (none given: not JSON either); none when it is.
std::optional<Response> not_json(const Request& rq);
// A route's path ("/api/v1/sweeps/{id}/pause") against a request's: equal
// segment by segment, each {name} taking one non-empty segment as a capture.
bool path_matches(std::string_view pattern, std::string_view path, std::vector<std::string>& captures);

// Whether an Authorization header carries `token` as its Bearer credential:
// the scheme matched without regard to case (RFC 9110 11.1), the token in
// constant time.
bool bearer_matches(std::string_view authorization, const std::string& token);
// The credential of a Bearer Authorization header, or nothing (another scheme, none).
std::optional<std::string> bearer_token(std::string_view authorization);

// What the server asks of the application once a request's head is in.
struct Admission {
    // Refused at the head (404, 405, 401): sent at once, the body never read.
    std::optional<Response> answer;
    // Else called with the body read (up to the limit).
    std::function<Response(const Request&)> run;
    // Runs on the worker pool (it may wait on the database or the engine),
    // not on an event loop.
    bool may_block = true;
};

}  // namespace tiltbench::daemon::http
