// The real `tiltbench` binary: analyze, stackup, simulate; output, JSON
// shape, exit codes (0 analysed, 1 bad input, 2 usage) and error lines.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <random>
#include <sstream>

#include "tiltbench/config/config.hpp"

namespace fs = std::filesystem;

namespace {

struct CliRun {
    int code = -1;
    std::string out, err;
};

std::string slurp(const fs::path& p) {
    std::ifstream in(p);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

class Cli : public ::testing::Test {
protected:
    void SetUp() override {
        char tmpl[] = "/tmp/tiltbench-cli-XXXXXX";
        ASSERT_NE(mkdtemp(tmpl), nullptr);
        dir_ = tmpl;
    }
    void TearDown() override { fs::remove_all(dir_); }

    // `shell_prefix`: what the shell runs first (a ulimit).
    CliRun run(const std::string& args, const std::string& shell_prefix = "") {
        const auto out = dir_ / "stdout", err = dir_ / "stderr";
        const std::string cmd = shell_prefix + std::string(TILTBENCH_CLI) + " " + args + " >" + out.string() + " 2>" + err.string() +
                                " </dev/null";
        const int status = std::system(cmd.c_str());
        CliRun r;
        r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        r.out = slurp(out);
        r.err = slurp(err);
        return r;
    }
    std::string write(const std::string& name, const std::string& text) {
        const auto p = dir_ / name;
        std::ofstream(p) << text;
        return p.string();
    }
    static std::string example(const std::string& name) {
        return std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/" + name;
    }
    // Exit 1 and exactly one line on stderr that contains `expected`.
    void expect_bad_input(const std::string& args, const std::string& expected) {
        const auto r = run(args);
        EXPECT_EQ(r.code, 1) << args << "\n" << r.err;
        EXPECT_NE(r.err.find(expected), std::string::npos) << r.err;
        EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
        EXPECT_TRUE(r.out.empty()) << r.out;
    }
    fs::path dir_;
};

const char* kEstimators[] = {"sine_fit", "harmonic_fit", "analytical_fit", "differential", "reciprocal_differential"};

}  // namespace

TEST_F(Cli, AnalyzeExampleHumanTable) {
    const auto r = run("analyze " + example("ma6-sweep.csv"));
    ASSERT_EQ(r.code, 0) << r.err;
    for (const char* name : kEstimators) EXPECT_NE(r.out.find(name), std::string::npos) << name;
    EXPECT_NE(r.out.find("CRB u(E)"), std::string::npos);
    EXPECT_NE(r.out.find("201 points"), std::string::npos);
}

TEST_F(Cli, AnalyzeJsonHasTheDocumentedShape) {
    const auto r = run("analyze --json --bootstrap 50 " + example("ma6-sweep.csv"));
    ASSERT_EQ(r.code, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["points"], 201);
    EXPECT_NE(j["file"].get<std::string>().find("ma6-sweep.csv"), std::string::npos);
    ASSERT_EQ(j["channels"].size(), 1u);
    const auto& ch = j["channels"][0];
    EXPECT_EQ(ch["column"], "output_v");
    EXPECT_NEAR(ch["noise_v"].get<double>(), 0.002, 0.0004);
    EXPECT_NEAR(ch["crb_deg"].get<double>(), 0.218, 0.03);
    for (const char* name : kEstimators) {
        const auto& e = ch["estimators"][name];
        ASSERT_TRUE(e.is_object()) << name;
        EXPECT_TRUE(e["ok"].get<bool>()) << name << ": " << e.dump();
        EXPECT_TRUE(e["misalignment_deg"].is_number()) << name;
        EXPECT_GT(e["uncertainty_deg"].get<double>(), 0.0) << name;
    }
    const auto& sine = ch["estimators"]["sine_fit"];
    EXPECT_NEAR(sine["offset_v"].get<double>(), 2.09, 0.01);
    EXPECT_NEAR(sine["sensitivity_v_per_g"].get<double>(), 0.1, 0.002);
    EXPECT_NEAR(sine["misalignment_deg"].get<double>(), 0.42, 4 * sine["uncertainty_deg"].get<double>());
    const auto& diff = ch["estimators"]["differential"];
    ASSERT_TRUE(diff["positions"].is_array());
    EXPECT_EQ(diff["positions"][0]["near_deg"], -90.0);
}

TEST_F(Cli, EstimatorsThatCannotRunSayWhyAndTheExitIsStillZero) {
    std::string csv = "angle_deg,output_v\n";
    for (int a = 15; a <= 75; ++a) csv += std::to_string(a) + "," + std::to_string(2 + 0.1 * std::sin(a * std::numbers::pi / 180)) + "\n";
    const auto r = run("analyze --json " + write("short.csv", csv));
    ASSERT_EQ(r.code, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out);
    const auto& est = j["channels"][0]["estimators"];
    EXPECT_TRUE(est["sine_fit"]["ok"].get<bool>());
    for (const char* name : {"analytical_fit", "differential", "reciprocal_differential"}) {
        EXPECT_FALSE(est[name]["ok"].get<bool>()) << name;
        EXPECT_FALSE(est[name]["error"].get<std::string>().empty()) << name;
        EXPECT_TRUE(est[name]["misalignment_deg"].is_null()) << name;  // never a silent zero
    }
    EXPECT_NE(est["reciprocal_differential"]["error"].get<std::string>().find("does not reach"), std::string::npos);
    EXPECT_NE(est["analytical_fit"]["error"].get<std::string>().find("--sensitivity"), std::string::npos);
    // Given the sensitivity, the conventional fit runs.
    const auto with_b = run("analyze --json --sensitivity 0.1 " + write("short.csv", csv));
    EXPECT_TRUE(nlohmann::json::parse(with_b.out)["channels"][0]["estimators"]["analytical_fit"]["ok"].get<bool>());
}

TEST_F(Cli, BadInputExitsOneWithOneLineNamingFileLineAndProblem) {
    const auto ragged = write("ragged.csv", "# x\nangle_deg,output_v\n1,2\n2\n");
    expect_bad_input("analyze " + ragged, ragged + ":4: ragged row");
    const auto text = write("text.csv", "angle_deg,output_v\n1,2\n2,two\n");
    expect_bad_input("analyze " + text, text + ":3: column output_v: 'two' is not a number");
    const auto nan = write("nan.csv", "angle_deg,output_v\n1,2\nNaN,2\n");
    expect_bad_input("analyze " + nan, nan + ":3: column angle_deg: 'NaN' is not a finite number");
    const auto missing = write("missing.csv", "angle_deg,volts\n1,2\n");
    expect_bad_input("analyze " + missing, missing + ":1: no column 'output_v'");
    expect_bad_input("analyze --column ch9_v " + example("ma6-sweep.csv"), "no column 'ch9_v'");
    const auto few = write("few.csv", "angle_deg,output_v\n1,2\n2,2.1\n");
    expect_bad_input("analyze " + few, few + ": column output_v: 2 distinct angle(s), at least 5 are needed");
    const auto flat = write("flat.csv", "angle_deg,output_v\n-90,2\n-45,2\n0,2\n45,2\n90,2\n");
    expect_bad_input("analyze " + flat, "the signal is flat");
    expect_bad_input("analyze " + (dir_ / "nope.csv").string(), "cannot read " + (dir_ / "nope.csv").string() +
                                                                    ": No such file or directory");
    expect_bad_input("analyze " + dir_.string(), "it is a directory");
    const auto empty = write("empty.csv", "");
    expect_bad_input("analyze " + empty, "no header row");
}

TEST_F(Cli, UsageErrorsExitTwo) {
    EXPECT_EQ(run("").code, 2);
    EXPECT_EQ(run("analyze").code, 2);
    EXPECT_EQ(run("frobnicate").code, 2);
    EXPECT_EQ(run("analyze --bogus " + example("ma6-sweep.csv")).code, 2);
    EXPECT_EQ(run("analyze --sensitivity -0.1 " + example("ma6-sweep.csv")).code, 2);
    EXPECT_EQ(run("analyze --harmonics 4 " + example("ma6-sweep.csv")).code, 2);
    const auto wide = run("analyze --window-deg 120 " + example("ma6-sweep.csv"));
    EXPECT_EQ(wide.code, 2);
    EXPECT_NE(wide.err.find("--window-deg"), std::string::npos) << wide.err;
    const auto help = run("analyze --help");
    EXPECT_EQ(help.code, 0);
    EXPECT_NE(help.out.find("--sensitivity"), std::string::npos);
}

TEST_F(Cli, SeedMakesTheBootstrapReproducible) {
    const auto a = run("analyze --json --seed 3 --bootstrap 60 " + example("ma6-sweep.csv"));
    const auto b = run("analyze --json --seed 3 --bootstrap 60 " + example("ma6-sweep.csv"));
    const auto c = run("analyze --json --seed 4 --bootstrap 60 " + example("ma6-sweep.csv"));
    ASSERT_EQ(a.code, 0);
    EXPECT_EQ(a.out, b.out);
    const auto u = [](const CliRun& r) {
        return nlohmann::json::parse(r.out)["channels"][0]["estimators"]["differential"]["uncertainty_deg"].get<double>();
    };
    EXPECT_NE(u(a), u(c));
}

TEST_F(Cli, StackupReproducesTable2) {
    const auto r = run("stackup " + example("stackup-paper.json"));
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("0.7085"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("0.2855"), std::string::npos);
    const auto j = nlohmann::json::parse(run("stackup --json " + example("stackup-paper.json")).out);
    EXPECT_NEAR(j["worst_case_deg"].get<double>(), 0.7085, 0.5e-4);
    EXPECT_NEAR(j["most_likely_deg"].get<double>(), 0.4161, 1e-4);
    EXPECT_EQ(j["layers"].size(), 6u);
    const auto bad = write("bad.json", R"({"layers": [{"name": "x", "length_um": 0, "thickness_min_um": 1, "thickness_max_um": 2}]})");
    const auto rb = run("stackup " + bad);
    EXPECT_EQ(rb.code, 1);
    EXPECT_NE(rb.err.find("layers[0].length_um: must be > 0"), std::string::npos) << rb.err;
}

TEST_F(Cli, SimulateThenAnalyzeRecoversTheMisalignment) {
    const auto sim = run("simulate --misalignment-deg -1.5 --noise-v 0.004 --samples 16 --seed 9");
    ASSERT_EQ(sim.code, 0) << sim.err;
    EXPECT_NE(sim.out.find("angle_deg,output_v,output_v_std,output_v_n"), std::string::npos);
    const auto r = run("analyze --json " + write("sim.csv", sim.out));
    ASSERT_EQ(r.code, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out);
    const auto& s = j["channels"][0]["estimators"]["sine_fit"];
    EXPECT_NEAR(s["misalignment_deg"].get<double>(), -1.5, 4 * s["uncertainty_deg"].get<double>());
    // The std and n columns were read and judged: one noise level (the simulator's), so unweighted.
    EXPECT_FALSE(s.contains("chi2_per_dof"));
    ASSERT_EQ(j["channels"][0]["notes"].size(), 1u);
    EXPECT_NE(j["channels"][0]["notes"][0].get<std::string>().find("agree with one noise level"), std::string::npos);
    EXPECT_EQ(run("simulate --step-deg 0").code, 2);
    // The same through a pipe: `-` reads standard input.
    const std::string piped = std::string(TILTBENCH_CLI) + " simulate --misalignment-deg -1.5 --seed 9 | " +
                              TILTBENCH_CLI + " analyze - >" + (dir_ / "piped").string() + " 2>&1";
    ASSERT_EQ(std::system(piped.c_str()), 0);
    EXPECT_NE(slurp(dir_ / "piped").find("-, column output_v: 201 points"), std::string::npos) << slurp(dir_ / "piped");
}

// Regression (crash on clean data): a noiseless sweep written to the last
// digit aborted `analyze --json` (exit 134) through an unwritten note buffer.
TEST_F(Cli, NoiselessSweepAnalysesToJsonEveryTime) {
    std::string csv = "angle_deg,output_v\n";
    char line[96];
    for (int a = -110; a <= 90; ++a) {
        std::snprintf(line, sizeof line, "%d,%.17g\n", a, 2.5 + 0.1 * std::sin(a * std::numbers::pi / 180));
        csv += line;
    }
    const auto file = write("clean.csv", csv);
    for (int i = 0; i < 3; ++i) {
        const auto r = run("analyze --json --bootstrap 20 " + file);
        ASSERT_EQ(r.code, 0) << r.err;
        const auto j = nlohmann::json::parse(r.out);
        const auto& h = j["channels"][0]["estimators"]["harmonic_fit"];
        EXPECT_NEAR(h["misalignment_deg"].get<double>(), 0.0, 1e-6);
        ASSERT_EQ(h["notes"].size(), 1u) << h.dump();
    }
}

// Regression (unbounded time and memory): one row at 1e9 deg took 20 s and
// 1.7 GB; 1e20 grew without bound. Now: exit 1, the file's line named.
TEST_F(Cli, AnAngleOutsideOneTurnIsBadInputWithItsLine) {
    for (const char* bad : {"1e9", "1e20", "1e308", "-400"}) {
        std::string csv = "angle_deg,output_v\n";
        for (int a = -110; a <= 90; ++a) csv += std::to_string(a) + "," + std::to_string(2 + 0.1 * std::sin(a * std::numbers::pi / 180)) + "\n";
        csv += std::string(bad) + ",2.0\n";  // line 203
        expect_bad_input("analyze " + write("bad.csv", csv), "bad.csv:203:");
        expect_bad_input("analyze " + write("bad.csv", csv), "outside -360..+360 deg");
    }
}

// tiltbench plan: the fastest sweep meeting the target, its candidates, the
// profile it writes (which a station config takes as it is), and the errors.
TEST_F(Cli, PlanPicksTheFastestSweepAndWritesItsProfile) {
    const std::string profile = (dir_ / "planned.json").string();
    auto r = run("plan --target-u 0.1 --noise-v 0.002 --sensitivity 0.1 --point-s 3 --sample-s 0.02 --write-profile " + profile +
                 " --name fast");
    ASSERT_EQ(r.code, 0) << r.err;
    // On the paper's arc a part judged by sine_fit is judged by harmonic_fit (issue 28): the plan is for its u, says
    // why, and offers the symmetric sweep, which meets the target with sine_fit in under a quarter of the time.
    EXPECT_NE(r.out.find("plan: -110..90 deg in 10 deg steps (21 points), 512 samples a point: harmonic_fit u(E) 0.0833 deg"),
              std::string::npos)
        << r.out;
    EXPECT_NE(r.out.find("biases sine_fit by -48.0 deg per unit K2"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("symmetric instead: -180..0 deg in 10 deg steps (19 points), 16 samples a point: sine_fit u(E) 0.0906"),
              std::string::npos) << r.out;
    EXPECT_NE(r.out.find("<- fastest"), std::string::npos) << r.out;
    auto j = nlohmann::json::parse(tiltbench::config::default_station_json());
    j["profiles"].push_back(nlohmann::json::parse(slurp(profile)));
    const auto loaded = tiltbench::config::load_station(j.dump(), "with the plan");
    ASSERT_TRUE(loaded.station) << loaded.errors.front();
    ASSERT_TRUE(loaded.station->profile("fast"));
    EXPECT_EQ(loaded.station->profile("fast")->angles_deg.size(), 21u);
    EXPECT_EQ(loaded.station->profile("fast")->samples_per_point, 512);
    // Slower samples make more, shorter points the better plan.
    r = run("plan --json --target-u 0.1 --noise-v 0.002 --sensitivity 0.1 --point-s 0.1 --sample-s 0.5");
    ASSERT_EQ(r.code, 0) << r.err;
    const auto p = nlohmann::json::parse(r.out);
    EXPECT_LT(p["profile"]["samples_per_point"].get<int>(), 512);
    EXPECT_LE(p["predicted_u_deg"].get<double>(), 0.1);
    EXPECT_EQ(p["judged_by"], "harmonic_fit");
    ASSERT_TRUE(p.contains("symmetric")) << r.out;
    EXPECT_EQ(p["symmetric"]["profile"]["ranges"][0]["from_deg"], -180);
    EXPECT_LE(p["symmetric"]["predicted_u_deg"].get<double>(), 0.1);
    // Planned on the symmetric arc itself: sine_fit, nothing else to offer.
    const auto sym = nlohmann::json::parse(run("plan --json --target-u 0.1 --noise-v 0.002 --sensitivity 0.1 --range=-180..0").out);
    EXPECT_EQ(sym["judged_by"], "sine_fit");
    EXPECT_FALSE(sym.contains("symmetric"));
    EXPECT_LT(sym["nonlinearity_ratio"].get<double>(), 0.05);
    // Unreachable, and malformed.
    r = run("plan --target-u 0.001 --noise-v 0.002 --sensitivity 0.1 --max-samples 4");
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("no sweep over -110..90 deg with up to 4 samples"), std::string::npos) << r.err;
    r = run("plan --target-u 0.1 --noise-v 0.002 --sensitivity 0.1 --range 90..-110");
    EXPECT_EQ(r.code, 2);
    EXPECT_NE(r.err.find("the range must run upwards"), std::string::npos) << r.err;
    EXPECT_EQ(run("plan --target-u 0.1 --noise-v 0.002 --sensitivity 0.1 --range abc").code, 2);
    EXPECT_EQ(run("plan --target-u -1 --noise-v 0.002 --sensitivity 0.1").code, 2);
}

// tiltbench plot: each kind of a simulated sweep as SVG that xmllint
// accepts, with one mark per point; --png through rsvg-convert gives a PNG;
// a bad kind is a usage error, a bad file a one-line error.
TEST_F(Cli, PlotWritesEachFigureOfASweepFile) {
    const auto sim = run("simulate --misalignment-deg 0.42 --samples 16 --seed 4");
    ASSERT_EQ(sim.code, 0) << sim.err;
    const auto csv = write("sim.csv", sim.out);
    for (const char* kind : {"fit", "residuals", "derivative", "reciprocal"}) {
        const auto svg = (dir_ / (std::string(kind) + ".svg")).string();
        const auto r = run("plot " + csv + " --kind " + kind + " -o " + svg);
        ASSERT_EQ(r.code, 0) << kind << ": " << r.err;
        EXPECT_EQ(r.out.rfind("wrote " + svg, 0), 0u) << r.out;
        EXPECT_EQ(std::system(("xmllint --noout " + svg + " 2>" + (dir_ / "xml").string()).c_str()), 0)
            << kind << ": " << slurp(dir_ / "xml");
        const auto text = slurp(svg);
        EXPECT_NE(text.find("sim.csv output_v"), std::string::npos) << kind;
        if (std::string(kind) == "fit") {
            std::size_t circles = 0;
            for (auto p = text.find("<circle"); p != std::string::npos; p = text.find("<circle", p + 1)) ++circles;
            EXPECT_EQ(circles, 201u + 1u);  // the points and the legend's mark
        }
    }
    const auto png = (dir_ / "fit.png").string();
    auto r = run("plot " + csv + " --png -o " + png);
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(slurp(png).substr(1, 3), "PNG");
    EXPECT_FALSE(fs::exists(png + ".svg"));  // the intermediate is gone
    // Standard output by default.
    r = run("plot " + csv + " --kind derivative");
    EXPECT_EQ(r.code, 0);
    EXPECT_EQ(r.out.rfind("<svg", 0), 0u);
    EXPECT_EQ(run("plot " + csv + " --kind pie").code, 2);
    EXPECT_EQ(run("plot " + csv + " --png").code, 2);
    expect_bad_input("plot " + write("bad.csv", "angle_deg,output_v\n1,2\n"), "bad.csv");
    expect_bad_input("plot " + csv + " --column volts", "no column 'volts'");
    // The format and -o's name agree, or nothing is written.
    r = run("plot " + csv + " --png -o " + (dir_ / "x.svg").string());
    EXPECT_EQ(r.code, 2);
    EXPECT_NE(r.err.find("--png writes a PNG, but -o " + (dir_ / "x.svg").string() + " names an SVG file"), std::string::npos) << r.err;
    r = run("plot " + csv + " -o " + (dir_ / "y.PNG").string());
    EXPECT_EQ(r.code, 2);
    EXPECT_NE(r.err.find("names a PNG file, but the figure is SVG without --png"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "x.svg"));
    EXPECT_FALSE(fs::exists(dir_ / "y.PNG"));
    // A station's points CSV names its outputs by serial: with no --column, plot and analyze take the first *_v.
    std::string station_csv = "seq,target_deg,angle_deg,angle_deg_std,MA6_v,MA6_v_std,MA7_v\n";
    std::istringstream lines(sim.out);
    std::string line;
    for (int seq = 0; std::getline(lines, line);) {
        if (line.empty() || line[0] == '#' || line.rfind("angle_deg", 0) == 0) continue;
        const auto comma = line.find(',');
        const std::string angle = line.substr(0, comma), volts = line.substr(comma + 1, line.find(',', comma + 1) - comma - 1);
        station_csv += std::to_string(++seq) + "," + angle + "," + angle + ",0.01," + volts + ",0.001,2.5\n";
    }
    const auto points = write("points.csv", station_csv);
    r = run("plot " + points);
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("points.csv MA6_v"), std::string::npos);
    r = run("analyze " + points + " --json");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(r.out)["channels"][0].value("column", ""), "MA6_v") << r.out;
}

