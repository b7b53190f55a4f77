
#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <ostream>
#include <random>
#include <sstream>

#include "tiltbench/config/stackup.hpp"
#include "tiltbench/daemon/commands.hpp"
#include "spawn.hpp"
#include <cstdlib>
#include "tiltbench/core/file_text.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/plan.hpp"
#include "tiltbench/plots/plot.hpp"


namespace tiltbench::daemon {

int cmd_analyze(AnalyzeArgs args, std::ostream& out, std::ostream& err) {
    const auto file = core::read_text_file(args.file);
    if (!file.ok) {
        err << "tiltbench analyze: " << file.error << "\n";
        return kExitBadInput;
    }
    args.request.source = args.file;
    const auto outcome = analyze_csv(file.text, args.request);
    if (!outcome.report) {
        err << "tiltbench analyze: " << outcome.error << "\n";
        return kExitBadInput;
    }
    if (args.json)
        out << json_text(report_json(*outcome.report), 2) << "\n";
    else
        out << report_text(*outcome.report);
    return kExitOk;
}

std::string plot_output_problem(const PlotArgs& args) {
    std::string ext = std::filesystem::path(args.output).extension().string();
    for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (args.png && ext == ".svg")
        return "--png writes a PNG, but -o " + args.output + " names an SVG file: give -o FILE.png, or leave out --png";
    if (!args.png && ext == ".png")
        return "-o " + args.output + " names a PNG file, but the figure is SVG without --png: add --png, or give -o FILE.svg";
    return {};
}

int cmd_plot(PlotArgs args, std::ostream& out, std::ostream& err) {
    const auto kind = plot::kind_from(args.kind);
    if (!kind) {
        err << "tiltbench plot: --kind " << args.kind << " is not one of fit, residuals, derivative, reciprocal\n";
        return kExitUsage;
    }
    const auto file = core::read_text_file(args.file);
    if (!file.ok) {
        err << "tiltbench plot: " << file.error << "\n";
        return kExitBadInput;
    }
    args.request.source = args.file;
    if (!args.column.empty()) args.request.columns = {args.column};
    const auto outcome = analyze_csv(file.text, args.request);
    if (!outcome.report) {
        err << "tiltbench plot: " << outcome.error << "\n";
        return kExitBadInput;
    }
    const auto& ch = outcome.report->channels.front();
    const auto svg = plot::render_svg(plot::sweep_figure(*kind, ch.sweep, ch.analysis, args.file + " " + ch.column,
                                                         args.request.suite));
    const std::string svg_path = args.png ? args.output + ".svg" : args.output;
    if (!args.png && (args.output.empty() || args.output == "-")) {
        out << svg;
        return kExitOk;
    }
    {
        std::ofstream f(svg_path, std::ios::binary);
        f << svg;
        if (!f.flush()) {
            err << "tiltbench plot: cannot write " << svg_path << ": " << std::strerror(errno) << "\n";
            return kExitBadInput;
        }
    }
    if (!args.png) {
        out << "wrote " << svg_path << " (" << svg.size() << " bytes)\n";
        return kExitOk;
    }
    // PNG: librsvg's rsvg-convert (Debian librsvg2-bin), where it is installed; no shell between.
    std::string why;
    if (run_program({"rsvg-convert", "--format=png", "--output", args.output, svg_path}, why) != 0) {
        err << "tiltbench plot: --png renders through rsvg-convert (apt-get install librsvg2-bin), which failed: " << why
            << "; the SVG is in " << svg_path << "\n";
        return kExitBadInput;
    }
    std::remove(svg_path.c_str());
    out << "wrote " << args.output << " (PNG by rsvg-convert)\n";
    return kExitOk;
}

int cmd_stackup(const StackupArgs& args, std::ostream& out, std::ostream& err) {
    const auto file = core::read_text_file(args.file);
    if (!file.ok) {
        err << "tiltbench stackup: " << file.error << "\n";
        return kExitBadInput;
    }
    const auto parsed = config::parse_stackup(file.text);
    if (!parsed.ok()) {
        for (const auto& e : parsed.errors) err << "tiltbench stackup: " << args.file << ": " << e << "\n";
        return kExitBadInput;
    }
    const auto s = est::stackup(parsed.layers);
    if (args.json) {
        nlohmann::json layers = nlohmann::json::array();
        for (const auto& r : s.rows)
            layers.push_back({{"name", r.name},
                              {"thickness_difference_um", r.thickness_difference_um},
                              {"tilt_deg", r.tilt_deg}});
        out << json_text(nlohmann::json{{"file", args.file},
                              {"layers", layers},
                              {"worst_case_deg", s.worst_case_deg},
                              {"rss_deg", s.rss_deg},
                              {"most_likely_deg", s.most_likely_deg},
                              {"largest_layer", s.largest_layer},
                              {"largest_reversed_deg", s.largest_reversed_deg},
                              {"smallest_layer", s.smallest_layer},
                              {"smallest_reversed_deg", s.smallest_reversed_deg}}, 2)
            << "\n";
        return kExitOk;
    }
    char buf[256];
    std::snprintf(buf, sizeof buf, "%-20s %14s %12s\n", "layer", "diff (um)", "angle (deg)");
    out << buf;
    for (const auto& r : s.rows) {
        std::snprintf(buf, sizeof buf, "%-20s %14.4f %12.4f\n", r.name.c_str(), r.thickness_difference_um,
                      r.tilt_deg);
        out << buf;
    }
    std::snprintf(buf, sizeof buf,
                  "%-20s %27.4f\n%-20s %27.4f\n%-20s %27.4f  (%s reversed %.4f, %s reversed %.4f)\n",
                  "maximum total", s.worst_case_deg, "root sum square", s.rss_deg, "most likely",
                  s.most_likely_deg, s.largest_layer.c_str(), s.largest_reversed_deg, s.smallest_layer.c_str(),
                  s.smallest_reversed_deg);
    out << buf;
    return kExitOk;
}

int cmd_plan(const PlanArgs& a, std::ostream& out, std::ostream& err) {
    est::PlanRequest r;
    r.target_u_deg = a.target_u_deg;
    r.noise_v = a.noise_v;
    r.sensitivity_v_per_g = a.sensitivity_v_per_g;
    r.point_fixed_s = a.point_s;
    r.sample_s = a.sample_s;
    r.max_samples = a.max_samples;
    const auto dots = a.range.find("..");
    char* end = nullptr;
    bool ok = dots != std::string::npos;
    if (ok) {
        const std::string lo = a.range.substr(0, dots), hi = a.range.substr(dots + 2);
        r.from_deg = std::strtod(lo.c_str(), &end);
        ok = !lo.empty() && *end == '\0';
        r.to_deg = std::strtod(hi.c_str(), &end);
        ok = ok && !hi.empty() && *end == '\0';
    }
    if (!ok) {
        err << "tiltbench plan: --range '" << a.range << "' is not FROM..TO in degrees (e.g. -110..90)\n";
        return kExitUsage;
    }
    const auto plan = est::plan_sweep(r);
    if (!plan.error.empty()) {
        err << "tiltbench plan: " << plan.error << "\n";
        return kExitUsage;
    }
    if (!plan.best) {
        err << "tiltbench plan: no sweep over " << a.range << " deg with up to " << a.max_samples
            << " samples a point reaches u(E) <= " << a.target_u_deg << " deg at " << a.noise_v
            << " V noise: raise --max-samples, widen --range, or relax --target-u\n";
        return kExitBadInput;
    }
    const auto& b = *plan.best;
    nlohmann::json profile = {{"name", a.name},
                              {"ranges", {{{"from_deg", r.from_deg}, {"to_deg", r.to_deg}, {"step_deg", b.step_deg}}}},
                              {"samples_per_point", b.samples_per_point}};
    if (!a.write_profile.empty()) {
        std::ofstream f(a.write_profile);
        f << json_text(profile, 2) << "\n";
        if (!f) {
            err << "tiltbench plan: cannot write " << a.write_profile << "\n";
            return kExitBadInput;
        }
    }
    if (a.json) {
        nlohmann::json cands = nlohmann::json::array();
        for (const auto& c : plan.fastest_per_step)
            cands.push_back({{"step_deg", c.step_deg}, {"points", c.points}, {"samples_per_point", c.samples_per_point},
                             {"predicted_u_deg", c.predicted_u_deg}, {"duration_s", c.duration_s}});
        nlohmann::json j{{"profile", profile},
                         {"predicted_u_deg", b.predicted_u_deg},
                         {"judged_by", b.judged_by},
                         {"duration_s", b.duration_s},
                         {"points", b.points},
                         {"k2_sensitivity_deg_per_k2", plan.design.k2_sensitivity_deg_per_k2},
                         {"nonlinearity_ratio", plan.design.nonlinearity_ratio},
                         {"candidates", cands}};
        if (plan.symmetric)
            j["symmetric"] = {{"profile", {{"name", a.name + "-symmetric"},
                                           {"ranges", {{{"from_deg", -180}, {"to_deg", 0}, {"step_deg", plan.symmetric->step_deg}}}},
                                           {"samples_per_point", plan.symmetric->samples_per_point}}},
                              {"predicted_u_deg", plan.symmetric->predicted_u_deg},
                              {"duration_s", plan.symmetric->duration_s},
                              {"points", plan.symmetric->points}};
        out << json_text(j, 2) << "\n";
        return kExitOk;
    }
    out << strformat("plan: %s deg in %g deg steps (%d points), %d samples a point: %s u(E) %.4f deg (%s), about "
                     "%.0f s (%.1f min) at %g s a point + %g s a sample\n",
                     a.range.c_str(), b.step_deg, b.points, b.samples_per_point, b.judged_by.c_str(), b.predicted_u_deg,
                     b.judged_by == "sine_fit" ? "the Cramer-Rao bound" : "its covariance", b.duration_s,
                     b.duration_s / 60, a.point_s, a.sample_s);
    if (b.judged_by != "sine_fit")
        out << strformat("  on this arc a 2nd-order nonlinearity biases sine_fit by %.1f deg per unit K2, and the bound on that "
                         "bias is %.1f times its u(E): a part judged by sine_fit is judged by harmonic_fit (docs/metrology.md, "
                         "Nonlinearity)\n",
                         plan.design.k2_sensitivity_deg_per_k2, plan.design.nonlinearity_ratio);
    if (plan.symmetric)
        out << strformat("  symmetric instead: -180..0 deg in %g deg steps (%d points), %d samples a point: sine_fit u(E) %.4f "
                         "deg, about %.0f s (%.1f min)\n",
                         plan.symmetric->step_deg, plan.symmetric->points, plan.symmetric->samples_per_point,
                         plan.symmetric->predicted_u_deg, plan.symmetric->duration_s, plan.symmetric->duration_s / 60);
    out << strformat("%10s %7s %8s %12s %12s\n", "step deg", "points", "samples", "u(E) deg", "duration s");
    for (const auto& c : plan.fastest_per_step)
        out << strformat("%10g %7d %8d %12.4f %12.0f%s\n", c.step_deg, c.points, c.samples_per_point, c.predicted_u_deg,
                         c.duration_s, c.step_deg == b.step_deg ? "  <- fastest" : "");
    if (!a.write_profile.empty()) out << "profile \"" << a.name << "\" written to " << a.write_profile << "\n";
    return kExitOk;
}

int cmd_simulate(const SimulateArgs& a, std::ostream& out, std::ostream& err) {
    constexpr double kMaxPoints = 1e6;
    if (!(a.step_deg > 0.0) || !(a.to_deg >= a.from_deg) || (a.to_deg - a.from_deg) / a.step_deg > kMaxPoints) {
        err << "tiltbench simulate: --from-deg, --to-deg and --step-deg must give 1 to 1000000 points\n";
        return kExitUsage;
    }
    if (!(a.noise_v >= 0.0) || a.samples < 1) {
        err << "tiltbench simulate: --noise-v must be >= 0 and --samples >= 1\n";
        return kExitUsage;
    }
    std::mt19937_64 rng(a.seed);
    std::normal_distribution<double> z(0.0, 1.0);
    char buf[256];
    const auto& m = a.model;
    std::snprintf(buf, sizeof buf,
                  "# tiltbench simulate: A %.6g V, B %.6g V/g, E %+.6g deg, phi0 %.6g deg, K2 %.6g /g, "
                  "noise %.6g V per sample, %d sample(s) per point, seed %llu\n",
                  m.offset_v, m.sensitivity_v_per_g, m.misalignment_deg, m.nominal_phase_deg, m.k2_per_g,
                  a.noise_v, a.samples, static_cast<unsigned long long>(a.seed));
    out << buf;
    out << (a.samples > 1 ? "angle_deg,output_v,output_v_std,output_v_n\n" : "angle_deg,output_v\n");
    const long n = std::lround((a.to_deg - a.from_deg) / a.step_deg) + 1;
    for (long i = 0; i < n; ++i) {
        const double angle = a.from_deg + static_cast<double>(i) * a.step_deg;
        const double v = est::model_output_v(m, angle);
        double sum = 0.0, sum_sq = 0.0;
        for (int k = 0; k < a.samples; ++k) {
            const double x = v + a.noise_v * z(rng);
            sum += x;
            sum_sq += x * x;
        }
        const double mean = sum / a.samples;
        if (a.samples > 1) {
            const double var = std::max(0.0, (sum_sq - a.samples * mean * mean) / (a.samples - 1));
            std::snprintf(buf, sizeof buf, "%.4f,%.7f,%.7f,%d\n", angle, mean, std::sqrt(var), a.samples);
        } else {
            std::snprintf(buf, sizeof buf, "%.4f,%.7f\n", angle, mean);
        }
        out << buf;
    }
    return kExitOk;
}

}  // namespace tiltbench::daemon
