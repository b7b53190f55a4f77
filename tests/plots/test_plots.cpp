// The SVG figures: well-formed (checked by xmllint, a real XML parser), one
// mark per point, the sine fit's own curve, the derivative method's own
// zero crossing, the reciprocal's pole left open; a 2001-point sweep under
// 200 KB.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include "synth.hpp"
#include "temp_dir.hpp"
#include "tiltbench/estimators/differential.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/harmonic_fit.hpp"
#include "tiltbench/db/lot_statistics.hpp"
#include "tiltbench/plots/plot.hpp"

using namespace tiltbench;

namespace {

std::size_t count(const std::string& s, const std::string& what) {
    std::size_t n = 0;
    for (auto p = s.find(what); p != std::string::npos; p = s.find(what, p + 1)) ++n;
    return n;
}

// xmllint's verdict on the text, or the reason it could not be asked.
std::string xml_problems(const std::string& svg) {
    testing_support::TempDir dir("tiltbench-plot");
    const auto path = (dir.path() / "p.svg").string();
    std::ofstream(path) << svg;
    if (std::system("command -v xmllint >/dev/null 2>&1") != 0) return "xmllint is not installed (apt-get install libxml2-utils)";
    const std::string cmd = "xmllint --noout '" + path + "' 2>&1";
    std::string out;
    if (FILE* p = popen(cmd.c_str(), "r")) {
        char buf[512];
        while (std::fgets(buf, sizeof buf, p)) out += buf;
        if (pclose(p) != 0 && out.empty()) out = "xmllint failed";
    }
    return out;
}

est::Sweep paper(double e_deg, double step_deg = 1.0, std::uint64_t seed = 3) {
    return synth::prepared(synth::synth_channel(synth::paper_sensor(e_deg), -110, 90, step_deg, 0.002, seed));
}

// A paper sweep, its analysis and sine_fit's model V = A + B sin(θ + E).
struct Analysed {
    est::Sweep sweep = paper(0.42);
    est::ChannelAnalysis analysis = est::analyze_channel(sweep);
    const est::Estimate* sine = analysis.find(est::kSineFit);
    est::SensorModel model() const {
        return {*sine->offset_v, *sine->sensitivity_v_per_g, sine->misalignment_deg, 0.0, 0.0, 0.0};
    }
};

}  // namespace

TEST(Svg, EveryPointIsOneMarkAndTextIsEscaped) {
    plot::Figure f;
    f.title = "MA<7> & \"co\"";
    f.x_label = "tilt angle (deg)";
    f.y_label = "output (V)";
    plot::Series s{"", {0, 1, 2, 3, NAN, 5}, {1, 2, 3, 4, 5, NAN}, {}, false, "#000", 0, {}};
    f.series.push_back(s);
    const auto svg = plot::render_svg(f);
    EXPECT_EQ(count(svg, "<circle"), 4u);  // the two non-finite points are left out; no legend without labels
    EXPECT_NE(svg.find("MA&lt;7&gt; &amp; &quot;co&quot;"), std::string::npos);
    EXPECT_EQ(svg.find("MA<7>"), std::string::npos);
    EXPECT_EQ(xml_problems(svg), "");
}

TEST(Svg, ANonFiniteValueBreaksALine) {
    plot::Figure f;
    f.series.push_back({"line", {0, 1, 2, NAN, 4, 5}, {0, 1, 2, NAN, 1, 0}, {}, true, "#000", 0, {}});
    const auto svg = plot::render_svg(f);
    EXPECT_EQ(count(svg, "<polyline"), 2u);
    EXPECT_EQ(xml_problems(svg), "");
}

