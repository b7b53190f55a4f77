// Reading a JSON object field by field, collecting every error with its JSON
// path ("drivers.inclinometer.baud: must be one of ..."), and rejecting keys
// nobody asked for. Used by every driver for its config block and by config/.
#pragma once

#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <string_view>
#include <vector>

namespace tiltbench::json {

// A key that starts with "//" is a comment for people, in any object of a
// config or preset ("//": "what this block is", "// port": "why 502"): never
// read, never unknown, and dropped from what is stored (strip_comments).
inline bool is_comment_key(std::string_view key) { return key.substr(0, 2) == "//"; }

// `j` without its comment keys, at every depth.
inline void strip_comments(nlohmann::json& j) {
    if (j.is_object()) {
        for (auto it = j.begin(); it != j.end();) {
            if (is_comment_key(it.key())) {
                it = j.erase(it);
            } else {
                strip_comments(*it);
                ++it;
            }
        }
    } else if (j.is_array()) {
        for (auto& e : j) strip_comments(e);
    }
}

class ObjectReader {
public:
    ObjectReader(const nlohmann::json& j, std::string path, std::vector<std::string>& errors)
        : j_(j), path_(std::move(path)), errors_(errors) {
        if (!j_.is_object()) error(path_, "must be an object");
    }
    ObjectReader(const ObjectReader&) = delete;
    ObjectReader& operator=(const ObjectReader&) = delete;

    bool valid() const { return j_.is_object(); }
    const nlohmann::json& json() const { return j_; }
    std::string path(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }

    // A number; a missing required key or one of the wrong type is an error.
    double number(const std::string& key, bool required, double fallback = 0.0) {
        const auto* f = field(key, required, &nlohmann::json::is_number, "a number");
        return f ? f->get<double>() : fallback;
    }
    // A number within [lo, hi].
    double number_in(const std::string& key, bool required, double fallback, double lo, double hi) {
        const auto* f = field(key, required, &nlohmann::json::is_number, "a number");
        if (!f) return fallback;
        const double v = f->get<double>();
        if (v >= lo && v <= hi) return v;
        error(path(key), "must be between " + fmt(lo) + " and " + fmt(hi) + ", not " + fmt(v));
        return fallback;
    }
    // A whole number within [lo, hi].
    long long integer_in(const std::string& key, bool required, long long fallback, long long lo, long long hi) {
        const auto* f = field(key, required, &nlohmann::json::is_number_integer, "a whole number");
        if (!f) return fallback;
        const long long v = f->get<long long>();
        if (v >= lo && v <= hi) return v;
        error(path(key), "must be between " + std::to_string(lo) + " and " + std::to_string(hi) + ", not " +
                             std::to_string(v));
        return fallback;
    }
    bool boolean(const std::string& key, bool fallback) {
        const auto* f = field(key, false, &nlohmann::json::is_boolean, "true or false");
        return f ? f->get<bool>() : fallback;
    }
    std::string string(const std::string& key, bool required, std::string fallback = {}) {
        const auto* f = field(key, required, &nlohmann::json::is_string, "a string");
        return f ? f->get<std::string>() : fallback;
    }
    // A string that must be one of `choices`.
    std::string choice(const std::string& key, bool required, std::string fallback,
                       const std::vector<std::string>& choices) {
        const auto* f = field(key, required, &nlohmann::json::is_string, "a string");
        if (!f) return fallback;
        std::string v = f->get<std::string>();
        if (std::find(choices.begin(), choices.end(), v) != choices.end()) return v;
        std::string list;
        for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
        error(path(key), "must be one of " + list + ", not '" + v + "'");
        return fallback;
    }
    const nlohmann::json* array(const std::string& key, bool required) {
        return field(key, required, &nlohmann::json::is_array, "an array");
    }
    const nlohmann::json* object(const std::string& key, bool required) {
        return field(key, required, &nlohmann::json::is_object, "an object");
    }
    // Mark a key as known without reading it (read elsewhere).
    void known(const std::string& key) { seen_.insert(key); }
    // Call last: every key not read is unknown, but for comments.
    void reject_unknown() {
        if (!valid()) return;
        for (auto it = j_.begin(); it != j_.end(); ++it)
            if (!seen_.count(it.key()) && !is_comment_key(it.key())) error(path(it.key()), "unknown key");
    }
    void error(const std::string& where, const std::string& what) {
        errors_.push_back((where.empty() ? std::string("(top level)") : where) + ": " + what);
    }

private:
    // The value of `key` when present and of the right kind; nullptr (with an
    // error if it was required or of the wrong kind) otherwise.
    const nlohmann::json* field(const std::string& key, bool required, bool (nlohmann::json::*is_kind)() const noexcept,
                                const char* kind) {
        seen_.insert(key);
        if (!valid()) return nullptr;
        auto it = j_.find(key);
        if (it == j_.end()) {
            if (required) error(path(key), "is required");
            return nullptr;
        }
        if (!((*it).*is_kind)()) {
            error(path(key), std::string("must be ") + kind + ", not " + it->type_name());
            return nullptr;
        }
        return &*it;
    }
    static std::string fmt(double v) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%g", v);
        return buf;
    }
    const nlohmann::json& j_;
    std::string path_;
    std::vector<std::string>& errors_;
    std::set<std::string> seen_;
};

// Keys that appear twice in one object of a JSON text ("drivers.fixture: key
// 'type' appears twice"): nlohmann keeps the last silently, a person meant
// one of them. Empty when there are none (or the text is not JSON: the
// parser says so).
inline std::vector<std::string> duplicate_keys(std::string_view text) {
    struct Sax : nlohmann::json_sax<nlohmann::json> {
        struct Level {
            bool object;
            std::set<std::string> keys;
            std::string key;
            std::size_t index = 0;
        };
        std::vector<Level> stack;
        std::vector<std::string> found;
        std::string path() const {
            std::string p;
            for (std::size_t i = 0; i + 1 < stack.size(); ++i) {
                const auto& l = stack[i];
                if (l.object) p += (p.empty() ? "" : ".") + l.key;
                else p += "[" + std::to_string(l.index) + "]";
            }
            return p;
        }
        void value() {  // a value ends: the next array element
            if (!stack.empty() && !stack.back().object) ++stack.back().index;
        }
        bool null() override { return value(), true; }
        bool boolean(bool) override { return value(), true; }
        bool number_integer(number_integer_t) override { return value(), true; }
        bool number_unsigned(number_unsigned_t) override { return value(), true; }
        bool number_float(number_float_t, const string_t&) override { return value(), true; }
        bool string(string_t&) override { return value(), true; }
        bool binary(binary_t&) override { return value(), true; }
        bool start_object(std::size_t) override { return stack.push_back({true, {}, {}}), true; }
        bool end_object() override { return stack.pop_back(), value(), true; }
        bool start_array(std::size_t) override { return stack.push_back({false, {}, {}}), true; }
        bool end_array() override { return stack.pop_back(), value(), true; }
        bool key(string_t& k) override {
            auto& l = stack.back();
            l.key = k;
            if (!l.keys.insert(k).second) {
                const std::string at = path();
                found.push_back((at.empty() ? std::string("(top level)") : at) + ": key '" + k + "' appears twice");
            }
            return true;
        }
        bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception&) override { return false; }
    } sax;
    // path() names the levels above the innermost; a key's own object is the innermost.
    nlohmann::json::sax_parse(text, &sax);
    return sax.found;
}

}  // namespace tiltbench::json