// A 2nd-order nonlinearity, offline (issue 28): on the paper's arc sine_fit carries a nonlinearity term larger
// than its u, `analyze` says a part judged by sine_fit is judged by harmonic_fit, and --json prints each estimate's
// budget rows (type A, the term) and the judging. On a symmetric arc sine_fit judges, its term small.
TEST_F(Cli, AnalyzeNamesTheNonlinearityTermAndWhichEstimateJudges) {
    const auto paper = write("k2.csv", run("simulate --k2 0.01 --noise-v 0.001 --seed 4").out);
    const auto text = run("analyze --bootstrap 20 " + paper);
    ASSERT_EQ(text.code, 0) << text.err;
    EXPECT_NE(text.out.find("a part judged by sine_fit: judged by harmonic_fit: sine_fit's nonlinearity term"),
              std::string::npos) << text.out;
    EXPECT_NE(text.out.find("nonlinearity: the 2nd harmonic (K2 = "), std::string::npos) << text.out;
    const auto r = run("analyze --json --bootstrap 20 " + paper);
    ASSERT_EQ(r.code, 0) << r.err;
    const auto ch = nlohmann::json::parse(r.out)["channels"][0];
    EXPECT_EQ(ch["judging"]["estimator"], "harmonic_fit");
    const auto& sf = ch["estimators"]["sine_fit"];
    const auto& nl = sf["nonlinearity"];
    EXPECT_NEAR(nl["k2_per_g"].get<double>(), 0.01, 3 * nl["k2_u_per_g"].get<double>());
    EXPECT_LT(nl["bias_deg"].get<double>(), -0.3);  // about -52 deg per unit K2
    const auto& terms = sf["budget"]["terms"];
    ASSERT_EQ(terms.size(), 2u) << sf["budget"].dump();
    EXPECT_EQ(terms[0]["type"], "A");
    EXPECT_DOUBLE_EQ(terms[0]["u_deg"].get<double>(), sf["uncertainty_deg"].get<double>());
    EXPECT_EQ(terms[1]["name"], "nonlinearity (2nd harmonic)");
    EXPECT_DOUBLE_EQ(terms[1]["u_deg"].get<double>(), nl["term_deg"].get<double>());
    EXPECT_NEAR(sf["budget"]["combined_u_deg"].get<double>(), std::hypot(terms[0]["u_deg"].get<double>(), terms[1]["u_deg"].get<double>()), 1e-12);
    EXPECT_FALSE(ch["estimators"]["harmonic_fit"].contains("nonlinearity"));
    EXPECT_EQ(ch["estimators"]["harmonic_fit"]["budget"]["terms"].size(), 1u);

    const auto sym = write("k2-sym.csv", run("simulate --k2 0.01 --noise-v 0.001 --seed 4 --from-deg -180 --to-deg 0").out);
    const auto s = nlohmann::json::parse(run("analyze --json --bootstrap 20 " + sym).out)["channels"][0];
    EXPECT_EQ(s["judging"]["estimator"], "sine_fit");
    EXPECT_EQ(s["judging"]["note"], "");
    EXPECT_LT(s["estimators"]["sine_fit"]["nonlinearity"]["term_deg"].get<double>(),
              0.2 * s["estimators"]["sine_fit"]["uncertainty_deg"].get<double>());
}

