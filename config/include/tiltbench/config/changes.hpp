// The station config's changes made through the REST API (issue 31): an
// engineer's part limits and profiles, an admin's instruments and laboratory.
// They are kept in their own file beside the database (the service's state,
// config-changes.json), never written into /etc/tiltbench/tiltbench.json, and
// merged over the config file at every load, by key:
//
//   {"parts":       {"MA-100": {limit without part_number}},   replaces that part's limit, or adds it
//    "profiles":    {"quick":  {profile without name}},        replaces that profile, or adds it
//    "instruments": {"inclinometer": {...}, "fixture": {...}}, replaces that instrument's block
//    "laboratory":  {...},                                     replaces the laboratory block
//    "station":     {"default_profile": ..., "duts": [...], ...}}  an admin's: replaces those top-level keys
//
// A station whose config is the embedded default has no file to merge over
// and takes no changes.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace tiltbench::config {

enum class ChangeKind { part, profile, instrument, laboratory, station };

// The top-level keys a station change may not touch: who the station is,
// where its records are, and how it is reached (changed from the network,
// they could lock everyone out); those stay the config file's.
inline constexpr const char* kFileOnlyKeys[] = {"station", "database", "presets_dir", "api", "replication", "publish"};

// `changes` with one more: `value` for the part, profile or instrument `key`
// (unused for the laboratory). A value that is no object, or an instrument
// that is neither inclinometer nor fixture, is an error in `error`.
nlohmann::json with_change(nlohmann::json changes, ChangeKind kind, const std::string& key, nlohmann::json value, std::string& error);

// The config with the changes merged in; a changes document of the wrong
// shape is an error (each in `errors`, naming `source`).
nlohmann::json merged_with_changes(nlohmann::json config, const nlohmann::json& changes, const std::string& source,
                                   std::vector<std::string>& errors);

// Where a station keeps its API changes: beside its database.
std::string changes_path(const std::string& database_path);

}  // namespace tiltbench::config
