// The station config: one JSON file (/etc/tiltbench/tiltbench.json in
// production); with none, the embedded default runs the simulated bench with
// three DUTs like the paper's MA6/MA7/MA8.
//
// Loading validates everything and reports every error at once, each with its
// JSON path; the effective config (every default filled in) is what a sweep
// stores beside its points.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace tiltbench::config {

// Which accelerometer channel is which DUT slot.
struct DutSlot {
    std::string slot;  // "A", "B", ...
    std::size_t channel = 0;
    double nominal_phase_deg = 0.0;
};

// Settling is measured: over a sliding window the inclinometer readings'
// standard deviation stays below max_deviation_deg and their least-squares
// slope below max_drift_deg_per_s.
struct Settle {
    double window_s = 1.0;
    double max_deviation_deg = 0.02;
    double max_drift_deg_per_s = 0.02;
    double timeout_s = 30.0;
    // Vibration: a point whose inclinometer readings, while its outputs were
    // sampled (after settling), scatter by more than this (their standard
    // deviation, deg) was knocked: it is taken again once before the
    // analysis (Engine::retake_points). Default 3 × max_deviation_deg; 0: never.
    double vibration_limit_deg = 0.06;
};

struct Profile {
    std::string name;
    std::vector<double> angles_deg;  // in sweep order, expanded from ranges and dense zones
    Settle settle;
    int samples_per_point = 16;
    double point_timeout_s = 60.0;
    double sweep_timeout_s = 4 * 3600.0;
    // The fixture's move speed, deg/s, where its driver does not know it (or
    // to say otherwise): a move of d deg must be in position within
    // 1.5·d/v + 5 s, its motion timeout, or the fixture stalled. Unset: the
    // driver's own speed (a sim's slew, an AZ drive's "speed" word).
    std::optional<double> move_speed_deg_per_s{};
};

// What a part's limit judges (a device's determination): E, the misalignment
// in the tilt plane at 0 deg; the magnitude √(E_x² + E_y²) of the vector; or
// its larger component max(|E_x|, |E_y|). The last two need both axes.
enum class Quantity { E, magnitude, max_component };
// The measurement plan a part's verdict needs: one sweep, a 0/180 reversal
// pair, or a two-axis campaign (0/90/180/270). Less than the plan is pending.
enum class Plan { single, reversal, two_axis };
const char* to_string(Quantity q);
const char* to_string(Plan p);

struct SpecLimit {
    std::string part_number;
    double max_abs_misalignment_deg = 1.0;
    std::string estimator = "sine_fit";  // whose E the verdict judges
    // "simple": pass when |E| <= limit; "guard_band": when |E| + U <= limit,
    // U the expanded uncertainty of the device's budget.
    std::string verdict_rule = "simple";
    // The mounting stack-up of the assembly (the paper's Table 2 layers), as
    // a type-B term of the budget: each layer's tilt a rectangular bound,
    // u = RSS/√3. Unset: none.
    std::optional<double> stackup_rss_deg{};
    nlohmann::json stackup{};  // the layers as configured (null: none), for the effective config
    Quantity quantity{Quantity::E};
    Plan plan{Plan::single};  // default: single for E, two_axis for magnitude and max_component
    // "approval": "required": a device's certificate is issued only once an
    // engineer has signed its determination "approved" (issue 31).
    bool approval_required{false};
};

struct Api {
    std::string listen_address = "127.0.0.1";
    int port = 8470;
    std::string token_file = "/var/lib/tiltbench/token";
    bool open_reads = true;  // reads need no token (on loopback)
    std::size_t max_body_bytes = 64 * 1024;
    // The server's guards (daemon/api/server.hpp): a new connection's head
    // within header_timeout_s, the next request on a kept-alive one within
    // idle_timeout_s; connections in all and from one address; event-stream clients.
    double header_timeout_s = 10, idle_timeout_s = 30;
    int max_connections = 512, max_connections_per_address = 64, max_event_clients = 256;
    // Host names a request may name besides loopback and the addresses the
    // server listens on (a DNS-rebinding page names its own: 421).
    std::vector<std::string> allowed_hosts;
};

// An instrument a result depends on, as the lab's records name it.
struct Identity {
    std::string model, serial;
    std::string calibration_due;  // YYYY-MM-DD, '' when it has none
    // As its certificate states them (the inclinometer's): the expanded
    // calibration uncertainty U with its coverage factor k, and the
    // resolution; type-B terms of every result's budget. 0: not stated.
    double calibration_u_deg = 0.0, calibration_k = 2.0, resolution_deg = 0.0;
    // The inclinometer's stated zero tolerance (± deg, a bound): the default
    // bound of an unmeasured fixture offset. 0: not stated.
    double zero_tolerance_deg = 0.0;
    // The stated noise of one reading (1 sigma, deg; 0: not stated). At least
    // half the resolution, it dithers the rounding (docs/metrology.md, budget).
    double noise_deg = 0.0;
    // Its traceability, as its own calibration certificate states it (a
    // certificate's traceability section, ISO/IEC 17025 7.8.4.1 b): that
    // certificate's number and the laboratory that issued it. '': not given.
    std::string certificate, calibrated_by;
};