// The inclinometer's stated noise, offline (issue 28): a file whose angles are noisy (0.3 deg a reading against
// 0.2 mV outputs) and has no angle_deg_std is weighted by --angle-noise-deg, and says so; the differential method's
// u (at the extremum, where the slope and so the angle noise's effect vanish) is then smaller, as it should be.
TEST_F(Cli, AnalyzeWeightsByTheStatedAngleNoiseWhereTheFileHasNone) {
    std::mt19937_64 rng(7);
    std::normal_distribution<double> unit(0.0, 1.0);
    std::string csv = "angle_deg,output_v\n";
    for (int i = 0; i <= 200; ++i) {
        const double at = -110.0 + i, truth = at + 0.3 * unit(rng);
        csv += std::to_string(at) + "," +
               std::to_string(2.09 + 0.1 * std::sin((truth + 0.42) * std::numbers::pi / 180) + 0.0002 * unit(rng)) + "\n";
    }
    const auto file = write("angle-noise.csv", csv);
    const auto plain = run("analyze --json --bootstrap 100 --seed 3 " + file);
    const auto stated = run("analyze --json --bootstrap 100 --seed 3 --angle-noise-deg 0.3 " + file);
    ASSERT_EQ(plain.code, 0) << plain.err;
    ASSERT_EQ(stated.code, 0) << stated.err;
    const auto p = nlohmann::json::parse(plain.out)["channels"][0], s = nlohmann::json::parse(stated.out)["channels"][0];
    const auto notes = s["notes"].dump();
    EXPECT_NE(notes.find("the inclinometer's stated noise, 0.3 deg a reading, for 201 of 201 points"), std::string::npos)
        << notes;
    EXPECT_EQ(p["notes"].dump().find("stated noise"), std::string::npos);
    EXPECT_NE(notes.find("errors in variables"), std::string::npos) << notes;
    EXPECT_LT(s["estimators"]["differential"]["uncertainty_deg"].get<double>(),
              0.8 * p["estimators"]["differential"]["uncertainty_deg"].get<double>());
    const auto bad = run("analyze --angle-noise-deg -1 " + file);
    EXPECT_EQ(bad.code, 2) << bad.err;
    EXPECT_NE(bad.err.find("--angle-noise-deg"), std::string::npos) << bad.err;
}

