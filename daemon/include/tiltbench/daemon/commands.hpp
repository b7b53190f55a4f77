// The `tiltbench` commands, callable in-process (tests) and from main().
// Each returns the process exit code: 0 done, 1 bad input, 2 usage.
#pragma once

#include <iosfwd>
#include <string>

#include <cstdint>

#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/estimators/model.hpp"

namespace tiltbench::daemon {

inline constexpr int kExitOk = 0;
inline constexpr int kExitBadInput = 1;
inline constexpr int kExitUsage = 2;

struct AnalyzeArgs {
    std::string file;
    bool json = false;
    AnalyzeRequest request;  // request.source is set from file
};
int cmd_analyze(AnalyzeArgs args, std::ostream& out, std::ostream& err);

// tiltbench plot: one of the paper's figures of a sweep CSV file, as SVG (or
// PNG through rsvg-convert, Debian's librsvg2-bin, when it is installed).
struct PlotArgs {
    std::string file, kind = "fit", column = "output_v", output;
    bool png = false;
    AnalyzeRequest request;  // nominal phase, derivative window
};
int cmd_plot(PlotArgs args, std::ostream& out, std::ostream& err);

struct StackupArgs {
    std::string file;
    bool json = false;
};
int cmd_stackup(const StackupArgs& args, std::ostream& out, std::ostream& err);

// A simulated sweep of one channel from the sensor model, as CSV.
struct SimulateArgs {
    est::SensorModel model{2.5, 0.1, 0.0, 0.0, 0.0, 0.0};  // mid-rail offset of a 5 V part
    double from_deg = -110.0, to_deg = 90.0, step_deg = 1.0;
    double noise_v = 0.002;   // per sample
    int samples = 1;          // averaged per point; > 1 adds output_v_std and output_v_n
    std::uint64_t seed = 1;
};
int cmd_simulate(const SimulateArgs& args, std::ostream& out, std::ostream& err);

// The shortest sweep whose sine_fit u(E) meets a target (est::plan_sweep),
// printed, or written as a station-config profile.
struct PlanArgs {
    double target_u_deg = 0.1, noise_v = 0.002, sensitivity_v_per_g = 0.1;
    std::string range = "-110..90";
    double point_s = 3.0, sample_s = 0.02;
    int max_samples = 1024;
    std::string write_profile;  // file to write the profile JSON to ('' none)
    std::string name = "planned";
    bool json = false;
};
int cmd_plan(const PlanArgs& args, std::ostream& out, std::ostream& err);

// The whole file as text ("-": standard input), or an error naming it
// ("cannot read X: reason").
// tiltbench db backup FILE / db check: on the station's SQLite file itself
// (no daemon; it may be running: the backup is SQLite's online one).
struct DbArgs {
    std::string database = "/var/lib/tiltbench/tiltbench.db";
    std::string output;  // backup: the copy
    bool force = false;  // backup: replace an existing file
};
int cmd_db_backup(const DbArgs& args, std::ostream& out, std::ostream& err);
// The full integrity check, read-only; what to do when it fails (tiltbenchd --check-db too).
int cmd_db_check(const DbArgs& args, std::ostream& out, std::ostream& err);

struct FileText {
    bool ok = false;
    std::string text;
    std::string error;
};
FileText read_text_file(const std::string& path);

}  // namespace tiltbench::daemon
