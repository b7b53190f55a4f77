// The text the `tiltbench` remote commands print of the REST API's JSON
// (print.cpp); every text from the service is made terminal-safe.
#pragma once

#include <initializer_list>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <utility>

namespace tiltbench::daemon::cli_text {

std::string path_segment(const std::string& s);                // percent-encoded, one path segment
std::string num(const nlohmann::json& v, const char* fmt);      // "-" when not a number
std::string terminal_safe(std::string_view v);                  // controls shown as \uXXXX
std::string text_of(const nlohmann::json& j, const char* key);  // a string field, terminal-safe
std::string state_word(const nlohmann::json& d);                // PASS, FAIL, NO_VERDICT, PENDING, REVIEW
std::string determination_line(const nlohmann::json& d);
std::string determination_text(const nlohmann::json& ref);      // "12 PASS", "-" for none
std::string verdict_text(const nlohmann::json& v);
std::string replication_line(const nlohmann::json& r);
std::string publisher_line(const nlohmann::json& p);  // a publisher of GET /api/v1/publish
std::string fixture_offset_line(const nlohmann::json& f);
// "?a=1&b=x": the parameters given (empty ones left out), each percent-encoded.
std::string query(std::initializer_list<std::pair<const char*, std::string>> params);
std::string count(long long v);                                 // "" for 0 or less
std::string run_state_text(const nlohmann::json& run);          // with why while the engine holds it

}  // namespace tiltbench::daemon::cli_text
