// The one route table (routes.hpp).
#include "routes.hpp"

#include <algorithm>

namespace tiltbench::daemon::routes {

using http::Privilege;

namespace {

const Route kRoutes[] = {
    {"GET", "/api/v1/health", Privilege::open, Run::loop, nullptr, Own::health, Serves::each, "Liveness, version and the last event id"},
    {"GET", "/api/v1/station", Privilege::read, Run::pool, nullptr, Own::station_info, Serves::each,
     "Drivers and their state with the checks of their last open (a preset's checks: name, ok, configured, detail), the engine state, DUT slots, profiles, parts with their spec limits (and a simulated "
     "bench's true DUT parameters)"},
    {"GET", "/api/v1/fixture", Privilege::read, Run::pool, nullptr, Own::fixture, Serves::station,
     "The fixture's zero offset: the current one (latest consistent reversal pair), its age, whether sweeps apply it, "
     "and every one measured"},
    {"GET", "/api/v1/sweeps", Privilege::read, Run::pool, reads::runs, Own::none, Serves::both,
     "Runs, newest first: ?lot, device, part, station, state, since, until (UTC), limit, before=RUN_ID (the cursor: "
     "next_before of the last page)"},
    {"POST", "/api/v1/sweeps", Privilege::operate, Run::pool, nullptr, Own::start_sweep, Serves::station,
     "Start a sweep of up to 8 devices (202; 409 while another runs); a part needs a spec limit unless \"verdict\": false, "
     "an overdue calibration a \"calibration_override\" reason"},
    {"GET", "/api/v1/sweeps/{id}", Privilege::read, Run::pool, reads::run, Own::none, Serves::both,
     "A run: its record (lot, part, operator, instruments, software, config hash), state, progress, estimates, verdicts"},
    {"GET", "/api/v1/sweeps/{id}/config", Privilege::read, Run::pool, reads::run_config, Own::none, Serves::both,
     "The effective config a run stored (presets expanded), whose hash is its config_hash"},
    {"GET", "/api/v1/sweeps/{id}/points.csv", Privilege::read, Run::pool, reads::points_csv, Own::none, Serves::both,
     "Every raw point of a run as CSV, the header first: seq, time_utc, target and angle, the room's temperature_c and "
     "humidity_pct, then <serial>_v, _v_std, _v_n per device; ?metadata=comments (# lines first), ?bom=1 (UTF-8 BOM)"},
    {"GET", "/api/v1/sweeps/{id}/points.csv-metadata.json", Privilege::read, Run::pool, reads::points_csv_metadata, Own::none,
     Serves::both, "What describes points.csv (CSV on the Web metadata): the run's record and each column's meaning and unit"},
    {"GET", "/api/v1/sweeps/{id}/plots/{plot}", Privilege::read, Run::pool, reads::sweep_plot, Own::none, Serves::both,
     "A figure of one device's sweep as SVG: fit.svg (points, +-1 sigma, the sine fit), residuals.svg, derivative.svg "
     "(dV/dtheta, its zero crossings), reciprocal.svg; ?device=SERIAL (default the first); ?from_deg=&to_deg= the x axis "
     "spans at least these (a live run's profile)"},
    {"GET", "/api/v1/sweeps/{id}/fit.json", Privilege::read, Run::pool, reads::sweep_fit, Own::none, Serves::both,
     "The sine fit of one device's points so far (a live run's): points, E, u(E), A, B; ?device=SERIAL; 409 while too few"},
    {"POST", "/api/v1/sweeps/{id}/pause", Privilege::operate, Run::pool, nullptr, Own::pause, Serves::station, "Pause after the current point"},
    {"POST", "/api/v1/sweeps/{id}/resume", Privilege::operate, Run::pool, nullptr, Own::resume, Serves::station, "Resume a paused or interrupted run"},
    {"POST", "/api/v1/sweeps/{id}/abort", Privilege::operate, Run::pool, nullptr, Own::abort, Serves::station, "Abort: stop the fixture, keep every point"},
    {"POST", "/api/v1/sweeps/{id}/analyse", Privilege::operate, Run::pool, nullptr, Own::analyse, Serves::station,
     "Analyse again the sweeps whose points are all in but whose estimates are not"},
    {"GET", "/api/v1/campaigns", Privilege::read, Run::pool, nullptr, Own::campaign_list, Serves::station,
     "Campaigns, newest first: the devices swept at several orientations, their runs and state; ?limit"},
    {"POST", "/api/v1/campaigns", Privilege::operate, Run::pool, nullptr, Own::start_campaign, Serves::station,
     "Start a campaign (202): a sweep's fields and \"orientations\": [0, 90, 180, 270] (the order; reversal pairs); "
     "between runs the operator is prompted to remount (kind \"remount\")"},
    {"GET", "/api/v1/campaigns/{id}", Privilege::read, Run::pool, nullptr, Own::campaign, Serves::station,
     "A campaign: state (running, remount, interrupted, completed, aborted, failed), its runs, the prompt waiting, and per "
     "device the reversals and the misalignment vector"},
    {"POST", "/api/v1/campaigns/{id}/resume", Privilege::operate, Run::pool, nullptr, Own::resume_campaign, Serves::station,
     "Continue a campaign a stop cut off: the run it was in, then the rest"},
    {"POST", "/api/v1/campaigns/{id}/abort", Privilege::operate, Run::pool, nullptr, Own::abort_campaign, Serves::station,
     "End a campaign: its run in progress aborted (every point kept)"},
    {"GET", "/api/v1/prompts/current", Privilege::read, Run::loop, nullptr, Own::current_prompt, Serves::station, "The operator prompt waiting, if any"},
    {"POST", "/api/v1/prompts/{id}", Privilege::operate, Run::pool, nullptr, Own::answer_prompt, Serves::station,
     "Answer a prompt: {\"action\": \"done\" (take the point) | \"abort\" (stop the run)}"},
    {"GET", "/api/v1/devices", Privilege::read, Run::pool, reads::devices, Own::none, Serves::both,
     "Devices by serial: ?prefix, after=SERIAL (the cursor: next_after), limit"},
    {"GET", "/api/v1/devices/{serial}/history", Privilege::read, Run::pool, reads::device_history, Own::none, Serves::both,
     "Every sweep of a device, newest first", reads::device_history_key},
    {"GET", "/api/v1/devices/{serial}/determinations", Privilege::read, Run::pool, reads::device_determinations, Own::none, Serves::both,
     "A device's determinations, newest first: each plan's (single, reversal, two_axis) state, quantity with u, U and k, "
     "rule and sweeps; ?limit"},
    {"GET", "/api/v1/determinations", Privilege::read, Run::pool, reads::determinations, Own::none, Serves::both,
     "The engineer's queue: determinations nothing supersedes, newest first; ?state=review,no_verdict (the default; any of "
     "pass, fail, no_verdict, pending, review), ?unsigned=1 only those nobody has signed, ?limit (100)"},
    {"GET", "/api/v1/determinations/{id}", Privilege::read, Run::pool, reads::determination, Own::none, Serves::both,
     "A determination: kind, state (pass, fail, no_verdict, pending, review) with its reason, the quantity judged with "
     "u, U, k, the rule and false-accept probability, its sweeps, what it supersedes and what supersedes it"},
    {"POST", "/api/v1/determinations/{id}/review", Privilege::engineer, Run::pool, nullptr, Own::review_determination, Serves::station,
     "An engineer's answer to a determination in review: {\"decision\": \"accept\" | \"reject\", \"note\"}; a new "
     "determination supersedes it (201)"},
    {"POST", "/api/v1/determinations/{id}/signatures", Privilege::engineer, Run::pool, nullptr, Own::sign_determination, Serves::station,
     "Sign a decided determination (201): {\"meaning\": \"reviewed\" | \"approved\" | \"rejected\", \"password\" (the signer's, "
     "again), \"comment\"}; the signature keeps the printed name, time, meaning and the SHA-256 of the record's canonical JSON"},
    {"GET", "/api/v1/devices/{serial}/vector", Privilege::read, Run::pool, reads::device_vector, Own::none, Serves::both,
     "The misalignment vector (E_x, E_y), its magnitude and direction with their covariance, from the device's latest "
     "consistent reversal pairs at 0/180 and 90/270 deg"},
    {"GET", "/api/v1/devices/{serial}/plots/history.svg", Privilege::read, Run::pool, reads::device_history_plot, Own::none, Serves::both,
     "A device's E with +-1 u over its sweeps in time order, coloured by verdict, the spec limits; ?estimator (default "
     "the one its latest verdict judged by)"},
    {"GET", "/api/v1/devices/{serial}/certificate", Privilege::read, Run::pool, reads::certificate, Own::none, Serves::both,
     "A device's calibration certificate (ISO/IEC 17025 7.8) as HTML that prints on A4, for its latest determination (of "
     "?sweep=ID when given): issued and numbered the first time it is asked for, the same number ever after; a "
     "determination pending, in review or superseded gets a draft, numbered by nothing"},
    {"GET", "/api/v1/certificates/{number}", Privilege::read, Run::pool, reads::certificate_record, Own::none, Serves::both,
     "An issued certificate as a record: number, determination, device, issued (UTC) and by whom, the certificate it "
     "replaces (an amended one, 7.8.8) and the one that replaced it"},
    {"GET", "/api/v1/certificates/{number}/document", Privilege::read, Run::pool, reads::certificate_document, Own::none,
     Serves::both, "An issued certificate as HTML, its number on every printed page"},
    {"GET", "/api/v1/devices/{serial}/history.csv", Privilege::read, Run::pool, reads::device_history_csv, Own::none, Serves::both,
     "A device's history as CSV, the header first: E, u(E) (1 sigma), A, B, verdict per sweep; ?metadata=comments, ?bom=1"},
    {"GET", "/api/v1/devices/{serial}/history.csv-metadata.json", Privilege::read, Run::pool, reads::device_history_csv_metadata,
     Own::none, Serves::both, "What describes history.csv: each column's meaning and unit"},
    {"GET", "/api/v1/lots", Privilege::read, Run::pool, reads::lots, Own::none, Serves::both,
     "Lots, latest activity first, with their time span, devices, sweeps and yield: ?part, since, until, limit, offset"},
    {"GET", "/api/v1/lots/{lot}", Privilege::read, Run::pool, reads::lot, Own::none, Serves::both,
     "Lot statistics: per estimator (robust outliers by modified z-score), the spec (yield, Cpk, failures), retests; "
     "?estimator, z, since, until"},
    {"GET", "/api/v1/lots/{lot}/devices.csv", Privilege::read, Run::pool, reads::lot_devices_csv, Own::none, Serves::both,
     "A lot's export, the header first: one row per device (its latest determination): state, plan, value, u (1 sigma), "
     "k, U, limit, rule, orientations, the judged sweep and its partner, E, u(E), A, B, flags (outlier among them), time, "
     "operator, station, signatures, certificate; ?estimator, ?metadata=comments, ?bom=1"},
    {"GET", "/api/v1/lots/{lot}/devices.csv-metadata.json", Privilege::read, Run::pool, reads::lot_devices_csv_metadata, Own::none,
     Serves::both, "What describes devices.csv: the lot, its release, each column's meaning and unit"},
    {"GET", "/api/v1/lots/{lot}/plots/histogram.svg", Privilege::read, Run::pool, reads::lot_histogram, Own::none, Serves::both,
     "A histogram of the lot's judged values (each device's latest determination), the spec limits, the outliers named; "
     "?estimator (default the judging one)"},
    {"GET", "/api/v1/lots/{lot}/devices.json", Privilege::read, Run::pool, reads::lot_devices_json, Own::none, Serves::both, "The same as JSON"},
    {"POST", "/api/v1/lots/{lot}/signatures", Privilege::engineer, Run::pool, nullptr, Own::sign_lot, Serves::station,
     "Sign a lot's release (201): as a determination's; the record is the lot's members (each device's latest determination)"},
    {"GET", "/api/v1/parts/{part}/lots", Privilege::read, Run::pool, reads::part_lots, Own::none, Serves::both,
     "A part's lots in time order with mean, sd, yield and Cpk of the judging estimator: a control chart"},
    {"GET", "/api/v1/parts/{part}/plots/trend.svg", Privilege::read, Run::pool, reads::part_trend_plot, Own::none, Serves::both,
     "A control chart of a part: each lot's mean E +- sd in time order, its yield above, the centre line and spec limits; "
     "?since, until"},
    {"GET", "/api/v1/audit", Privilege::read, Run::pool, reads::audit, Own::none, Serves::both,
     "The audit log, newest first: every state-changing request, its client, outcome and reason; ?since, until, run, "
     "before, limit"},
    {"GET", "/api/v1/users", Privilege::admin, Run::pool, nullptr, Own::users, Serves::station,
     "The station's users by name: role, whether a PIN is set, disabled, locked until, created, last sign-in"},
    {"POST", "/api/v1/users", Privilege::admin, Run::pool, nullptr, Own::add_user, Serves::station,
     "Add a user (201): {\"name\", \"role\": \"operator\" | \"engineer\" | \"admin\", \"password\" (8 to 1024 bytes), \"pin\" "
     "(optional, 4 to 8 digits: a bench sign-in with operator privileges)}"},
    {"POST", "/api/v1/users/{name}/password", Privilege::own, Run::pool, nullptr, Own::set_password, Serves::station,
     "Set a user's password and/or PIN: {\"password\", \"pin\"} (\"pin\": \"\" removes it); clears a lockout; the user or an admin"},
    {"POST", "/api/v1/users/{name}/disable", Privilege::admin, Run::pool, nullptr, Own::disable_user, Serves::station,
     "Disable a user: their sign-ins and tokens are refused from now on (a user is never deleted: the records name them)"},
    {"POST", "/api/v1/users/{name}/enable", Privilege::admin, Run::pool, nullptr, Own::enable_user, Serves::station,
     "Enable a user again, and lift a lockout"},
    {"POST", "/api/v1/users/{name}/tokens", Privilege::own, Run::pool, nullptr, Own::add_token, Serves::station,
     "A new API token of a user for scripts (201, {\"token\"}: shown once, stored as its SHA-256): {\"label\"}; the user or an admin"},
    {"POST", "/api/v1/sessions", Privilege::open, Run::pool, nullptr, Own::sign_in, Serves::station,
     "Sign in (the web page): {\"name\", \"password\"} or {\"name\", \"pin\"} (operator privileges only) gives a session "
     "token for 12 h (201); 5 failures in a row lock the user for 15 minutes (423)"},
    {"GET", "/api/v1/sessions/current", Privilege::read, Run::pool, nullptr, Own::whoami, Serves::station,
     "Who is asking: name, role, the role acted in, how signed in (token_file, api_token, session, pin_session), or null"},
    {"DELETE", "/api/v1/sessions/current", Privilege::read, Run::pool, nullptr, Own::sign_out, Serves::station,
     "Sign out: the session token given is revoked"},
    {"GET", "/api/v1/verify", Privilege::read, Run::pool, nullptr, Own::verify_chain, Serves::each,
     "Walk the records' hash chain now: per station (the lab's: every one) intact, links, rows, or the first break "
     "(table, row, link, problem)"},
    {"GET", "/api/v1/events", Privilege::read, Run::loop, nullptr, Own::event_stream, Serves::station,
     "Server-sent events: state, progress, prompts; each has an id, and Last-Event-ID or ?after=N replays the backlog "
     "after it (503 beyond api.max_event_clients)"},
    {"GET", "/api/v1/openapi.json", Privilege::open, Run::loop, nullptr, Own::openapi, Serves::each, "This document"},
    {"GET", "/metrics", Privilege::read, Run::loop, nullptr, Own::metrics, Serves::station,
     "Prometheus metrics (text format 0.0.4): engine state, runs ended by state, points taken, faults by device and kind, "
     "settle times, HTTP requests by route and status, event clients, database size"},
    // The config changed through the API (config/changes.hpp): checked whole, kept beside the database, applied by a reload.
    {"GET", "/api/v1/config", Privilege::engineer, Run::pool, nullptr, Own::config_show, Serves::station,
     "The running config (effective) and the changes made through the API, with the file they are kept in"},
    {"PUT", "/api/v1/config/parts/{part}", Privilege::engineer, Run::pool, nullptr, Own::config_part, Serves::station,
     "Set a part's spec limit (a limits entry: max_abs_misalignment_deg, estimator, verdict_rule, quantity, plan, stackup, "
     "approval): checked with the whole config, kept, and applied by a reload between runs (409 while one runs)"},
    {"PUT", "/api/v1/config/profiles/{name}", Privilege::engineer, Run::pool, nullptr, Own::config_profile, Serves::station,
     "Set a sweep profile (ranges, dense, settle, samples_per_point, ...): checked, kept, applied by a reload between runs"},
    {"PUT", "/api/v1/config/instruments/{role}", Privilege::admin, Run::pool, nullptr, Own::config_instrument, Serves::station,
     "Set the inclinometer's or the fixture's identity and calibration (model, serial, calibration_due, certificate, "
     "calibrated_by, calibration_u_deg, ...): checked, kept, applied by a reload between runs"},
    {"PUT", "/api/v1/config/laboratory", Privilege::admin, Run::pool, nullptr, Own::config_laboratory, Serves::station,
     "Set the laboratory its certificates name (name, address, accreditation, procedure {id, version})"},
    {"PUT", "/api/v1/config/station", Privilege::admin, Run::pool, nullptr, Own::config_station, Serves::station,
     "Set top-level settings of the station config (default_profile, duts, drivers, fixture_offset, gravity_check, ...; "
     "not station, database, presets_dir, api, replication or publish: the config file's): checked, kept, applied by a reload"},
    // The events handed to the factory (config "publish"; publish/publisher.hpp).
    {"GET", "/api/v1/publish", Privilege::read, Run::pool, nullptr, Own::publish_status, Serves::station,
     "Each publisher (webhook, MQTT): its target, connected, backlog and the age of the oldest event waiting, delivered, "
     "failures, dead letters, last error and last success"},
    {"GET", "/api/v1/publish/{name}/dead-letters", Privilege::read, Run::pool, nullptr, Own::publish_dead_letters,
     Serves::station, "The events a publisher's receiver refused for longer than dead_letter_after_s, set aside, never dropped"},
    {"POST", "/api/v1/publish/{name}/retry", Privilege::engineer, Run::pool, nullptr, Own::publish_retry, Serves::station,
     "Send a publisher's dead letters again, and end its wait to retry now"},
    // The station web page (not JSON): its data comes from the routes above, with the token when they need it.
    {"GET", "/", Privilege::open, Run::loop, nullptr, Own::web_page, Serves::each, "The station web page: state, drivers, start a sweep, prompts, results"},
    {"GET", "/runs/{id}", Privilege::open, Run::loop, nullptr, Own::web_page, Serves::each, "The web page of a run"},
    {"GET", "/devices/{serial}", Privilege::open, Run::loop, nullptr, Own::web_page, Serves::each, "The web page of a device"},
    {"GET", "/lots/{lot}", Privilege::open, Run::loop, nullptr, Own::web_page, Serves::each, "The web page of a lot"},
    {"GET", "/parts/{part}", Privilege::open, Run::loop, nullptr, Own::web_page, Serves::each, "The web page of a part"},
    {"GET", "/review", Privilege::open, Run::loop, nullptr, Own::web_page, Serves::each,
     "The engineer's review queue: determinations in review, without a verdict, awaiting a signature"},
    {"GET", "/assets/{name}", Privilege::open, Run::loop, nullptr, Own::web_asset, Serves::each, "The web page's script and style"},
};

}  // namespace

std::span<const Route> all() { return kRoutes; }

nlohmann::json openapi() {
    using nlohmann::json;
    json paths = json::object();
    for (const auto& r : all()) {
        std::string method = r.method;
        std::transform(method.begin(), method.end(), method.begin(), ::tolower);
        json op = {{"summary", r.summary},
                   {"responses", {{"200", {{"description", "OK"}}}, {"4XX", {{"description", "{\"error\", \"detail\"}"}}}}}};
        op["x-privilege"] = http::to_string(r.privilege);
        if (r.privilege != Privilege::open) op["security"] = json::array({{{"bearer", json::array()}}});
        paths[r.path][method] = op;
    }
    return {{"openapi", "3.0.3"},
            {"info", {{"title", "tiltbench"}, {"version", "1"}}},
            {"components", {{"securitySchemes", {{"bearer", {{"type", "http"}, {"scheme", "bearer"}}}}}}},
            {"paths", paths}};
}

}  // namespace tiltbench::daemon::routes