// The fit: every point with its ±1σ, and a curve that is sine_fit's
// V = A + B sin(θ + E); the title names the device and the subtitle its E.
TEST(SweepFigures, TheFitDrawsThePointsAndTheSineFitsOwnCurve) {
    const Analysed x;
    const auto& s = x.sweep;
    const auto* sine = x.sine;
    ASSERT_TRUE(sine && sine->ok());
    const auto f = plot::sweep_figure(plot::Kind::fit, s, x.analysis, "MA6-001");
    ASSERT_EQ(f.series.size(), 2u);
    EXPECT_EQ(f.series[0].x.size(), s.size());
    EXPECT_EQ(f.series[0].y_err.size(), s.size());
    const auto m = x.model();
    const auto& curve = f.series[1];
    ASSERT_TRUE(curve.line);
    for (std::size_t i = 0; i < curve.x.size(); i += 37) EXPECT_NEAR(curve.y[i], est::model_output_v(m, curve.x[i]), 1e-12);
    EXPECT_NE(f.title.find("MA6-001"), std::string::npos);
    EXPECT_NE(f.subtitle.find(strformat("E = %+.4f deg, u(E) = %.4f deg", sine->misalignment_deg, sine->uncertainty_deg)),
              std::string::npos)
        << f.subtitle;
    const auto svg = plot::render_svg(f);
    EXPECT_EQ(count(svg, "<circle"), s.size() + 1);  // the points and the legend's mark
    EXPECT_EQ(xml_problems(svg), "");
}

// The derivative: the line is the method's own dV/dθ, and the marker sits
// where the method found the extremum, on the line's zero crossing.
TEST(SweepFigures, TheDerivativeMarksTheZeroCrossingTheMethodFound) {
    const auto s = paper(0.42);
    const auto a = est::analyze_channel(s);
    const auto* d = a.find(est::kDifferential);
    ASSERT_TRUE(d && d->ok());
    const auto f = plot::sweep_figure(plot::Kind::derivative, s, a, "MA6-001");
    ASSERT_FALSE(f.markers.empty());
    double found = NAN;
    for (const auto& p : d->positions)
        if (p.ok && p.feature == "extremum") found = p.found_deg;
    EXPECT_EQ(f.markers[0].x, found);
    const auto& line = f.series.at(0);
    bool crossed = false;
    for (std::size_t i = 1; i < line.x.size(); ++i)
        if ((line.y[i - 1] < 0) != (line.y[i] < 0)) crossed = crossed || std::fabs(line.x[i] - found) <= 1.0;
    EXPECT_TRUE(crossed) << "no zero crossing of dV/dtheta within 1 deg of " << found;
    EXPECT_EQ(xml_problems(plot::render_svg(f)), "");
}

// The reciprocal goes through a pole where dV/dθ changes sign: the line is
// broken there, the range clipped, and the method's result is in the subtitle.
TEST(SweepFigures, TheReciprocalIsBrokenAtItsPole) {
    const auto s = paper(0.42);
    const auto a = est::analyze_channel(s);
    const auto f = plot::sweep_figure(plot::Kind::reciprocal, s, a, "MA6-001");
    const auto& y = f.series.at(0).y;
    EXPECT_GE(std::count_if(y.begin(), y.end(), [](double v) { return std::isnan(v); }), 1);
    ASSERT_TRUE(f.y_max && f.y_min);
    EXPECT_NE(f.subtitle.find("reciprocal_differential"), std::string::npos);
    // Its asymptote and, either side, the two peaks whose midpoint it is, where the method found them.
    const auto* r = a.find(est::kReciprocalDifferential);
    ASSERT_TRUE(r && r->ok());
    const est::Position* found = nullptr;
    for (const auto& p : r->positions)
        if (p.ok && p.feature == "extremum" && !found) found = &p;
    ASSERT_TRUE(found);
    double neg = NAN, pos = NAN;
    for (const auto& v : found->values) {
        if (v.name == "negative_peak_deg") neg = v.value;
        if (v.name == "positive_peak_deg") pos = v.value;
    }
    ASSERT_GE(f.markers.size(), 3u);
    EXPECT_EQ(f.markers[0].x, found->found_deg);
    EXPECT_EQ(f.markers[1].x, neg);
    EXPECT_EQ(f.markers[2].x, pos);
    EXPECT_NEAR((neg + pos) / 2, found->found_deg, 1e-9);
    EXPECT_EQ(f.markers[1].label.rfind("negative peak", 0), 0u);
    const auto svg = plot::render_svg(f);
    EXPECT_GE(count(svg, "<polyline"), 2u);
    EXPECT_EQ(xml_problems(svg), "");
}

