// The `tiltbench` commands, callable in-process (tests) and from main().
// Each returns the process exit code: 0 done, 1 bad input, 2 usage.
#pragma once

#include <iosfwd>
#include <string>

#include <cstdint>

#include "tiltbench/daemon/analysis.hpp"
#include "tiltbench/daemon/db_commands.hpp"
#include "tiltbench/estimators/model.hpp"

namespace tiltbench::daemon {


struct AnalyzeArgs {
    std::string file;
    bool json = false;
    AnalyzeRequest request;  // request.source is set from file
};
int cmd_analyze(AnalyzeArgs args, std::ostream& out, std::ostream& err);

// tiltbench plot: one of the paper's figures of a sweep CSV file, as SVG (or
// PNG through rsvg-convert, Debian's librsvg2-bin, when it is installed).
struct PlotArgs {
    std::string file, kind = "fit", column, output;  // column "": output_v, else the first *_v
    bool png = false;
    AnalyzeRequest request;  // nominal phase, derivative window
};
int cmd_plot(PlotArgs args, std::ostream& out, std::ostream& err);
// Why -o's name contradicts the format (--png into x.svg, SVG into x.png), or "".
std::string plot_output_problem(const PlotArgs& args);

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

}  // namespace tiltbench::daemon
