// tiltbench: the operator's command.
#include <CLI/CLI.hpp>
#include <cstdlib>
#include <iostream>

#include <unistd.h>

#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/build_info.hpp"
#include "tiltbench/core/file_text.hpp"
#include "tiltbench/daemon/commands.hpp"
#include "tiltbench/daemon/remote.hpp"

using namespace tiltbench;

namespace {

constexpr const char* kStationConfig = "/etc/tiltbench/tiltbench.json";  // tiltbenchd's default

// The command line: every option's target, and the table of the commands
// that talk to tiltbenchd (a subcommand and its RemoteArgs::command).
struct Cli {
    CLI::App app{"tiltbench: input-axis misalignment of MEMS accelerometers from tilt sweeps"};
    daemon::AnalyzeArgs an;
    daemon::PlotArgs pl;
    daemon::StackupArgs st;
    daemon::SimulateArgs sim;
    daemon::PlanArgs plan;
    daemon::DbArgs dba;
    daemon::RemoteArgs rem;
    bool plan_from_station = false, no_follow = false, campaign_no_follow = false;
    bool csv_flag = false;  // sweep points --csv: points are CSV anyway
    std::string config_path;  // --config: the station config whose api --url and --token-file default to
    CLI::App *analyze = nullptr, *plot_cmd = nullptr, *stackup = nullptr, *simulate = nullptr, *plan_cmd = nullptr;
    CLI::App *db_backup = nullptr, *db_check = nullptr, *db_verify = nullptr;
    CLI::App* lot_cmd = nullptr;  // lot sign is added with the determinations' commands
    std::vector<std::pair<CLI::App*, std::string>> remote;