// Residuals: V − fit of every point, with the residual scatter as ±1σ when
// the sweep is not weighted; the names of the kinds round-trip.
TEST(SweepFigures, ResidualsAreThePointsLessTheFit) {
    const Analysed x;
    const auto& s = x.sweep;
    const auto f = plot::sweep_figure(plot::Kind::residuals, s, x.analysis, "MA6-001");
    const auto m = x.model();
    ASSERT_EQ(f.series.at(0).y.size(), s.size());
    for (std::size_t i = 0; i < s.size(); i += 17)
        EXPECT_NEAR(f.series[0].y[i], (s.output_v[i] - est::model_output_v(m, s.angle_deg[i])) * 1e3, 1e-9);
    EXPECT_NEAR(f.series[0].y_err.at(0), x.sine->fit->residual_sigma_v * 1e3, 1e-12);
    for (const char* k : plot::kKindNames) EXPECT_EQ(plot::kKindNames[static_cast<int>(*plot::kind_from(k))], std::string(k));
    EXPECT_FALSE(plot::kind_from("pie"));
}

// A 2001-point sweep (0.1 deg steps): every figure under 200 KB.
TEST(SweepFigures, A2001PointSweepStaysUnder200KB) {
    const auto s = paper(0.42, 0.1);
    ASSERT_EQ(s.size(), 2001u);
    const auto a = est::analyze_channel(s);
    for (const char* k : plot::kKindNames) {
        const auto svg = plot::render_svg(plot::sweep_figure(*plot::kind_from(k), s, a, "MA6-001"));
        std::printf("%s of 2001 points: %zu bytes\n", k, svg.size());
        EXPECT_LT(svg.size(), 200u * 1024u) << k;
        EXPECT_EQ(xml_problems(svg), "") << k;
        // So many points are dots on one path (a zero-length stroke each), every one of them drawn.
        if (std::string(k) == "fit") {
            EXPECT_EQ(count(svg, "h0"), 2001u);
        } else if (std::string(k) == "residuals") {
            EXPECT_EQ(count(svg, "h0"), 2u * 2001u);  // the sine fit's and the harmonic fit's
        }
    }
}

// The derivative series is the method's own Savitzky–Golay derivative: on a
// noiseless sine, B cos(θ + E) in V/deg, to the window's polynomial error,
// on uniform steps (weights shared) and on uneven ones (each its own).
TEST(DerivativeSeries, IsTheSlopeOfTheSineOnUniformAndUnevenSteps) {
    for (const bool uneven : {false, true}) {
        auto c = synth::synth_channel(synth::paper_sensor(0.42), -110, 90, 0.5, 0.0);
        if (uneven)
            for (std::size_t i = 1; i + 1 < c.angle_deg.size(); i += 3) {
                c.angle_deg[i] += 0.17;
                c.output_v[i] = est::model_output_v(synth::paper_sensor(0.42), c.angle_deg[i]);
            }
        const auto s = synth::prepared(c);
        const auto d = est::derivative_series(s, {});
        ASSERT_GT(d.angle_deg.size(), 300u);
        EXPECT_GE(d.angle_deg.front(), -100.0 - 1e-9);  // a whole 20 deg window around every sample
        EXPECT_LE(d.angle_deg.back(), 80.0 + 1e-9);
        double worst = 0;
        for (std::size_t i = 0; i < d.angle_deg.size(); ++i) {
            const double truth = 0.1 * std::cos((d.angle_deg[i] + 0.42) * M_PI / 180.0) * M_PI / 180.0;  // B = 0.1 V/g
            worst = std::max(worst, std::fabs(d.dv_v_per_deg[i] - truth));
        }
        // A quadratic over ±10 deg of a sine: relative error ~ (10 deg)²/10 in rad² ≈ 0.3 %.
        EXPECT_LT(worst, 0.005 * 0.1 * M_PI / 180.0) << (uneven ? "uneven" : "uniform");
    }
}

