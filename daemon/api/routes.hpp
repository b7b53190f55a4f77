// Every REST route of both services, once: method, path, privilege, where it
// runs, who answers it, and its OpenAPI text. The station's service (api.cpp)
// and the lab's (central_api.cpp) dispatch, check access, answer 405 and
// write /openapi.json from this one table; the station's /metrics counts by
// its rows.
#pragma once

#include <cstddef>
#include <span>

#include "http.hpp"
#include "reads.hpp"

namespace tiltbench::daemon::routes {

// Blocking (it may wait on the database or the engine): on the server's
// worker pool; else it answers on its connection's event loop at once.
enum class Run { loop, pool };

// Who answers a route.
enum class Serves {
    both,     // `read`, from the records, alike on the station's service and the lab's
    each,     // each service its own way (`own`): its health, who it is, its OpenAPI, the web page
    station,  // the station only (`own`): it needs the engine, the bench or the station's own log
};

// The routes a service answers with its own handler (Serves::each, station).
enum class Own {
    none,
    health,
    station_info,
    openapi,
    web_page,
    web_asset,
    metrics,
    event_stream,
    fixture,
    start_sweep,
    pause,
    resume,
    abort,
    analyse,
    campaign_list,
    start_campaign,
    campaign,
    resume_campaign,
    abort_campaign,
    current_prompt,
    answer_prompt,
    review_determination,
    users,
    add_user,
    set_password,
    disable_user,
    enable_user,
    add_token,
    sign_in,
    whoami,
    sign_out,
    sign_determination,
    sign_lot,
    verify_chain,
    config_show,
    config_part,
    config_profile,
    config_instrument,
    config_laboratory,
    config_station,
    publish_status,
    publish_dead_letters,
    publish_retry,
};

struct Route {
    const char* method;
    const char* path;  // OpenAPI form; each {name} segment is a capture
    http::Privilege privilege;
    Run run;
    reads::Handler read;  // Serves::both
    Own own;              // the others
    Serves serves;
    const char* summary;
    reads::Key key = nullptr;  // a station's kept answers, found on the event loops (reads::Key)
};

std::span<const Route> all();
// The station's OpenAPI document: every row, its privilege as x-privilege.
nlohmann::json openapi();

}  // namespace tiltbench::daemon::routes
