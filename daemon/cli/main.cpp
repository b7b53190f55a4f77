// tiltbench: the operator's command.
#include <CLI/CLI.hpp>
#include <iostream>

#include <unistd.h>

#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/build_info.hpp"
#include "tiltbench/daemon/commands.hpp"
#include "tiltbench/daemon/remote.hpp"

using namespace tiltbench;

int main(int argc, char** argv) {
    CLI::App app{"tiltbench: input-axis misalignment of MEMS accelerometers from tilt sweeps"};
    app.set_version_flag("--version", std::string("tiltbench ") + software_version() + " (" + git_commit() + ")");
    app.require_subcommand(1);
    app.footer("Examples:\n"
               "  tiltbench sweep start --device MA6 --device MA7 --lot L2015-06 --part MA-100   start and follow a sweep\n"
               "  tiltbench prompt done                       take the point now (manual fixture)\n"
               "  tiltbench lot show L2015-06                 yield, Cpk and failures against the spec, outliers\n"
               "  tiltbench sweep list --lot L2015-06         the runs of a lot, newest first\n"
               "  tiltbench analyze sweep.csv --column all    every estimator on a CSV file, offline\n"
               "`tiltbench COMMAND --help` explains a command and its exit codes.");

    daemon::AnalyzeArgs an;
    auto& rq = an.request;
    auto* analyze = app.add_subcommand(
        "analyze", "Run every misalignment estimator on a sweep CSV file (offline: no daemon, no hardware)");
    analyze->footer(
        "CSV: '#' comment lines, a header row, a column angle_deg (inclinometer, deg) and output columns in V\n"
        "(default output_v); optional <column>_std (sample deviation, V), <column>_n (samples averaged) and\n"
        "angle_deg_std (the angle readings' deviation, deg; else --angle-noise-deg where stated).\n"
        "Exit 0 when analysed (estimators that cannot run say why), 1 for unreadable or invalid input, 2 for usage.");
    analyze->add_option("file", an.file, "Sweep CSV file, or - for standard input")->required();
    analyze->add_option("--column", rq.columns, "Output column to analyse (repeatable), or 'all' for every *_v column")
        ->default_str("output_v");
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

    daemon::PlotArgs pl;
    auto* plot_cmd = app.add_subcommand("plot", "One of the paper's figures of a sweep CSV file as SVG (offline)");
    plot_cmd->footer("Kinds: fit (points with +-1 sigma bars and the sine fit; E and u(E) in the title), residuals (of the\n"
                     "sine fit, mV), derivative (dV/dtheta with its zero crossings and slope peaks), reciprocal\n"
                     "((dV/dtheta)^-1 with its asymptotes). --png renders through rsvg-convert (Debian librsvg2-bin).");
    plot_cmd->add_option("file", pl.file, "Sweep CSV file (as for analyze), or - for standard input")->required();
    plot_cmd->add_option("--kind", pl.kind, "fit, residuals, derivative or reciprocal")
        ->check(CLI::IsMember({"fit", "residuals", "derivative", "reciprocal"}))
        ->capture_default_str();
    plot_cmd->add_option("--column", pl.column, "Output column")->capture_default_str();
    plot_cmd->add_option("-o,--output", pl.output, "Output file (default: standard output)");
    plot_cmd->add_flag("--png", pl.png, "Write PNG instead of SVG (needs -o)");
    plot_cmd->add_option("--nominal-phase-deg", pl.request.nominal_phase_deg, "The channel's nominal phase phi0, deg")
        ->check(CLI::Range(-360.0, 360.0));
    plot_cmd->add_option("--window-deg", pl.request.suite.derivative.window_deg,
                         "Savitzky-Golay window of the derivative, its full span in deg")
        ->check(CLI::Range(0.01, 90.0))
        ->capture_default_str();

    daemon::StackupArgs st;
    auto* stackup = app.add_subcommand("stackup", "Tilt stack-up of an assembly's layers (the paper's Table 2)");
    stackup->add_option("file", st.file, "Stack-up JSON file (see config/examples/stackup-paper.json)")->required();
    stackup->add_flag("--json", st.json, "Print the results as JSON");

    daemon::SimulateArgs sim;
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

    // Commands that talk to tiltbenchd.
    daemon::RemoteArgs rem;
    std::string config_file;
    {
        // Defaults from the station config: /etc/tiltbench/tiltbench.json, else the embedded one.
        auto text = daemon::read_text_file("/etc/tiltbench/tiltbench.json");
        const auto loaded = config::load_station(text.ok ? text.text : config::default_station_json(), "config");
        if (loaded.station) {
            rem.url = "http://" + loaded.station->api.listen_address + ":" + std::to_string(loaded.station->api.port);
            rem.token_file = loaded.station->api.token_file;
        }
    }
    daemon::PlanArgs plan;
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
    bool plan_from_station = false;
    plan_cmd->add_flag("--station", plan_from_station,
                       "Take the time a point from tiltbenchd's latest completed sweep (its median gap less its sampling)");
    plan_cmd->add_option("--url", rem.url, "Where tiltbenchd listens (with --station)")->capture_default_str();
    plan_cmd->add_option("--token-file", rem.token_file, "The service's API token file (with --station)");

    auto remote_options = [&](CLI::App* sc) {
        sc->add_option("--url", rem.url, "Where tiltbenchd listens")->capture_default_str();
        sc->add_option("--token-file", rem.token_file, "The service's API token file")->capture_default_str();
        sc->add_flag("--json", rem.json, "Print the daemon's JSON");
        sc->footer("Exit: 0 done, 1 refused, 2 usage, 3 daemon unreachable, 4 token refused, 5 busy, 6 version mismatch,\n"
                   "7 the followed run ended other than completed, 8 detached from a followed run that goes on.");
    };
    auto* station_cmd = app.add_subcommand("station", "The station's drivers and their state (tiltbenchd)");
    remote_options(station_cmd);
    auto* fixture_cmd = app.add_subcommand("fixture", "The fixture's zero offset from reversal pairs: current, age, history");
    remote_options(fixture_cmd);
    auto* sweep = app.add_subcommand("sweep", "Start and steer sweeps on tiltbenchd");
    sweep->require_subcommand(1);
    auto* start = sweep->add_subcommand("start", "Start a sweep of up to 8 devices, one per DUT slot");
    remote_options(start);
    start->add_option("--device", rem.devices, "Device: SLOT=SERIAL (G=SN7, repeat), or serials alone in DUT slot order")->required();
    start->add_option("--lot", rem.lot, "Lot")->required();
    start->add_option("--part", rem.part_number, "Part number (its spec limit gives the verdict)")->required();
    start->add_option("--profile", rem.profile, "Sweep profile (default: the config's)");
    start->add_option("--orientation", rem.orientation, "Orientation on the fixture, deg")->check(CLI::IsMember({0, 90, 180, 270}));
    start->add_option("--partner", rem.partner, "The run of the same devices turned 180 deg (reversal pair)");
    start->add_option("--operator", rem.operator_name, "Operator name");
    start->add_flag("--no-verdict", rem.no_verdict,
                    "Sweep a part that has no spec limit, without a verdict (the run records it)");
    start->add_option("--calibration-override", rem.calibration_override,
                      "Go ahead although an instrument's calibration is overdue; the reason is recorded on the run and "
                      "in the audit trail");
    bool no_follow = false;
    start->add_flag("--follow", rem.follow,
                    "Follow progress to the end and print the results (default on a terminal): a progress bar, the\n"
                    "operator prompts with the live reading; keys: Enter takes the point, a aborts, Ctrl-C asks");
    start->add_flag("--no-follow", no_follow, "Return once started");
    std::vector<std::pair<CLI::App*, std::string>> by_id;
    bool csv_flag = false;  // points are CSV anyway
    for (const char* name : {"status", "show", "pause", "resume", "abort", "analyse", "points", "follow"}) {
        const std::string n = name;
        auto* sc = sweep->add_subcommand(name, n == "points"    ? "Every raw point of a run as CSV"
                                               : n == "follow"  ? "Follow a running run again (after detaching), to its end"
                                               : n == "analyse" ? "Analyse again the sweeps of a run whose points are all in "
                                                                  "but whose estimates are not (a crash, a full disk)"
                                                                : "Run " + n);
        remote_options(sc);
        auto* opt = sc->add_option("id", rem.id, "Run id");
        if (std::string(name) != "status" && std::string(name) != "show") opt->required();
        if (std::string(name) == "points") sc->add_flag("--csv", csv_flag, "CSV (the only format)");
        by_id.emplace_back(sc, std::string("sweep ") + name);
    }
    // Filters shared by the lists.
    auto since_until = [&](CLI::App* sc) {
        sc->add_option("--since", rem.since, "From this UTC time on (2026-12-15, 2026-12-15T08:00)");
        sc->add_option("--until", rem.until, "Up to this UTC time, all of it (2026-12-15: the whole day)");
    };
    auto* sweep_list = sweep->add_subcommand("list", "Runs, newest first, with their devices and verdicts");
    remote_options(sweep_list);
    sweep_list->add_option("--lot", rem.lot, "Only runs of this lot");
    sweep_list->add_option("--device", rem.device, "Only runs with this device");
    sweep_list->add_option("--part", rem.part_number, "Only runs of this part number");
    sweep_list->add_option("--station", rem.station, "Only runs of this station");
    sweep_list->add_option("--state", rem.state, "Only runs in this state")
        ->check(CLI::IsMember({"running", "interrupted", "failed", "aborted", "completed"}));
    since_until(sweep_list);
    sweep_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
    sweep_list->add_option("--before", rem.before, "Runs older than this run id (the next page)");
    auto* prompt = app.add_subcommand("prompt", "The operator prompt of a manual fixture");
    prompt->require_subcommand(1);
    std::vector<std::pair<CLI::App*, std::string>> prompt_cmds;
    for (const auto& [name, help] : {std::pair{"show", "The prompt waiting, with the live reading"},
                                     {"done", "Take the point now (default: the prompt waiting)"},
                                     {"abort", "Give up at the prompt: the run stops, every point kept"}}) {
        auto* sc = prompt->add_subcommand(name, help);
        remote_options(sc);
        if (std::string(name) != "show") sc->add_option("id", rem.id, "Prompt id");
        prompt_cmds.emplace_back(sc, std::string("prompt ") + name);
    }
    auto* device = app.add_subcommand("device", "Devices");
    device->require_subcommand(1);
    auto* device_list = device->add_subcommand("list", "Devices by serial, with their sweeps and last verdict");
    remote_options(device_list);
    device_list->add_option("--prefix", rem.prefix, "Serials that start with this");
    device_list->add_option("--after", rem.after, "Serials after this one (the next page)");
    device_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
    auto* history = device->add_subcommand("history", "Every sweep of a device, newest first: E, u(E), A, B, verdict");
    remote_options(history);
    history->add_option("serial", rem.serial, "Serial")->required();
    history->add_flag("--csv", rem.csv, "The history as CSV (an export)");
    auto* vector = device->add_subcommand(
        "vector", "The misalignment vector (E_x, E_y), magnitude and direction, from the device's reversal pairs at 0/180 and 90/270 deg");
    remote_options(vector);
    vector->add_option("serial", rem.serial, "Serial")->required();
    auto* cert = app.add_subcommand("certificate", "A device's certificate (HTML that prints on A4, or PDF): record, "
                                                   "instruments, every estimate with U = k u, verdict and rule, the fit");
    remote_options(cert);
    cert->add_option("serial", rem.serial, "Serial")->required();
    cert->add_option("-o,--output", rem.output, "Output file")->required();
    cert->add_option("--sweep", rem.id, "This sweep of the device (default its latest completed one)")->check(CLI::PositiveNumber);
    cert->add_flag("--pdf", rem.pdf, "Print it to PDF through headless Chromium (Debian chromium)");
    daemon::DbArgs dba;
    auto* db_cmd = app.add_subcommand("db", "The station's SQLite database, on this machine: backup and integrity check");
    db_cmd->require_subcommand(1);
    auto* db_backup = db_cmd->add_subcommand(
        "backup", "A consistent copy while tiltbenchd runs (SQLite's online backup), checked, then renamed into place");
    db_backup->add_option("file", dba.output, "The copy")->required();
    db_backup->add_option("--database", dba.database, "The database")->capture_default_str();
    db_backup->add_flag("--force", dba.force, "Replace FILE if it exists");
    auto* db_check = db_cmd->add_subcommand("check", "SQLite's full integrity check, read-only; exit 1 if damaged, with what to do");
    db_check->add_option("--database", dba.database, "The database")->capture_default_str();
    auto* lot = app.add_subcommand("lot", "Lots");
    lot->require_subcommand(1);
    auto* lot_list = lot->add_subcommand("list", "Lots, latest activity first: part, time span, devices, yield");
    remote_options(lot_list);
    lot_list->add_option("--part", rem.part_number, "Only lots of this part number");
    since_until(lot_list);
    lot_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
    lot_list->add_option("--offset", rem.offset, "Skip this many (the next page)");
    auto* lot_show = lot->add_subcommand("show", "A lot against its spec (yield, Cpk, failures), statistics per estimator, "
                                                 "robust outliers, retests");
    remote_options(lot_show);
    lot_show->add_option("lot", rem.lot, "Lot")->required();
    since_until(lot_show);
    auto* lot_export = lot->add_subcommand("export", "A lot as CSV (or --json): one row per device, its latest sweep");
    remote_options(lot_export);
    lot_export->add_option("lot", rem.lot, "Lot")->required();
    lot_export->add_option("--estimator", rem.estimator, "Whose E (default: the one the verdicts judged by)");
    auto* part = app.add_subcommand("part", "Part numbers");
    part->require_subcommand(1);
    auto* part_trend = part->add_subcommand("trend", "A part's lots in time order: mean, sd, yield, Cpk (a control chart)");
    remote_options(part_trend);
    part_trend->add_option("part", rem.part_number, "Part number")->required();
    since_until(part_trend);
    auto* campaign = app.add_subcommand("campaign", "Campaigns: the same devices swept at several orientations in turn, "
                                                    "remounted between runs (reversal pairs, the misalignment vector)");
    campaign->require_subcommand(1);
    auto* campaign_start = campaign->add_subcommand("start", "Start a campaign; the operator is prompted to remount the "
                                                             "devices between its runs");
    remote_options(campaign_start);
    campaign_start->add_option("--device", rem.devices, "Device: SLOT=SERIAL (G=SN7, repeat), or serials alone in DUT slot order")->required();
    campaign_start->add_option("--lot", rem.lot, "Lot")->required();
    campaign_start->add_option("--part", rem.part_number, "Part number (its spec limit gives the verdicts)")->required();
    campaign_start->add_option("--orientations", rem.orientations, "Orientations in sweep order, deg: 0,90,180,270 "
                                                                   "(reversal pairs: each with the one 180 away)")
        ->delimiter(',')
        ->required();
    campaign_start->add_option("--profile", rem.profile, "Sweep profile (default: the config's)");
    campaign_start->add_option("--operator", rem.operator_name, "Operator name");
    campaign_start->add_flag("--no-verdict", rem.no_verdict, "A part with no spec limit, without verdicts");
    campaign_start->add_option("--calibration-override", rem.calibration_override,
                               "Go ahead although an instrument's calibration is overdue (recorded)");
    bool campaign_no_follow = false;
    campaign_start->add_flag("--follow", rem.follow, "Follow it to the end (default on a terminal): each run, the remount "
                                                     "prompts (Enter answers done), then each device's result");
    campaign_start->add_flag("--no-follow", campaign_no_follow, "Return once started");
    std::vector<std::pair<CLI::App*, std::string>> campaign_cmds;
    for (const auto& [name, help] : {std::pair{"show", "A campaign: its runs, the prompt waiting, each device's reversals and vector"},
                                     {"follow", "Follow a campaign to its end"},
                                     {"resume", "Continue a campaign a stop cut off"},
                                     {"abort", "End a campaign (its run in progress aborted, every point kept)"}}) {
        auto* sc = campaign->add_subcommand(name, help);
        remote_options(sc);
        sc->add_option("id", rem.id, "Campaign id")->required();
        campaign_cmds.emplace_back(sc, std::string("campaign ") + name);
    }
    auto* campaign_list = campaign->add_subcommand("list", "Campaigns, newest first");
    remote_options(campaign_list);
    campaign_list->add_option("--limit", rem.limit, "At most this many (1-1000, default 50)")->check(CLI::Range(1, 1000));
    auto* determination = app.add_subcommand("determination", "Determinations: each judgement of a device (its plan, sweeps, "
                                                               "quantity with u and U, rule and state), and an engineer's review");
    determination->require_subcommand(1);
    auto* det_list = determination->add_subcommand("list", "A device's determinations, newest first");
    remote_options(det_list);
    det_list->add_option("serial", rem.serial, "Device serial")->required();
    auto* det_show = determination->add_subcommand("show", "One determination, and the one that supersedes it");
    remote_options(det_show);
    det_show->add_option("id", rem.id, "Determination id")->required()->check(CLI::PositiveNumber);
    auto* det_review = determination->add_subcommand("review", "Answer a determination in review: --accept or --reject "
                                                               "(with --note, why), audited; a new determination decides it");
    remote_options(det_review);
    det_review->add_option("id", rem.id, "Determination id (its state is review)")->required()->check(CLI::PositiveNumber);
    auto* accept_flag = det_review->add_flag_callback("--accept", [&] { rem.decision = "accept"; },
                                                      "Accept the value as measured: the part's rule judges it");
    auto* reject_flag = det_review->add_flag_callback("--reject", [&] { rem.decision = "reject"; },
                                                      "Reject the measurement (a mis-mount): no verdict, measure the device again");
    accept_flag->excludes(reject_flag);
    det_review->add_option("--note", rem.note, "What the engineer found (needed to reject)");
    auto* audit = app.add_subcommand("audit", "The audit trail: every state-changing request, newest first");
    remote_options(audit);
    since_until(audit);
    audit->add_option("--run", rem.run, "Only entries of this run");
    audit->add_option("--limit", rem.limit, "At most this many (1-1000, default 100)")->check(CLI::Range(1, 1000));
    audit->add_option("--before", rem.before, "Entries older than this id (the next page)");

    auto dispatch = [&]() -> int {
        if (*analyze) {
            if (const auto problem = tiltbench::est::check_options(rq.suite.derivative); !problem.empty()) {
                std::cerr << "tiltbench analyze: " << problem << "\n";
                return daemon::kExitUsage;
            }
            return daemon::cmd_analyze(an, std::cout, std::cerr);
        }
        if (*stackup) return daemon::cmd_stackup(st, std::cout, std::cerr);
        if (*db_backup) return daemon::cmd_db_backup(dba, std::cout, std::cerr);
        if (*db_check) return daemon::cmd_db_check(dba, std::cout, std::cerr);
        if (*plot_cmd) {
            if (pl.png && (pl.output.empty() || pl.output == "-")) {
                std::cerr << "tiltbench plot: --png needs -o FILE.png\n";
                return daemon::kExitUsage;
            }
            return daemon::cmd_plot(pl, std::cout, std::cerr);
        }
        if (*plan_cmd)
            return plan_from_station ? daemon::cmd_plan_from_station(plan, rem, std::cout, std::cerr)
                                     : daemon::cmd_plan(plan, std::cout, std::cerr);
        if (*simulate) return daemon::cmd_simulate(sim, std::cout, std::cerr);
        if (*station_cmd) rem.command = "station";
        if (*fixture_cmd) rem.command = "fixture";
        if (*start) {
            rem.command = "sweep start";
            if (!rem.follow && !no_follow) rem.follow = isatty(STDOUT_FILENO);
            if (no_follow) rem.follow = false;
        }
        for (const auto& [sc, name] : by_id)
            if (*sc) rem.command = name;
        for (const auto& [sc, name] : prompt_cmds)
            if (*sc) rem.command = name;
        for (const auto& [sc, name] : campaign_cmds)
            if (*sc) rem.command = name;
        if (*campaign_list) rem.command = "campaign list";
        if (*campaign_start) {
            rem.command = "campaign start";
            rem.follow = !campaign_no_follow && (rem.follow || isatty(STDOUT_FILENO));
        }
        rem.tty = isatty(STDOUT_FILENO);
        rem.interactive = isatty(STDIN_FILENO);
        if (*history) rem.command = "device history";
        if (*vector) rem.command = "device vector";
        if (*cert) rem.command = "certificate";
        if (*sweep_list) rem.command = "sweep list";
        if (*device_list) rem.command = "device list";
        if (*lot_list) rem.command = "lot list";
        if (*lot_show) rem.command = "lot show";
        if (*lot_export) rem.command = "lot export";
        if (*part_trend) rem.command = "part trend";
        if (*audit) rem.command = "audit";
        if (*det_list) rem.command = "determination list";
        if (*det_show) rem.command = "determination show";
        if (*det_review) {
            if (rem.decision.empty()) {
                std::cerr << "tiltbench determination review: give --accept or --reject\n";
                return daemon::kExitUsage;
            }
            rem.command = "determination review";
        }
        if (!rem.command.empty()) return daemon::cmd_remote(rem, std::cout, std::cerr);
        return daemon::kExitUsage;
    };

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        const int code = app.exit(e);
        return code == 0 ? daemon::kExitOk : daemon::kExitUsage;
    }
    // Whatever a command throws ends it with exit 1 and one line, never an
    // abort (exit 134): out of memory on a file too large, or a bug.
    try {
        return dispatch();
    } catch (const std::bad_alloc&) {
        std::cerr << "tiltbench: out of memory (the input is too large for this machine's memory)\n";
    } catch (const std::exception& e) {
        std::cerr << "tiltbench: " << e.what() << "\n";
    }
    return daemon::kExitBadInput;
}