// "laboratory": who issues the certificates and by which procedure
// (ISO/IEC 17025 7.8.2.1 b, c): printed on each certificate as the run
// recorded it (its effective config).
struct Laboratory {
    std::string name, address;
    std::string accreditation;  // e.g. "DAkkS D-K-12345-01-00"; '' when not accredited
    std::string procedure_id, procedure_version;  // the lab's written procedure the station runs
    bool given() const { return !name.empty(); }
};

// "fixture_offset": whether single-orientation sweeps subtract the fixture's
// zero offset as its latest consistent reversal pair measured it (its
// uncertainty added in quadrature), and how old that may be.
// Never measured, or older than max_age_days: every single sweep's budget
// carries an "unmeasured fixture offset" term, a rectangular bound of
// bound_deg (default: the inclinometer's zero tolerance, else 0.2 deg).
struct FixtureOffsetUse {
    bool apply = true;
    double max_age_days = 90.0;
    double bound_deg = 0.2;
};
inline constexpr double kDefaultFixtureOffsetBoundDeg = 0.2;

// "gravity_check": the station watches its own physics, per sweep, before the
// analysis is stored (docs/metrology.md, "Gravity consistency"). A device's
// sine-fit sensitivity B against its latest previous determination's: apart
// by more than sigmas·u_c and by more than sensitivity_tolerance·B (relative;
// 0: off). And on a full circle the inclinometer's scale against gravity, at
// the ±90° flip points beyond sigmas·u and its certificate's U. A sweep that fails pauses with the
// numbers; resume stores it as measured.
struct GravityCheck {
    double sensitivity_tolerance = 0.02;
    double sigmas = 5.0;
    bool flips = true;
};

// "replication": the lab database this station sends its records to
// (central/replicator.hpp). Empty postgresql: none, the station alone.
// Not part of a run's effective config: where records are copied to does
// not change what they are.
struct Replication {
    std::string postgresql;  // libpq connection string, no password in it (the libpq environment, ~/.pgpass)
    double timeout_s = 10;   // to connect, and for each statement
    long long batch_rows = 20000;
};

// "publish": the events handed to the factory (publish/publisher.hpp):
// determinations, signatures, lot releases, certificates, runs' ends and
// faults, to webhooks and an MQTT broker. Like replication, not part of a
// run's effective config.
inline constexpr const char* kEventWords[] = {"determination", "signature", "lot_release", "certificate", "run_end", "fault"};

struct Webhook {
    std::string name;         // unique among the publishers: its place in the events is kept under it
    std::string url;          // http:// or https://
    std::string secret_file;  // the HMAC key, shared with the receiver
    std::string ca_file;      // '' : the system's CA store
    std::vector<std::string> events;  // of kEventWords; every kind when not given
    double timeout_s = 10;
};

struct MqttTls {
    bool enabled = false;
    std::string ca_file, cert_file, key_file;  // ca_file '' : the system's CA store
};

struct Mqtt {
    std::string name = "mqtt";  // its place's key
    std::string host;
    int port = 1883;
    std::string topic_prefix = "tiltbench";
    std::string client_id;  // '' : "tiltbench-<station>"
    std::string username, password_file;
    std::vector<std::string> events;
    MqttTls tls;
    double timeout_s = 10;
    int keepalive_s = 30;
};

struct Publish {
    std::string base_url;  // how receivers reach this station's REST API; '' : http://<host name>:<api port>
    std::vector<Webhook> webhooks;
    std::optional<Mqtt> mqtt;
    double retry_min_s = 1, retry_max_s = 300;
    double dead_letter_after_s = 86400;  // a refused event set aside after this long (0: never)
};

struct Station {
    std::string name = "station-1";
    std::string fixture_name = "fixture-1";
    FixtureOffsetUse fixture_offset;
    GravityCheck gravity_check;
    nlohmann::json accelerometer, inclinometer, fixture;  // driver blocks (drivers/registry.hpp)
    nlohmann::json environment;  // the room's temperature/humidity sensor's block; null: none (optional)
    std::string presets_dir = "/usr/share/tiltbench/devices";  // where the package puts them
    // "instruments": {"inclinometer": {...}, "fixture": {...}}: recorded on every run;
    // a sweep with a calibration overdue is refused unless overridden.
    Identity inclinometer_identity, fixture_identity;
    Laboratory laboratory;
    std::vector<DutSlot> duts;
    std::vector<Profile> profiles;
    std::string default_profile;
    std::vector<SpecLimit> limits;
    Api api;
    std::string database_path = "/var/lib/tiltbench/tiltbench.db";
    Replication replication;
    Publish publish;
    // The whole config, defaults filled in and presets expanded (the driver
    // blocks as built; "expanded_presets" names the preset of each): what a
    // run stores and hashes.
    nlohmann::json effective;

    const Profile* profile(const std::string& name) const;
    const SpecLimit* limit(const std::string& part_number) const;
};

struct Loaded {
    std::optional<Station> station;
    std::vector<std::string> errors;    // "source: path: problem", all of them
    std::vector<std::string> warnings;  // accepted, but a person should know (an open API on the network)
};

Loaded load_station(std::string_view json_text, const std::string& source);
// The embedded default: the simulated bench, three DUTs, the paper's profile.
const char* default_station_json();

// Why a libpq connection string (replication.postgresql, tiltbenchd
// --central --postgresql) may not be given: it holds a password, or is
// empty; "" when it is fine.
std::string password_in(const std::string& conninfo);

}  // namespace tiltbench::config