// Beside the sine fit's residuals, the harmonic model's: on a sensor with a
// 2nd-order nonlinearity the sine's residuals keep the curve B K2 g² less its
// projection, the harmonic model's are down at the noise; the harmonic
// residuals' rms is harmonic_fit's own.
TEST(SweepFigures, ResidualsShowTheHarmonicFitsBesideTheSineFits) {
    auto sensor = synth::paper_sensor(0.42);
    sensor.k2_per_g = 0.1;  // B K2 g²: 10 mV at |g| = 1 with B = 0.1 V/g
    const auto s = synth::prepared(synth::synth_channel(sensor, -110, 90, 1.0, 0.0002, 5));
    const auto a = est::analyze_channel(s);
    const auto f = plot::sweep_figure(plot::Kind::residuals, s, a, "K2");
    ASSERT_EQ(f.series.size(), 2u);
    EXPECT_NE(f.series[1].label.find("harmonic fit"), std::string::npos);
    const auto rms = [](const std::vector<double>& v) {
        double ss = 0;
        for (double x : v) ss += x * x;
        return std::sqrt(ss / static_cast<double>(v.size()));
    };
    const double sine_rms_mv = rms(f.series[0].y), harmonic_rms_mv = rms(f.series[1].y);
    const auto* h = a.find(est::kHarmonicFit);
    ASSERT_TRUE(h && h->ok());
    EXPECT_NEAR(harmonic_rms_mv, *h->residual_rms_v * 1e3, 1e-9);
    EXPECT_LT(harmonic_rms_mv, 0.3);             // the 0.2 mV noise
    EXPECT_GT(sine_rms_mv, 5.0 * harmonic_rms_mv);  // the curve the harmonics take away
    EXPECT_NE(f.subtitle.find("2nd harmonic p ="), std::string::npos) << f.subtitle;
    EXPECT_EQ(xml_problems(plot::render_svg(f)), "");
    // Where harmonic_fit cannot run (a 60 deg arc), the residuals are the sine fit's alone.
    const auto short_arc = synth::prepared(synth::synth_channel(synth::paper_sensor(0.42), -30, 30, 1.0, 0.002, 5));
    EXPECT_TRUE(est::harmonic_fit_curve_v(short_arc).empty());
    EXPECT_EQ(plot::sweep_figure(plot::Kind::residuals, short_arc, est::analyze_channel(short_arc), "short").series.size(), 1u);
}