// The offline half of the station's gravity check (issue 28): on a full circle `analyze` fits the inclinometer's
// scale against the DUT's sine (est::inclinometer_scale) and says whether it reads long. A sound one is consistent;
// one that reads 1 % long (0.9 deg at the flips) is not, and the text says so; a partial arc says why there is none.
TEST_F(Cli, AnalyzeOnAFullCircleChecksTheInclinometerAgainstGravity) {
    const auto circle = [&](const std::string& name, double reads_long) {
        std::mt19937_64 rng(11);
        std::normal_distribution<double> unit(0.0, 1.0);
        std::string csv = "angle_deg,output_v\n";
        for (int i = 0; i < 360; ++i) {
            const double truth = -180.0 + i + 0.5;
            csv += std::to_string(truth * (1 + reads_long)) + "," +
                   std::to_string(2.09 + 0.1 * std::sin((truth + 0.42) * std::numbers::pi / 180) + 0.0002 * unit(rng)) +
                   "\n";
        }
        return write(name, csv);
    };
    const auto sound = run("analyze --json --bootstrap 20 " + circle("sound.csv", 0.0));
    const auto long_one = run("analyze --json --bootstrap 20 " + circle("long.csv", 0.01));
    const auto long_text = run("analyze --bootstrap 20 " + circle("long2.csv", 0.01));
    ASSERT_EQ(sound.code, 0) << sound.err;
    ASSERT_EQ(long_one.code, 0) << long_one.err;
    const auto s = nlohmann::json::parse(sound.out)["channels"][0]["inclinometer_scale"];
    const auto l = nlohmann::json::parse(long_one.out)["channels"][0]["inclinometer_scale"];
    ASSERT_TRUE(s["ok"].get<bool>()) << s.dump();
    ASSERT_TRUE(l["ok"].get<bool>()) << l.dump();
    EXPECT_TRUE(s["consistent"].get<bool>()) << s.dump();
    EXPECT_LT(std::fabs(s["scale_error"].get<double>()), 5 * s["scale_error_u"].get<double>()) << s.dump();
    EXPECT_FALSE(l["consistent"].get<bool>()) << l.dump();
    EXPECT_NEAR(l["scale_error"].get<double>(), 0.01, 5 * l["scale_error_u"].get<double>()) << l.dump();
    EXPECT_LT(l["scale_error_u"].get<double>(), 0.001) << "the check resolves a tenth of the error";
    EXPECT_NE(long_text.out.find("inclinometer against gravity: reads +1.0"), std::string::npos) << long_text.out;
    EXPECT_NE(long_text.out.find("NOT consistent with gravity"), std::string::npos) << long_text.out;
    const auto arc = run("analyze --json --bootstrap 20 " + example("ma6-sweep.csv"));
    ASSERT_EQ(arc.code, 0) << arc.err;
    const auto a = nlohmann::json::parse(arc.out)["channels"][0]["inclinometer_scale"];
    EXPECT_FALSE(a["ok"].get<bool>());
    EXPECT_NE(a["error"].get<std::string>().find("needs at least 300"), std::string::npos) << a.dump();
}

