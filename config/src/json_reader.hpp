// Internal: reading a JSON object field by field, collecting every error
// with its JSON path ("layers[2].length_um: must be > 0"), and rejecting
// keys nobody asked for.
#pragma once

#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

namespace tiltbench::config::detail {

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
    const nlohmann::json& j_;
    std::string path_;
    std::vector<std::string>& errors_;
    std::set<std::string> seen_;
};

}  // namespace tiltbench::config::detail