    // The command asked for talks to tiltbenchd (so --url and --token-file matter).
    bool needs_service() const {
        for (const auto& [sc, name] : remote)
            if (*sc) return true;
        return (plan_cmd && *plan_cmd && plan_from_station) || (db_verify && *db_verify && db_verify->count("--url"));
    }
    void remote_options(CLI::App* sc) {
        sc->add_option("--url", rem.url, "Where tiltbenchd listens (default: the station config's api, see --config)");
        sc->add_option("--token-file", rem.token_file, "The service's API token file (default: the station config's)");
        sc->add_flag("--json", rem.json, "Print the daemon's JSON");
        sc->footer("Exit: 0 done, 1 refused, 2 usage, 3 daemon unreachable, 4 token refused, 5 busy, 6 version mismatch,\n"
                   "7 the followed run ended other than completed, 8 detached from a followed run that goes on.");
    }
    // A command of tiltbenchd's: its options, and its row of the table.
    void named(CLI::App* sc, const std::string& command) {
        remote_options(sc);
        remote.emplace_back(sc, command);
    }
    // Filters shared by the lists.
    void since_until(CLI::App* sc) {
        sc->add_option("--since", rem.since, "From this UTC time on (2026-12-15, 2026-12-15T08:00)");
        sc->add_option("--until", rem.until, "Up to this UTC time, all of it (2026-12-15: the whole day)");
    }
};

void add_analyze(Cli& k) {
    auto& app = k.app;
    auto& an = k.an;
    auto& rq = an.request;
    auto* analyze = app.add_subcommand(
        "analyze", "Run every misalignment estimator on a sweep CSV file (offline: no daemon, no hardware)");
    analyze->footer(
        "CSV: '#' comment lines, a header row, a column angle_deg (inclinometer, deg) and output columns in V\n"
        "(default output_v); optional <column>_std (sample deviation, V), <column>_n (samples averaged) and\n"
        "angle_deg_std (the angle readings' deviation, deg; else --angle-noise-deg where stated).\n"
        "Exit 0 when analysed (estimators that cannot run say why), 1 for unreadable or invalid input, 2 for usage.");
    analyze->add_option("file", an.file, "Sweep CSV file, or - for standard input")->required();
    analyze->add_option("--column", rq.columns, "Output column to analyse (repeatable), or 'all' for every *_v column (default: output_v, else the "
                    "first *_v column)");
    analyze
        ->add_option_function<double>(
            "--sensitivity", [&](double v) { rq.suite.analytical.sensitivity_v_per_g = v; },
            "Known sensitivity for analytical_fit, V/g (default: from the +-1 g flip points)")
        ->check(CLI::PositiveNumber);
    analyze->add_option("--nominal-phase-deg", rq.nominal_phase_deg, "The channel's nominal phase phi0, deg")
        ->check(CLI::Range(-360.0, 360.0));
    analyze->add_option("--angle-noise-deg", rq.stated_angle_noise_deg,
                        "The inclinometer's stated reading noise, deg: weights the points (errors in variables) "
                        "where the file has no angle_deg_std")
        ->check(CLI::Range(0.0, 10.0));
    analyze->add_flag("--json", an.json, "Print the results as JSON");
    analyze->add_option("--bootstrap", rq.suite.bootstrap.replicates, "Bootstrap replicates for the derivative methods")
        ->check(CLI::Range(0, 100000))
        ->capture_default_str();
    analyze->add_option("--seed", rq.suite.bootstrap.seed, "Bootstrap seed")->capture_default_str();
    analyze->add_option("--window-deg", rq.suite.derivative.window_deg,
                        "Savitzky-Golay window of the derivative methods, its full span in deg")
        ->check(CLI::Range(0.01, 90.0))
        ->capture_default_str();
    analyze->add_option("--poly-order", rq.suite.derivative.polynomial_order, "Savitzky-Golay polynomial order")
        ->check(CLI::Range(1, 4))
        ->capture_default_str();
    analyze->add_option("--search-deg", rq.suite.derivative.search_half_width_deg,
                        "Half-width of the zone searched around each extremum, deg")
        ->check(CLI::Range(0.1, 45.0))
        ->capture_default_str();
    analyze->add_option("--harmonics", rq.suite.harmonic.highest_harmonic, "Highest harmonic of harmonic_fit (2 or 3)")
        ->check(CLI::IsMember({2, 3}))
        ->capture_default_str();
    k.analyze = analyze;
}

void add_plot(Cli& k) {
    auto& app = k.app;
    auto& pl = k.pl;
    auto* plot_cmd = app.add_subcommand("plot", "One of the paper's figures of a sweep CSV file as SVG (offline)");
    plot_cmd->footer("Kinds: fit (points with +-1 sigma bars and the sine fit; E and u(E) in the title), residuals (of the\n"
                     "sine fit, mV), derivative (dV/dtheta with its zero crossings and slope peaks), reciprocal\n"
                     "((dV/dtheta)^-1 with its asymptotes). --png renders through rsvg-convert (Debian librsvg2-bin).");
    plot_cmd->add_option("file", pl.file, "Sweep CSV file (as for analyze), or - for standard input")->required();
    plot_cmd->add_option("--kind", pl.kind, "fit, residuals, derivative or reciprocal")
        ->check(CLI::IsMember({"fit", "residuals", "derivative", "reciprocal"}))
        ->capture_default_str();
    plot_cmd->add_option("--column", pl.column, "Output column (default: output_v, else the file's first *_v column)");
    plot_cmd->add_option("-o,--output", pl.output, "Output file (default: standard output)");
    plot_cmd->add_flag("--png", pl.png, "Write PNG instead of SVG (needs -o)");
    plot_cmd->add_option("--nominal-phase-deg", pl.request.nominal_phase_deg, "The channel's nominal phase phi0, deg")
        ->check(CLI::Range(-360.0, 360.0));
    plot_cmd->add_option("--window-deg", pl.request.suite.derivative.window_deg,
                         "Savitzky-Golay window of the derivative, its full span in deg")
        ->check(CLI::Range(0.01, 90.0))
        ->capture_default_str();
    k.plot_cmd = plot_cmd;
}

void add_stackup_simulate(Cli& k) {
    auto& app = k.app;
    auto& st = k.st;
    auto& sim = k.sim;
    auto* stackup = app.add_subcommand("stackup", "Tilt stack-up of an assembly's layers (the paper's Table 2)");
    stackup->add_option("file", st.file, "Stack-up JSON file (see config/examples/stackup-paper.json)")->required();
    stackup->add_flag("--json", st.json, "Print the results as JSON");
    auto* simulate = app.add_subcommand("simulate", "Write a simulated sweep CSV of one channel from the sensor model");
    simulate->add_option("--offset-v", sim.model.offset_v, "Zero-g offset A, V")->capture_default_str();
    simulate->add_option("--sensitivity", sim.model.sensitivity_v_per_g, "Sensitivity B, V/g")->capture_default_str();
    simulate->add_option("--misalignment-deg", sim.model.misalignment_deg, "Misalignment E, deg")->capture_default_str();
    simulate->add_option("--nominal-phase-deg", sim.model.nominal_phase_deg, "Nominal phase phi0, deg")
        ->capture_default_str();
    simulate->add_option("--k2", sim.model.k2_per_g, "Second-order nonlinearity K2, 1/g")->capture_default_str();
    simulate->add_option("--noise-v", sim.noise_v, "Noise of one sample, V")->capture_default_str();
    simulate->add_option("--samples", sim.samples, "Samples averaged per point")->capture_default_str();
    simulate->add_option("--from-deg", sim.from_deg, "First angle, deg")->capture_default_str();
    simulate->add_option("--to-deg", sim.to_deg, "Last angle, deg")->capture_default_str();
    simulate->add_option("--step-deg", sim.step_deg, "Angle step, deg")->capture_default_str();
    simulate->add_option("--seed", sim.seed, "Noise seed")->capture_default_str();
    k.stackup = stackup;
    k.simulate = simulate;
}

// Where tiltbenchd listens as a client reaches it: a wildcard address is this
// machine's loopback, an IPv6 literal goes in brackets.
std::string api_url(const config::Api& api) {
    std::string host = api.listen_address;
    if (host == "0.0.0.0" || host.empty()) host = "127.0.0.1";
    else if (host == "::") host = "[::1]";
    else if (host.find(':') != std::string::npos) host = "[" + host + "]";
    return "http://" + host + ":" + std::to_string(api.port);
}

// --url and --token-file not given take the station config's "api": the file
// of --config, else $TILTBENCH_CONFIG, else /etc/tiltbench/tiltbench.json, else
// the embedded default (as tiltbenchd chooses). A config named that cannot be
// read or has errors is refused with them (exit 2), never silently replaced.
bool remote_defaults(Cli& k, std::ostream& err) {
    auto& rem = k.rem;
    if (!rem.url.empty() && !rem.token_file.empty()) return true;
    std::string path = k.config_path;
    const char* env = std::getenv("TILTBENCH_CONFIG");
    if (path.empty() && env && *env) path = env;
    const bool named = !path.empty();
    if (!named && ::access(kStationConfig, F_OK) == 0) path = kStationConfig;
    std::string text = config::default_station_json();
    if (!path.empty()) {
        auto file = core::read_text_file(path);
        if (!file.ok) {
            err << "tiltbench: the station config (for --url and --token-file): " << file.error << "\n";
            return false;
        }
        text = std::move(file.text);
    }
    const auto loaded = config::load_station(text, path.empty() ? "the embedded config" : path);
    if (!loaded.station) {
        err << "tiltbench: the station config " << (path.empty() ? "(embedded)" : path)
            << " has errors, so --url and --token-file have no default (give them, or --config FILE):\n";
        for (const auto& e : loaded.errors) err << "  " << e << "\n";
        return false;
    }
    if (rem.url.empty()) rem.url = api_url(loaded.station->api);
    if (rem.token_file.empty()) rem.token_file = loaded.station->api.token_file;
    return true;
}

void add_plan(Cli& k) {
    auto& app = k.app;
    auto& plan = k.plan;
    auto& rem = k.rem;
    auto* plan_cmd = app.add_subcommand("plan", "The shortest sweep whose sine_fit u(E) meets a target, from the Cramer-Rao bound "
                                                "and the station's timing");
    plan_cmd->add_option("--target-u", plan.target_u_deg, "Target u(E), deg")->required()->check(CLI::PositiveNumber);
    plan_cmd->add_option("--noise-v", plan.noise_v, "Output noise of one sample, V")->required()->check(CLI::PositiveNumber);
    plan_cmd->add_option("--sensitivity", plan.sensitivity_v_per_g, "Sensitivity B, V/g")->required()->check(CLI::PositiveNumber);
    plan_cmd->add_option("--range", plan.range, "Tilt range FROM..TO, deg")->capture_default_str();
    plan_cmd->add_option("--point-s", plan.point_s, "Time to move one step and settle, s (measure it: the gap between "
                                                    "points of a run, less its sampling)")
        ->capture_default_str();
    plan_cmd->add_option("--sample-s", plan.sample_s, "Time of one sample, s")->capture_default_str();
    plan_cmd->add_option("--max-samples", plan.max_samples, "At most this many samples a point")->capture_default_str();
    plan_cmd->add_option("--write-profile", plan.write_profile, "Write the plan as a profile (JSON) to this file");
    plan_cmd->add_option("--name", plan.name, "The profile's name")->capture_default_str();
    plan_cmd->add_flag("--json", plan.json, "Print the plan as JSON");
    plan_cmd->add_flag("--station", k.plan_from_station,
                       "Take the time a point from tiltbenchd's latest completed sweep (its median gap less its sampling)");
    plan_cmd->add_option("--url", rem.url, "Where tiltbenchd listens (with --station; default: the station config's)");
    plan_cmd->add_option("--token-file", rem.token_file, "The service's API token file (with --station)");
    k.plan_cmd = plan_cmd;
}

void add_station_sweep(Cli& k) {
    auto& app = k.app;
    auto& rem = k.rem;
    auto* station_cmd = app.add_subcommand("station", "The station's drivers and their state (tiltbenchd)");
    k.named(station_cmd, "station");
    auto* fixture_cmd = app.add_subcommand("fixture", "The fixture's zero offset from reversal pairs: current, age, history");
    k.named(fixture_cmd, "fixture");
    auto* sweep = app.add_subcommand("sweep", "Start and steer sweeps on tiltbenchd");
    sweep->require_subcommand(1);
    auto* start = sweep->add_subcommand("start", "Start a sweep of up to 8 devices, one per DUT slot");
    k.named(start, "sweep start");
    start->add_option("--device", rem.devices, "Device: SLOT=SERIAL (G=SN7, repeat), or serials alone in DUT slot order")->required();
    start->add_option("--lot", rem.lot, "Lot")->required();
    start->add_option("--part", rem.part_number, "Part number (its spec limit gives the verdict)")->required();
    start->add_option("--profile", rem.profile, "Sweep profile (default: the config's)");
    start->add_option("--orientation", rem.orientation, "Orientation on the fixture, deg")->check(CLI::IsMember({0, 90, 180, 270}));
    start->add_option("--partner", rem.partner, "The run of the same devices turned 180 deg (reversal pair)");
    start->add_option("--operator", rem.operator_name, "Operator name");
    start->add_option("--customer", rem.customer, "The customer the devices are measured for (on their certificates)");
    start->add_option("--received", rem.received_date, "The date the devices were received, YYYY-MM-DD");
    start->add_option("--condition", rem.item_condition, "The devices' condition on receipt");
    start->add_flag("--no-verdict", rem.no_verdict,
                    "Sweep a part that has no spec limit, without a verdict (the run records it)");
    start->add_option("--calibration-override", rem.calibration_override,
                      "Go ahead although an instrument's calibration is overdue; the reason is recorded on the run and "
                      "in the audit trail");
    start->add_flag("--follow", rem.follow,
                    "Follow progress to the end and print the results (default on a terminal): a progress bar, the\n"
                    "operator prompts with the live reading; keys: Enter takes the point, a aborts, Ctrl-C asks");
    start->add_flag("--no-follow", k.no_follow, "Return once started");
    for (const char* name : {"status", "show", "pause", "resume", "abort", "analyse", "points", "follow"}) {
        const std::string n = name;
        auto* sc = sweep->add_subcommand(name, n == "points"    ? "Every raw point of a run as CSV"
                                               : n == "follow"  ? "Follow a running run again (after detaching), to its end"
                                               : n == "analyse" ? "Analyse again the sweeps of a run whose points are all in "
                                                                  "but whose estimates are not (a crash, a full disk)"
                                                                : "Run " + n);
        auto* opt = sc->add_option("id", rem.id, "Run id");
        if (std::string(name) != "status" && std::string(name) != "show") opt->required();
        if (std::string(name) == "points") {
            sc->add_flag("--csv", k.csv_flag, "CSV (the only format)");
            sc->add_flag("--with-metadata", rem.with_metadata,
                         "The run's record and each column's meaning as # lines before the header (else: GET .../points.csv-metadata.json)");
            sc->add_flag("--bom", rem.bom, "A UTF-8 byte order mark first (for Excel)");
        }
        k.named(sc, std::string("sweep ") + name);
    }
}

void add_lists_and_devices(Cli& k) {
    auto& app = k.app;
    auto& rem = k.rem;
    auto* sweep = app.get_subcommand("sweep");
    auto* sweep_list = sweep->add_subcommand("list", "Runs, newest first, with their devices and verdicts");
    k.named(sweep_list, "sweep list");
    sweep_list->add_option("--lot", rem.lot, "Only runs of this lot");
    sweep_list->add_option("--device", rem.device, "Only runs with this device");
    sweep_list->add_option("--part", rem.part_number, "Only runs of this part number");
    sweep_list->add_option("--station", rem.station, "Only runs of this station");
    sweep_list->add_option("--state", rem.state, "Only runs in this state")
        ->check(CLI::IsMember({"running", "interrupted", "failed", "aborted", "completed"}));
    k.since_until(sweep_list);
    sweep_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
    sweep_list->add_option("--before", rem.before, "Runs older than this run id (the next page)");
    auto* prompt = app.add_subcommand("prompt", "The operator prompt of a manual fixture");
    prompt->require_subcommand(1);
    for (const auto& [name, help] : {std::pair{"show", "The prompt waiting, with the live reading"},
                                     {"done", "Take the point now (default: the prompt waiting)"},
                                     {"abort", "Give up at the prompt: the run stops, every point kept"}}) {
        auto* sc = prompt->add_subcommand(name, help);
        if (std::string(name) != "show") sc->add_option("id", rem.id, "Prompt id");
        k.named(sc, std::string("prompt ") + name);
    }
    auto* device = app.add_subcommand("device", "Devices");
    device->require_subcommand(1);
    auto* device_list = device->add_subcommand("list", "Devices by serial, with their sweeps and last verdict");
    k.named(device_list, "device list");
    device_list->add_option("--prefix", rem.prefix, "Serials that start with this");
    device_list->add_option("--after", rem.after, "Serials after this one (the next page)");
    device_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
    auto* history = device->add_subcommand("history", "Every sweep of a device, newest first: E, u(E), A, B, verdict");
    k.named(history, "device history");
    history->add_option("serial", rem.serial, "Serial")->required();
    history->add_flag("--csv", rem.csv, "The history as CSV (an export)");
    auto* vector = device->add_subcommand(
        "vector", "The misalignment vector (E_x, E_y), magnitude and direction, from the device's reversal pairs at 0/180 and 90/270 deg");
    k.named(vector, "device vector");
    vector->add_option("serial", rem.serial, "Serial")->required();
    auto* cert = app.add_subcommand("certificate", "A device's certificate (HTML that prints on A4, or PDF): record, "
                                                   "instruments, every estimate with U = k u, verdict and rule, the fit");
    k.named(cert, "certificate");
    cert->add_option("serial", rem.serial, "Serial")->required();
    cert->add_option("-o,--output", rem.output, "Output file")->required();
    cert->add_option("--sweep", rem.id, "This sweep of the device (default its latest completed one)")->check(CLI::PositiveNumber);
    cert->add_flag("--pdf", rem.pdf, "Print it to PDF through headless Chromium (Debian chromium)");
}

void add_db(Cli& k) {
    auto& app = k.app;
    auto& dba = k.dba;
    auto* db_cmd = app.add_subcommand("db", "The station's SQLite database, on this machine: backup and integrity check");
    db_cmd->require_subcommand(1);
    auto* db_backup = db_cmd->add_subcommand(
        "backup", "A consistent copy while tiltbenchd runs (SQLite's online backup), checked, then renamed into place");
    db_backup->add_option("file", dba.output, "The copy")->required();
    db_backup->add_option("--database", dba.database, "The database")->capture_default_str();
    db_backup->add_flag("--force", dba.force, "Replace FILE if it exists");
    auto* db_check = db_cmd->add_subcommand("check", "SQLite's full integrity check, read-only; exit 1 if damaged, with what to do");
    db_check->add_option("--database", dba.database, "The database")->capture_default_str();
    auto* db_verify = db_cmd->add_subcommand("verify", "Walk the records' hash chain, read-only: exit 0 intact, 1 the first link, "
                                                       "changed row, gone row or row in no link, named by table and key");
    db_verify->add_option("--database", dba.database, "The database")->capture_default_str();
    db_verify->add_option("--url", k.rem.url, "Ask a service instead (GET /api/v1/verify): a station's, or the lab's for every station's copy");
    db_verify->add_option("--token-file", k.rem.token_file, "The service's API token file (with --url)");
    k.db_backup = db_backup;
    k.db_check = db_check;
    k.db_verify = db_verify;
}

void add_lot_part(Cli& k) {
    auto& app = k.app;
    auto& rem = k.rem;
    auto* lot = app.add_subcommand("lot", "Lots");
    k.lot_cmd = lot;
    lot->require_subcommand(1);
    auto* lot_list = lot->add_subcommand("list", "Lots, latest activity first: part, time span, devices, yield");
    k.named(lot_list, "lot list");
    lot_list->add_option("--part", rem.part_number, "Only lots of this part number");
    k.since_until(lot_list);
    lot_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
    lot_list->add_option("--offset", rem.offset, "Skip this many (the next page)");
    auto* lot_show = lot->add_subcommand("show", "A lot against its spec (yield, Cpk, failures), statistics per estimator, "
                                                 "robust outliers, retests");
    k.named(lot_show, "lot show");
    lot_show->add_option("lot", rem.lot, "Lot")->required();
    k.since_until(lot_show);
    auto* lot_export = lot->add_subcommand("export", "A lot as CSV (or --json): one row per device, its latest sweep");
    k.named(lot_export, "lot export");
    lot_export->add_option("lot", rem.lot, "Lot")->required();
    lot_export->add_option("--estimator", rem.estimator, "Whose E (default: the one the verdicts judged by)");
    lot_export->add_flag("--with-metadata", rem.with_metadata,
                         "The lot, its release and each column's meaning as # lines before the header (else: GET .../devices.csv-metadata.json)");
    lot_export->add_flag("--bom", rem.bom, "A UTF-8 byte order mark first (for Excel)");
    auto* part = app.add_subcommand("part", "Part numbers");
    part->require_subcommand(1);
    auto* part_trend = part->add_subcommand("trend", "A part's lots in time order: mean, sd, yield, Cpk (a control chart)");
    k.named(part_trend, "part trend");
    part_trend->add_option("part", rem.part_number, "Part number")->required();
    k.since_until(part_trend);
}

void add_campaign(Cli& k) {
    auto& app = k.app;
    auto& rem = k.rem;
    auto* campaign = app.add_subcommand("campaign", "Campaigns: the same devices swept at several orientations in turn, "
                                                    "remounted between runs (reversal pairs, the misalignment vector)");
    campaign->require_subcommand(1);
    auto* campaign_start = campaign->add_subcommand("start", "Start a campaign; the operator is prompted to remount the "
                                                             "devices between its runs");
    k.named(campaign_start, "campaign start");
    campaign_start->add_option("--device", rem.devices, "Device: SLOT=SERIAL (G=SN7, repeat), or serials alone in DUT slot order")->required();
    campaign_start->add_option("--lot", rem.lot, "Lot")->required();
    campaign_start->add_option("--part", rem.part_number, "Part number (its spec limit gives the verdicts)")->required();
    campaign_start->add_option("--orientations", rem.orientations, "Orientations in sweep order, deg: 0,90,180,270 "
                                                                   "(reversal pairs: each with the one 180 away)")
        ->delimiter(',')
        ->required();
    campaign_start->add_option("--profile", rem.profile, "Sweep profile (default: the config's)");
    campaign_start->add_option("--operator", rem.operator_name, "Operator name");
    campaign_start->add_option("--customer", rem.customer, "The customer the devices are measured for");
    campaign_start->add_option("--received", rem.received_date, "The date the devices were received, YYYY-MM-DD");
    campaign_start->add_option("--condition", rem.item_condition, "The devices' condition on receipt");
    campaign_start->add_flag("--no-verdict", rem.no_verdict, "A part with no spec limit, without verdicts");
    campaign_start->add_option("--calibration-override", rem.calibration_override,
                               "Go ahead although an instrument's calibration is overdue (recorded)");
    campaign_start->add_flag("--follow", rem.follow, "Follow it to the end (default on a terminal): each run, the remount "
                                                     "prompts (Enter answers done), then each device's result");
    campaign_start->add_flag("--no-follow", k.campaign_no_follow, "Return once started");
    for (const auto& [name, help] : {std::pair{"show", "A campaign: its runs, the prompt waiting, each device's reversals and vector"},
                                     {"follow", "Follow a campaign to its end"},
                                     {"resume", "Continue a campaign a stop cut off"},
                                     {"abort", "End a campaign (its run in progress aborted, every point kept)"}}) {
        auto* sc = campaign->add_subcommand(name, help);
        sc->add_option("id", rem.id, "Campaign id")->required();
        k.named(sc, std::string("campaign ") + name);
    }
    auto* campaign_list = campaign->add_subcommand("list", "Campaigns, newest first");
    k.named(campaign_list, "campaign list");
    campaign_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
}

void add_determination_audit(Cli& k) {
    auto& app = k.app;
    auto& rem = k.rem;
    auto* determination = app.add_subcommand("determination", "Determinations: each judgement of a device (its plan, sweeps, "
                                                               "quantity with u and U, rule and state), and an engineer's review");
    determination->require_subcommand(1);
    auto* det_list = determination->add_subcommand("list", "A device's determinations, newest first");
    k.named(det_list, "determination list");
    det_list->add_option("serial", rem.serial, "Device serial")->required();
    auto* det_show = determination->add_subcommand("show", "One determination, and the one that supersedes it");
    k.named(det_show, "determination show");
    det_show->add_option("id", rem.id, "Determination id")->required()->check(CLI::PositiveNumber);
    auto* det_review = determination->add_subcommand("review", "Answer a determination in review: --accept or --reject "
                                                               "(with --note, why), audited; a new determination decides it");
    k.named(det_review, "determination review");
    det_review->add_option("id", rem.id, "Determination id (its state is review)")->required()->check(CLI::PositiveNumber);
    auto* accept_flag = det_review->add_flag_callback("--accept", [&] { rem.decision = "accept"; },
                                                      "Accept the value as measured: the part's rule judges it");
    auto* reject_flag = det_review->add_flag_callback("--reject", [&] { rem.decision = "reject"; },
                                                      "Reject the measurement (a mis-mount): no verdict, measure the device again");
    accept_flag->excludes(reject_flag);
    det_review->add_option("--note", rem.note, "What the engineer found (needed to reject)");
    for (auto [parent, what] : {std::pair{determination, "determination"}, std::pair{k.lot_cmd, "lot"}}) {
        auto* sign = parent->add_subcommand("sign", std::string("Sign a ") + (parent == determination ? "decided determination" : "lot's release") +
                                                        " (an engineer): your password again, a meaning, a comment; the "
                                                        "signature keeps the SHA-256 of the record as signed");
        k.named(sign, std::string(what) + " sign");
        if (parent == determination) sign->add_option("id", rem.id, "Determination id")->required()->check(CLI::PositiveNumber);
        else sign->add_option("lot", rem.lot, "Lot")->required();
        sign->add_option("--meaning", rem.meaning, "reviewed, approved or rejected")->required()->check(CLI::IsMember({"reviewed", "approved", "rejected"}));
        sign->add_option("--comment", rem.note, "Why (needed to reject)");
        sign->add_flag("--password-stdin", rem.password_stdin, "Read your password from stdin's first line");
    }
    auto* audit = app.add_subcommand("audit", "The audit trail: every state-changing request, newest first");
    k.named(audit, "audit");
    k.since_until(audit);
    audit->add_option("--run", rem.run, "Only entries of this run");
    audit->add_option("--limit", rem.limit, "At most this many (1-1000, default 100)")->check(CLI::Range(1, 1000));
    audit->add_option("--before", rem.before, "Entries older than this id (the next page)");
}

void add_user(Cli& k) {
    auto& rem = k.rem;
    auto* user = k.app.add_subcommand("user", "People: users with a role (operator, engineer, admin), passwords, PINs, API tokens "
                                              "(an admin's token, or the token file, for all but whoami and a user's own)");
    user->require_subcommand(1);
    k.named(user->add_subcommand("list", "The users: role, PIN, disabled, locked, last sign-in"), "user list");
    k.named(user->add_subcommand("whoami", "Who the token given is"), "user whoami");
    auto* add = user->add_subcommand("add", "Add a user; the password is asked on the terminal (twice), or read from stdin");
    add->add_option("name", rem.user_name, "The user's name")->required();
    add->add_option("--role", rem.role, "operator, engineer or admin")->required()->check(CLI::IsMember({"operator", "engineer", "admin"}));
    add->add_option("--full-name", rem.full_name, "The printed name of their signatures (default: the name)");
    auto* passwd = user->add_subcommand("passwd", "Set a user's password (or with --pin only the bench PIN); lifts a lockout");
    passwd->add_option("name", rem.user_name, "The user's name")->required();
    for (auto* sc : {add, passwd}) {
        sc->add_flag("--password-stdin", rem.password_stdin, "Read the password from stdin's first line (and the PIN from the next)");
        sc->add_flag("--pin", rem.with_pin, "Also set a bench PIN (4 to 8 digits: a sign-in at the bench with operator privileges)");
        k.named(sc, sc == add ? "user add" : "user passwd");
    }
    for (const auto& [name, help] : {std::pair{"disable", "Disable a user: their sign-ins and tokens are refused (never deleted)"},
                                     {"enable", "Enable a user again, and lift a lockout"}}) {
        auto* sc = user->add_subcommand(name, help);
        sc->add_option("name", rem.user_name, "The user's name")->required();
        k.named(sc, std::string("user ") + name);
    }
    auto* token = user->add_subcommand("token", "A new API token of a user for scripts, printed once on stdout (kept as its SHA-256)");
    token->add_option("name", rem.user_name, "The user's name")->required();
    token->add_option("--label", rem.label, "What the token is for (a script's name)");
    k.named(token, "user token");

}

void add_config(Cli& k) {
    auto& rem = k.rem;
    auto* config = k.app.add_subcommand("config", "The station's config as it runs, and changes to it through tiltbenchd "
                                                  "(kept beside its database, applied by a reload between runs)");
    config->require_subcommand(1);
    k.named(config->add_subcommand("show", "The changes made through the API, and the file they are kept in (engineer)"), "config show");
    auto* set = config->add_subcommand("set", "Change a part's limit or a profile (engineer), an instrument, the laboratory or top-level settings (admin): "
                                              "the JSON block from --file, checked with the whole config first");
    set->add_option("what", rem.config_kind, "part, profile, instrument, laboratory or station (top-level settings)")
        ->required()
        ->check(CLI::IsMember({"part", "profile", "instrument", "laboratory", "station"}));
    set->add_option("key", rem.config_key, "The part number, profile name, or instrument (inclinometer, fixture)");
    set->add_option("--file", rem.config_file, "The block as JSON (- : standard input)")->required();
    k.named(set, "config set");
}

void add_publish(Cli& k) {
    auto& rem = k.rem;
    auto* pub = k.app.add_subcommand("publish", "The station's events handed to the factory (config \"publish\": webhooks, MQTT): "
                                                "each publisher's backlog and errors, its dead letters, sending them again");
    pub->require_subcommand(1);
    k.named(pub->add_subcommand("status", "Each publisher: target, connected, events waiting and the oldest's age, delivered, "
                                          "dead letters, last error and last success"),
            "publish status");
    auto* dead = pub->add_subcommand("dead-letters", "The events a publisher's receiver refused past dead_letter_after_s, set aside (never dropped)");
    dead->add_option("name", rem.publisher, "The publisher's name (a webhook's, or the MQTT broker's: \"mqtt\")")->required();
    k.named(dead, "publish dead-letters");
    auto* retry = pub->add_subcommand("retry", "Send a publisher's dead letters again and end its wait to retry (engineer)");
    retry->add_option("name", rem.publisher, "The publisher's name")->required();
    k.named(retry, "publish retry");
}

// The command asked for: an offline one here, else its row of the table to cmd_remote.
int dispatch(Cli& k) {
    if (*k.analyze) {
        if (const auto problem = tiltbench::est::check_options(k.an.request.suite.derivative); !problem.empty()) {
            std::cerr << "tiltbench analyze: " << problem << "\n";
            return daemon::kExitUsage;
        }
        return daemon::cmd_analyze(k.an, std::cout, std::cerr);
    }
    if (*k.stackup) return daemon::cmd_stackup(k.st, std::cout, std::cerr);
    if (*k.db_backup) return daemon::cmd_db_backup(k.dba, std::cout, std::cerr);
    if (*k.db_check) return daemon::cmd_db_check(k.dba, std::cout, std::cerr);
    if (*k.db_verify && k.db_verify->count("--url")) {
        k.rem.command = "db verify";
        return daemon::cmd_remote(k.rem, std::cout, std::cerr);
    }
    if (*k.db_verify) return daemon::cmd_db_verify(k.dba, std::cout, std::cerr);
    if (*k.plot_cmd) {
        if (k.pl.png && (k.pl.output.empty() || k.pl.output == "-")) {
            std::cerr << "tiltbench plot: --png needs -o FILE.png\n";
            return daemon::kExitUsage;
        }
        if (const auto problem = daemon::plot_output_problem(k.pl); !problem.empty()) {
            std::cerr << "tiltbench plot: " << problem << "\n";
            return daemon::kExitUsage;
        }
        return daemon::cmd_plot(k.pl, std::cout, std::cerr);
    }
    if (*k.plan_cmd)
        return k.plan_from_station ? daemon::cmd_plan_from_station(k.plan, k.rem, std::cout, std::cerr)
                                   : daemon::cmd_plan(k.plan, std::cout, std::cerr);
    if (*k.simulate) return daemon::cmd_simulate(k.sim, std::cout, std::cerr);
    auto& rem = k.rem;
    for (const auto& [sc, name] : k.remote)
        if (*sc) rem.command = name;
    if (rem.command.empty()) return daemon::kExitUsage;
    rem.tty = isatty(STDOUT_FILENO);
    rem.interactive = isatty(STDIN_FILENO);
    if (rem.command == "sweep start") rem.follow = !k.no_follow && (rem.follow || rem.tty);
    if (rem.command == "campaign start") rem.follow = !k.campaign_no_follow && (rem.follow || rem.tty);
    if (rem.command == "determination review" && rem.decision.empty()) {
        std::cerr << "tiltbench determination review: give --accept or --reject\n";
        return daemon::kExitUsage;
    }
    return daemon::cmd_remote(rem, std::cout, std::cerr);
}

}  // namespace

