// The station config changed through the REST API (issue 31; config/changes.hpp):
// GET /api/v1/config, and PUT of a part's limit or a profile (engineer), an
// instrument or the laboratory (admin). A change is checked with the whole
// config, written beside the database (atomically: a crash leaves the old
// file or the new, never half), and applied by the service's reload once its
// client has the answer; between runs only.
#pragma once

#include <string>

#include "http.hpp"
#include "tiltbench/config/changes.hpp"
#include "tiltbench/daemon/api.hpp"

namespace tiltbench::config {
struct Station;
}

namespace tiltbench::daemon::config_changes {

// GET /config: the running config (effective), the changes file and its changes.
http::Response show(const Api::ConfigChanges* where, const config::Station& running);

// PUT: `key` the path's part, profile or instrument ('' for the laboratory);
// `busy` why the station is not idle ('' idle).
http::Response put(const Api::ConfigChanges* where, config::ChangeKind kind, const std::string& key, const http::Request& rq,
                   const std::string& busy);

}  // namespace tiltbench::daemon::config_changes