// A lot's histogram: every device counted once in 1-2-5 wide bins, the
// failures in their own bars, the outliers named, the limits at ±L, counts
// on whole-number ticks.
TEST(RecordFigures, ALotsHistogramCountsEveryDeviceOnceAndMarksLimitsAndOutliers) {
    std::vector<plot::LotValue> v;
    for (int i = 0; i < 30; ++i) v.push_back({strformat("A%03d", i), 0.3 + 0.01 * (i % 7), false, false});
    v.push_back({"A100", 1.8, true, true});
    v.push_back({"A101", -1.2, false, true});
    const auto f = plot::lot_histogram("L-A", {"sine_fit", "E", 1.0, 0}, v);
    ASSERT_GE(f.series.size(), 3u);
    const auto& all = f.series[0];
    double total = 0;
    for (double c : all.y) total += c;
    EXPECT_EQ(total, 32.0);
    ASSERT_GT(all.bar_width, 0);
    const double m = all.bar_width / std::pow(10.0, std::floor(std::log10(all.bar_width)));
    EXPECT_TRUE(std::fabs(m - 1) < 1e-9 || std::fabs(m - 2) < 1e-9 || std::fabs(m - 5) < 1e-9) << all.bar_width;
    double failed = 0;
    for (double c : f.series[1].y) failed += c;
    EXPECT_EQ(f.series[1].label, "outside the spec");
    EXPECT_EQ(failed, 2.0);
    EXPECT_EQ(f.series[2].point_labels, std::vector<std::string>{"A100"});
    ASSERT_EQ(f.markers.size(), 2u);
    EXPECT_EQ(f.markers[0].x, -1.0);
    EXPECT_EQ(f.markers[1].x, 1.0);
    EXPECT_NE(f.subtitle.find("32 devices"), std::string::npos);
    EXPECT_NE(f.subtitle.find("2 outside"), std::string::npos);
    const auto svg = plot::render_svg(f);
    EXPECT_EQ(xml_problems(svg), "");
    EXPECT_NE(svg.find(">A100</text>"), std::string::npos);
    // The y axis counts devices: whole-number ticks, no half a device.
    const std::string ytick = "text-anchor=\"end\" dominant-baseline=\"middle\">";
    int yticks = 0;
    for (auto p = svg.find(ytick); p != std::string::npos; p = svg.find(ytick, p + 1), ++yticks) {
        const auto text = svg.substr(p + ytick.size(), svg.find('<', p) - p - ytick.size());
        EXPECT_EQ(text.find('.'), std::string::npos) << text;
    }
    EXPECT_GE(yticks, 3);
    // Robust bins: the cluster at 0.30-0.36 deg is not swallowed by one wide bin because of the far ones.
    EXPECT_LE(all.bar_width, 0.05);
    // An empty lot says so, and still draws.
    const auto empty = plot::lot_histogram("L-0", {"sine_fit", "E", std::nullopt, 0}, {});
    EXPECT_EQ(empty.subtitle, "no device has a determination in this lot");
    EXPECT_EQ(xml_problems(plot::render_svg(empty)), "");
    // Undecided members (no verdict, pending, review) are left out and counted; a two-axis part's quantity is named.
    const auto part = plot::lot_histogram("L-M", {"reversal", "|E| (magnitude)", 1.0, 3, true}, v);
    EXPECT_NE(part.subtitle.find("32 devices (latest determination each), 3 undecided left out, spec |E| (magnitude) <= 1 deg"),
              std::string::npos)
        << part.subtitle;
    EXPECT_EQ(part.x_label, "|E| (magnitude) by reversal (deg)");
    ASSERT_EQ(part.markers.size(), 1u);  // a magnitude is one-sided: its limit at +L only
    EXPECT_EQ(part.markers[0].x, 1.0);
    EXPECT_EQ(plot::lot_histogram("L-P", {"reversal", "E", 1.0, 2}, {}).subtitle, "no decided value yet: 2 undecided");
}

