// What a REST handler sees and returns, apart from any HTTP server library:
// the server adapter in api.cpp fills an HttpRequest and writes the
// HttpResponse (or streams it). The route table pairs these with paths.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace tiltbench::daemon::http {

struct Request {
    std::vector<std::string> captures;  // the path pattern's groups, in order
    std::string body;
    std::function<std::optional<std::string>(const std::string&)> header, param;
};

struct Response {
    int status = 200;
    std::string content_type = "application/json";
    std::string body;
    std::vector<std::pair<std::string, std::string>> headers;
    // A stream (server-sent events): called again and again, each call
    // writing what it has through `write`; false ends the stream.
    std::function<bool(const std::function<bool(const std::string&)>& write)> stream;
};

// open: never asks for the token (health, OpenAPI); read: unless the config
// opens reads; write: always.
enum class Access { open, read, write };

Response json_reply(int status, const nlohmann::json& body);
// {"error": code, "detail": text}
Response error(int status, const std::string& code, const std::string& detail);

}  // namespace tiltbench::daemon::http
