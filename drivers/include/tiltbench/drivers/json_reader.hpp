// Reading a JSON object field by field, collecting every error with its JSON
// path ("drivers.inclinometer.baud: must be one of ..."), and rejecting keys
// nobody asked for. Used by every driver for its config block and by config/.
#pragma once

#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

namespace tiltbench::json {

class ObjectReader {
public:
    ObjectReader(const nlohmann::json& j, std::string path, std::vector<std::string>& errors)
        : j_(j), path_(std::move(path)), errors_(errors) {
        if (!j_.is_object()) error(path_, "must be an object");
    }
    ~ObjectReader() = default;
    ObjectReader(const ObjectReader&) = delete;
    ObjectReader& operator=(const ObjectReader&) = delete;

    bool valid() const { return j_.is_object(); }
    std::string path(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }

    // A number; a missing required key or one of the wrong type is an error.
    double number(const std::string& key, bool required, double fallback = 0.0) {
        seen_.insert(key);
        if (!valid()) return fallback;
        auto it = j_.find(key);
        if (it == j_.end()) {
            if (required) error(path(key), "is required");
            return fallback;
        }
        if (!it->is_number()) {
            error(path(key), "must be a number, not " + std::string(it->type_name()));
            return fallback;
        }
        return it->get<double>();
    }
    // A number within [lo, hi].
    double number_in(const std::string& key, bool required, double fallback, double lo, double hi) {
        const double v = number(key, required, fallback);
        if (valid() && j_.contains(key) && j_[key].is_number() && !(v >= lo && v <= hi))
            error(path(key), "must be between " + fmt(lo) + " and " + fmt(hi) + ", not " + fmt(v));
        return v;
    }
    // A whole number within [lo, hi].
    long long integer_in(const std::string& key, bool required, long long fallback, long long lo, long long hi) {
        seen_.insert(key);
        if (!valid()) return fallback;
        auto it = j_.find(key);
        if (it == j_.end()) {
            if (required) error(path(key), "is required");
            return fallback;
        }
        if (!it->is_number_integer()) {
            error(path(key), "must be a whole number, not " + std::string(it->type_name()));
            return fallback;
        }
        const long long v = it->get<long long>();
        if (v < lo || v > hi) {
            error(path(key), "must be between " + std::to_string(lo) + " and " + std::to_string(hi) + ", not " +
                                 std::to_string(v));
            return fallback;
        }
        return v;
    }
    bool boolean(const std::string& key, bool fallback) {
        seen_.insert(key);
        if (!valid()) return fallback;
        auto it = j_.find(key);
        if (it == j_.end()) return fallback;
        if (!it->is_boolean()) {
            error(path(key), "must be true or false, not " + std::string(it->type_name()));
            return fallback;
        }
        return it->get<bool>();
    }
    // A string that must be one of `choices`.
    std::string choice(const std::string& key, bool required, std::string fallback,
                       const std::vector<std::string>& choices) {
        const bool present = valid() && j_.contains(key);
        std::string v = string(key, required, fallback);
        if (present && j_[key].is_string() && std::find(choices.begin(), choices.end(), v) == choices.end()) {
            std::string list;
            for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
            error(path(key), "must be one of " + list + ", not '" + v + "'");
            return fallback;
        }
        return v;
    }
    const nlohmann::json* object(const std::string& key, bool required) {
        seen_.insert(key);
        if (!valid()) return nullptr;
        auto it = j_.find(key);
        if (it == j_.end()) {
            if (required) error(path(key), "is required");
            return nullptr;
        }
        if (!it->is_object()) {
            error(path(key), "must be an object, not " + std::string(it->type_name()));
            return nullptr;
        }
        return &*it;
    }
    // Mark a key as known without reading it (read elsewhere).
    void known(const std::string& key) { seen_.insert(key); }
    std::string string(const std::string& key, bool required, std::string fallback = {}) {
        seen_.insert(key);
        if (!valid()) return fallback;
        auto it = j_.find(key);
        if (it == j_.end()) {
            if (required) error(path(key), "is required");
            return fallback;
        }
        if (!it->is_string()) {
            error(path(key), "must be a string, not " + std::string(it->type_name()));
            return fallback;
        }
        return it->get<std::string>();
    }
    const nlohmann::json* array(const std::string& key, bool required) {
        seen_.insert(key);
        if (!valid()) return nullptr;
        auto it = j_.find(key);
        if (it == j_.end()) {
            if (required) error(path(key), "is required");
            return nullptr;
        }
        if (!it->is_array()) {
            error(path(key), "must be an array, not " + std::string(it->type_name()));
            return nullptr;
        }
        return &*it;
    }
    // Call last: every key not read is unknown.
    void reject_unknown() {
        if (!valid()) return;
        for (auto it = j_.begin(); it != j_.end(); ++it)
            if (!seen_.count(it.key())) error(path(it.key()), "unknown key");
    }
    void error(const std::string& where, const std::string& what) {
        errors_.push_back((where.empty() ? std::string("(top level)") : where) + ": " + what);
    }

private:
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

}  // namespace tiltbench::json