// A device's history and a part's trend: one category per sweep or lot in
// time order, verdicts by colour, the centre line the mean of the lot means,
// the yield above each lot.
TEST(RecordFigures, HistoryAndTrendKeepTimeOrderVerdictsAndTheCentreLine) {
    const std::vector<plot::HistoryValue> h = {{"2026-12-01T10:00:00Z", "L-1", 3, 0, 0.40, 0.12, true},
                                               {"2026-12-02T10:00:00Z", "L-1", 7, 180, -0.38, 0.12, true},
                                               {"2026-12-03T10:00:00Z", "L-2", 9, 0, 1.30, 0.13, false},
                                               {"2026-12-04T10:00:00Z", "L-2", 11, 0, 0.41, 0.12, std::nullopt}};
    const auto f = plot::device_history_figure("A001", "sine_fit", h, 1.0);
    ASSERT_EQ(f.x_categories.size(), 4u);
    EXPECT_EQ(f.x_categories[2].second, "9 2026-12-03");
    ASSERT_EQ(f.series.size(), 3u);  // pass, fail, no verdict
    EXPECT_EQ(f.series[0].x, (std::vector<double>{0, 1}));
    EXPECT_EQ(f.series[1].label, "fail");
    EXPECT_EQ(f.series[1].y, std::vector<double>{1.30});
    EXPECT_EQ(f.series[1].y_err, std::vector<double>{0.13});
    EXPECT_EQ(f.hlines.size(), 2u);
    EXPECT_EQ(xml_problems(plot::render_svg(f)), "");

    // A part's control chart (I-MR): six lot means, the last one off. By hand: MR = .02 .04 .03 .02 .46,
    // MR_bar = 0.114, centre = 0.575, limits 0.575 +- 2.66 * 0.114 = [0.27176, 0.87824], MR's UCL 3.267 * 0.114 = 0.372438.
    const std::vector<double> means = {0.50, 0.52, 0.48, 0.51, 0.49, 0.95};
    const auto c = tiltbench::db::individuals_chart(means);
    EXPECT_NEAR(*c.centre, 0.575, 1e-12);
    EXPECT_NEAR(*c.mr_bar, 0.114, 1e-12);
    EXPECT_NEAR(*c.ucl, 0.87824, 1e-12);
    EXPECT_NEAR(*c.lcl, 0.27176, 1e-12);
    EXPECT_NEAR(*c.mr_ucl, 0.372438, 1e-12);
    EXPECT_EQ(c.outside, std::vector<std::size_t>{5});
    EXPECT_EQ(c.mr_outside, std::vector<std::size_t>{5});
    EXPECT_FALSE(tiltbench::db::individuals_chart({0.5}).ucl) << "one lot: no limits";
    std::vector<plot::TrendValue> t;
    for (std::size_t i = 0; i < means.size(); ++i) t.push_back({"L-" + std::to_string(i + 1), "2026-12-0" + std::to_string(i + 1) + "T10:00:00Z", means[i], 0.1, 1.0, 8});
    const plot::ControlLimits limits{c.centre, c.ucl, c.lcl, c.mr_bar, c.mr_ucl, c.moving_ranges};
    const auto g = plot::part_control_chart("MA-100", "sine_fit", "E", false, t, limits, 1.0, 1);
    ASSERT_EQ(g.x_categories.size(), 6u);
    EXPECT_EQ(g.x_categories[1].second, "L-2");
    ASSERT_EQ(g.series.size(), 3u);  // the line, the points within, the one beyond
    EXPECT_EQ(g.series[2].x, std::vector<double>{5});
    EXPECT_EQ(g.series[2].point_labels, std::vector<std::string>{"L-6"});
    ASSERT_GE(g.hlines.size(), 3u);  // centre, UCL, LCL, then +-L
    EXPECT_NEAR(g.hlines[0].y, 0.575, 1e-12);
    EXPECT_NEAR(g.hlines[1].y, 0.87824, 1e-12);
    EXPECT_NE(g.subtitle.find("(1 judged otherwise: their own chart)"), std::string::npos) << g.subtitle;
    EXPECT_NE(g.subtitle.find("1 beyond"), std::string::npos) << g.subtitle;
    const auto svg = plot::render_svg(g);
    EXPECT_EQ(xml_problems(svg), "");
    for (const char* lot : {">L-1</text>", ">L-2</text>", ">L-6</text>"}) EXPECT_NE(svg.find(lot), std::string::npos) << lot;
    const auto mr = plot::part_control_chart("MA-100", "sine_fit", "E", true, t, limits, 1.0, 0);
    ASSERT_EQ(mr.series.size(), 3u);
    EXPECT_EQ(mr.series[0].y, c.moving_ranges);
    EXPECT_EQ(mr.series[2].x, std::vector<double>{5});  // MR_6 = 0.46 beyond 0.372
    EXPECT_NEAR(mr.hlines[1].y, 0.372438, 1e-12);
    EXPECT_EQ(xml_problems(plot::render_svg(mr)), "");
}