// Dense data (issue 29): a million rows analyse (the time and memory are bench/bench_analyze's), and a file that does
// not fit the memory given is exit 1 with one line, not an abort (exit 134). Under AddressSanitizer a limit on the
// address space cannot be set (its shadow maps terabytes), so that half runs in the plain build only.
TEST_F(Cli, AMillionRowsAnalyseAndOutOfMemoryIsExitOneWithOneLine) {
    const auto file = dir_ / "million.csv";
    {
        std::ofstream out(file);
        out << "angle_deg,output_v\n";
        std::mt19937_64 rng(5);
        std::normal_distribution<double> noise(0.0, 0.002);
        char line[64];
        for (int i = 0; i < 1'000'000; ++i) {
            const double a = -110.0 + 200.0 * i / 999'999.0;
            std::snprintf(line, sizeof line, "%.6f,%.7f\n", a, 2.09 + 0.1 * std::sin((a + 0.42) * std::numbers::pi / 180) + noise(rng));
            out << line;
        }
    }
    const auto ok = run("analyze --json --bootstrap 20 " + file.string());
    ASSERT_EQ(ok.code, 0) << ok.err;
    const auto j = nlohmann::json::parse(ok.out)["channels"][0];
    EXPECT_EQ(j["points"].get<int>(), 1'000'000);
    EXPECT_NEAR(j["estimators"]["sine_fit"]["misalignment_deg"].get<double>(), 0.42, 0.02);
    EXPECT_NE(j["estimators"]["differential"]["notes"].dump().find("1000000 points averaged"), std::string::npos);
#if defined(__SANITIZE_ADDRESS__)
    GTEST_SKIP() << "no address-space limit under AddressSanitizer";
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
    GTEST_SKIP() << "no address-space limit under AddressSanitizer";
#endif
#endif
    const auto starved = run("analyze " + file.string(), "ulimit -v 100000; ");
    EXPECT_EQ(starved.code, 1) << starved.err;
    EXPECT_NE(starved.err.find("tiltbench: out of memory"), std::string::npos) << starved.err;
    EXPECT_EQ(std::count(starved.err.begin(), starved.err.end(), '\n'), 1) << starved.err;
}