int main(int argc, char** argv) {
    Cli k;
    auto& app = k.app;
    app.set_version_flag("--version", std::string("tiltbench ") + software_version() + " (" + git_commit() + ")");
    app.require_subcommand(1);
    app.fallthrough();  // --config also after the command's name
    app.add_option("--config", k.config_path,
                   "The station config whose \"api\" --url and --token-file default to (default: $TILTBENCH_CONFIG, else "
                   "/etc/tiltbench/tiltbench.json, else the embedded one, as tiltbenchd chooses)");
    app.footer("Examples:\n"
               "  tiltbench sweep start --device MA6 --device MA7 --lot L2015-06 --part MA-100   start and follow a sweep\n"
               "  tiltbench prompt done                       take the point now (manual fixture)\n"
               "  tiltbench lot show L2015-06                 yield, Cpk and failures against the spec, outliers\n"
               "  tiltbench sweep list --lot L2015-06         the runs of a lot, newest first\n"
               "  tiltbench analyze sweep.csv --column all    every estimator on a CSV file, offline\n"
               "`tiltbench COMMAND --help` explains a command and its exit codes.");

    add_analyze(k);
    add_plot(k);
    add_stackup_simulate(k);
    add_plan(k);
    add_station_sweep(k);
    add_lists_and_devices(k);
    add_db(k);
    add_lot_part(k);
    add_campaign(k);
    add_determination_audit(k);
    add_user(k);
    add_config(k);
    add_publish(k);

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        const int code = app.exit(e);
        return code == 0 ? daemon::kExitOk : daemon::kExitUsage;
    }
    // Whatever a command throws ends it with exit 1 and one line, never an
    // abort (exit 134): out of memory on a file too large, or a bug.
    try {
        if (k.needs_service() && !remote_defaults(k, std::cerr)) return daemon::kExitUsage;
        return dispatch(k);
    } catch (const std::bad_alloc&) {
        std::cerr << "tiltbench: out of memory (the input is too large for this machine's memory)\n";
    } catch (const std::exception& e) {
        std::cerr << "tiltbench: " << e.what() << "\n";
    }
    return daemon::kExitBadInput;
}
