#include "tiltbench/daemon/analysis.hpp"

#include "tiltbench/estimators/budget.hpp"
#include "tiltbench/db/store.hpp"

#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>

#include "tiltbench/daemon/csv.hpp"
#include "tiltbench/core/format.hpp"

namespace tiltbench::daemon {
namespace {

bool ends_with(const std::string& s, std::string_view suffix) {
    return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

namespace {

// The output columns asked for (`all`: every name ending in _v), each in the
// header; else the error.
std::vector<std::string> output_columns(const CsvTable& t, const AnalyzeRequest& req, const std::string& at_header,
                                        std::string& error) {
    std::vector<std::string> columns = req.columns;
    // None asked for: output_v, else the first column whose name ends in _v (a
    // station's points CSV names them by serial: MA6_v).
    if (columns.empty() && t.column(kDefaultOutputColumn) < 0)
        for (const auto& h : t.header)
            if (ends_with(h, "_v") && h != kAngleColumn) {
                columns.push_back(h);
                break;
            }
    if (columns.empty()) columns.push_back(kDefaultOutputColumn);
    if (columns.size() == 1 && columns[0] == kAllColumns) {
        columns.clear();
        for (const auto& h : t.header)
            if (ends_with(h, "_v") && h != kAngleColumn) columns.push_back(h);
        if (columns.empty()) error = at_header + "--column all: no output column (a name ending in _v) in the header";
    }
    for (const auto& c : columns)
        if (error.empty() && t.column(c) < 0) error = at_header + "no column '" + c + "' in the header";
    return columns;
}

// The numbers of column `name` if the table has it (else none), or false with the error.
bool optional_column(const CsvTable& t, const std::string& name, const std::string& src, std::vector<double>& values,
                     std::string& error) {
    const long col = t.column(name);
    if (col < 0) return true;
    auto v = numeric_column(t, static_cast<std::size_t>(col), src);
    if (!v.error.empty()) {
        error = v.error;
        return false;
    }
    values = std::move(v.values);
    return true;
}

// One output column analysed (with its _std and _n columns when the table
// has them), or false with the error at its line.
bool analyse_column(const CsvTable& t, const std::string& c, const AnalyzeRequest& req, const est::Channel& angles,
                    ChannelReport& cr, std::string& error) {
    const std::string& src = req.source;
    est::Channel ch = angles;
    if (!optional_column(t, c, src, ch.output_v, error) || !optional_column(t, c + "_std", src, ch.output_std_v, error) ||
        !optional_column(t, c + "_n", src, ch.sample_count, error))
        return false;
    const auto fail = [&](const est::InputError& e) {
        std::string loc = src;
        if (e.point && *e.point < t.row_lines.size()) loc += ":" + std::to_string(t.row_lines[*e.point]);
        error = loc + ": column " + c + ": " + e.message;
        return false;
    };
    auto prepared = est::prepare_sweep(ch);
    if (!prepared.sweep) return fail(prepared.error);
    cr.column = c;
    cr.points = prepared.sweep->size();
    cr.analysis = est::analyze_channel(*prepared.sweep, req.suite);
    cr.sweep = std::move(*prepared.sweep);
    cr.scale = est::inclinometer_scale(cr.sweep);
    if (cr.analysis.input_error) return fail(*cr.analysis.input_error);
    return true;
}

}  // namespace

AnalyzeOutcome analyze_csv(std::string_view text, const AnalyzeRequest& req) {
    AnalyzeOutcome out;
    const std::string& src = req.source;
    auto parsed = parse_csv(text, src);
    if (!parsed.table) {
        out.error = parsed.error;
        return out;
    }
    const CsvTable& t = *parsed.table;
    const std::string at_header = src + ":" + std::to_string(t.header_line) + ": ";
    if (t.column(kAngleColumn) < 0) {
        out.error = at_header + "no column '" + std::string(kAngleColumn) + "' in the header";
        return out;
    }
    const auto columns = output_columns(t, req, at_header, out.error);
    if (!out.error.empty()) return out;
    // The angles, and their readings' deviation per point (points.csv has it): errors in variables.
    est::Channel angles;
    angles.stated_angle_noise_deg = req.stated_angle_noise_deg;
    angles.nominal_phase_deg = req.nominal_phase_deg;
    if (!optional_column(t, kAngleColumn, src, angles.angle_deg, out.error) ||
        !optional_column(t, std::string(kAngleColumn) + "_std", src, angles.angle_std_deg, out.error))
        return out;
    FileReport rep;
    rep.file = src;
    rep.points = t.row_count();
    for (const auto& c : columns) {
        ChannelReport cr;
        if (!analyse_column(t, c, req, angles, cr, out.error)) return out;
        rep.channels.push_back(std::move(cr));
    }
    out.report = std::move(rep);
    return out;
}

std::string json_text(const nlohmann::json& j, int indent) {
    return j.dump(indent, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::vector<Retaken> retaken_points(const std::vector<db::PointRow>& pts) {
    std::map<double, std::size_t> last;  // target -> its latest point
    for (std::size_t i = 0; i < pts.size(); ++i) {
        auto [it, fresh] = last.emplace(pts[i].target_deg, i);
        if (!fresh && pts[i].seq > pts[it->second].seq) it->second = i;
    }
    std::vector<Retaken> out;
    for (std::size_t i = 0; i < pts.size(); ++i)
        if (const std::size_t j = last.at(pts[i].target_deg); j != i) out.push_back({i, j});
    return out;
}

est::Channel channel_from_points(const std::vector<db::PointRow>& pts, double nominal_phase_deg,
                                 double stated_angle_noise_deg) {
    est::Channel ch;
    ch.nominal_phase_deg = nominal_phase_deg;
    ch.stated_angle_noise_deg = stated_angle_noise_deg;
    std::vector<bool> superseded(pts.size(), false);
    for (const auto& r : retaken_points(pts)) superseded[r.first] = true;
    for (std::size_t i = 0; i < pts.size(); ++i) {
        if (superseded[i]) continue;
        const auto& p = pts[i];
        ch.angle_deg.push_back(p.angle_deg);
        ch.output_v.push_back(p.output_v);
        ch.output_std_v.push_back(std::max(p.output_std_v, 1e-12));
        ch.sample_count.push_back(p.samples);
        ch.angle_std_deg.push_back(p.angle_std_deg);  // errors in variables, when they matter
    }
    return ch;
}

nlohmann::json estimate_json(const est::Estimate& e) {
    using nlohmann::json;
    json j;
    j["ok"] = e.ok();
    if (!e.ok()) j["error"] = e.error;
    j["misalignment_deg"] = e.misalignment_deg;  // NaN is written as null
    j["uncertainty_deg"] = e.uncertainty_deg;
    if (e.offset_v) j["offset_v"] = *e.offset_v;
    if (e.sensitivity_v_per_g) j["sensitivity_v_per_g"] = *e.sensitivity_v_per_g;
    if (e.efficiency) j["efficiency"] = *e.efficiency;
    if (e.ok()) j["informative"] = e.informative();
    if (e.uncertainty_rel_sd > 0.0) j["uncertainty_rel_sd"] = e.uncertainty_rel_sd;
    j["zone_half_width_deg"] = e.zone_half_width_deg;
    j["uninformed_u_deg"] = e.uninformed_u_deg;
    j["points_used"] = e.points_used;
    if (e.residual_rms_v) j["residual_rms_v"] = *e.residual_rms_v;
    if (const auto& f = e.fit) {  // the same keys the string-keyed values had
        j["residual_sigma_v"] = f->residual_sigma_v;
        if (f->chi2_per_dof) j["chi2_per_dof"] = *f->chi2_per_dof;
        if (f->residual_dof > 0) {
            j["residual_dof"] = f->residual_dof;
            j["coverage_factor_95"] = f->coverage_factor_95;
        }
        if (f->offset_uncertainty_v) j["offset_uncertainty_v"] = *f->offset_uncertainty_v;
        if (f->sensitivity_uncertainty_v_per_g) j["sensitivity_uncertainty_v_per_g"] = *f->sensitivity_uncertainty_v_per_g;
        if (f->angle_uncertainty_deg) j["angle_uncertainty_deg"] = *f->angle_uncertainty_deg;
    }
    if (const auto& h = e.harmonic) {
        j["k2_per_g"] = h->k2_per_g;
        j["second_harmonic_v"] = h->second_harmonic_v;
        j["second_harmonic_p"] = h->second_harmonic_p;
        j["second_harmonic_significant"] = h->second_harmonic_significant ? 1.0 : 0.0;
        j["uncertainty_inflation"] = h->uncertainty_inflation;
        if (h->k3_per_g2) j["k3_per_g2"] = *h->k3_per_g2;
        if (h->third_harmonic_v) j["third_harmonic_v"] = *h->third_harmonic_v;
        if (h->third_harmonic_p) j["third_harmonic_p"] = *h->third_harmonic_p;
    }
    if (const auto& n = e.nonlinearity)
        j["nonlinearity"] = {{"k2_per_g", n->k2_per_g},           {"k2_u_per_g", n->k2_u_per_g},
                             {"sensitivity_deg_per_k2", n->sensitivity_deg_per_k2},
                             {"bias_deg", n->bias_deg},           {"bias_u_deg", n->bias_u_deg},
                             {"term_deg", n->term_deg}};
    for (const auto& v : e.values) j[v.name] = v.value;
    if (!e.positions.empty()) {
        json ps = json::array();
        for (const auto& p : e.positions) {
            json pj{{"near_deg", p.near_deg}, {"feature", p.feature}, {"ok", p.ok}};
            if (p.ok) {
                pj["found_deg"] = p.found_deg;
                pj["misalignment_deg"] = p.misalignment_deg;
                pj["uncertainty_deg"] = p.uncertainty_deg;
            } else {
                pj["error"] = p.error;
            }
            for (const auto& v : p.values) pj[v.name] = v.value;
            ps.push_back(std::move(pj));
        }
        j["positions"] = std::move(ps);
    }
    j["notes"] = e.notes;
    return j;
}

namespace {

// An estimate's budget offline: its type-A u and, for a linear fit, its nonlinearity term (the station adds the
// instruments' terms, engine/results.cpp).
nlohmann::json offline_budget_json(const est::Estimate& e) {
    std::vector<est::BudgetTerm> terms;
    std::optional<double> dof;
    if (e.fit && e.fit->residual_dof > 0) dof = e.fit->residual_dof;
    terms.push_back({"fit (type A)", 'A', e.uncertainty_deg, 1.0, dof,
                     dof ? strformat("residuals, %.0f degrees of freedom", *dof) : std::string("bootstrap")});
    if (e.nonlinearity && e.nonlinearity->term_deg > 0) terms.push_back(nonlinearity_term(*e.nonlinearity));
    return budget_json(est::combine_budget(std::move(terms)));
}

}  // namespace

nlohmann::json budget_json(const est::Budget& budget) {
    nlohmann::json rows = nlohmann::json::array();
    for (const auto& t : budget.terms)
        rows.push_back({{"name", t.name},
                        {"type", std::string(1, t.type)},
                        {"u_deg", t.u_deg},
                        {"sensitivity", t.sensitivity},
                        {"contribution_deg", std::fabs(t.sensitivity * t.u_deg)},
                        {"dof", t.dof ? nlohmann::json(*t.dof) : nlohmann::json(nullptr)},
                        {"basis", t.basis}});
    return {{"terms", rows},
            {"combined_u_deg", budget.combined_u_deg},
            {"effective_dof", budget.effective_dof ? nlohmann::json(*budget.effective_dof) : nlohmann::json(nullptr)},
            {"coverage_factor", budget.coverage_factor},
            {"expanded_u_deg", budget.expanded_u_deg},
            {"coverage", "about 95 % (Student t on the effective degrees of freedom)"}};
}

est::BudgetTerm nonlinearity_term(const est::Nonlinearity& n) {
    return {"nonlinearity (2nd harmonic)", 'B', n.term_deg, 1.0, std::nullopt,
            strformat("the harmonic fit's K2 = %.3g +/- %.2g /g biases this fit by %+.4f +/- %.4f deg on the sweep's "
                      "arc: sqrt(b^2 + u(b)^2)",
                      n.k2_per_g, n.k2_u_per_g, n.bias_deg, n.bias_u_deg)};
}

nlohmann::json outliers_json(const std::vector<est::Outlier>& outliers) {
    nlohmann::json out = nlohmann::json::array();
    for (const auto& o : outliers)
        out.push_back({{"index", o.index}, {"angle_deg", o.angle_deg}, {"residual_v", o.residual_v}, {"studentised", o.studentised}});
    return out;
}

namespace {

// The scale fit, or why it could not run (an arc short of a full circle).
nlohmann::json scale_json(const est::ScaleFit& f) {
    if (!f.ok) return {{"ok", false}, {"error", f.error}};
    const bool off = std::fabs(f.inclinometer_scale_error) > kScaleSigmas * f.inclinometer_scale_error_u;
    return {{"ok", true},
            {"scale_error", f.inclinometer_scale_error},
            {"scale_error_u", f.inclinometer_scale_error_u},
            {"at_flip_deg", 90.0 * f.inclinometer_scale_error},
            {"consistent", !off}};
}

// One line for the text report: what the full circle says of the inclinometer.
std::string scale_text(const est::ScaleFit& f) {
    if (!f.ok) return "";
    const bool off = std::fabs(f.inclinometer_scale_error) > kScaleSigmas * f.inclinometer_scale_error_u;
    return strformat("inclinometer against gravity: reads %+.3f %% (u %.3f %%) long, %+.2f deg at the 90 deg flips: %s\n",
                     100 * f.inclinometer_scale_error, 100 * f.inclinometer_scale_error_u, 90.0 * f.inclinometer_scale_error,
                     off ? "NOT consistent with gravity (beyond 5 u): check the inclinometer's calibration"
                         : "consistent with gravity (within 5 u)");
}

}  // namespace

nlohmann::json report_json(const FileReport& r) {
    using nlohmann::json;
    json channels = json::array();
    for (const auto& c : r.channels) {
        json est = json::object();
        for (const auto& e : c.analysis.estimates) {
            est[e.estimator] = estimate_json(e);
            if (e.ok() && std::isfinite(e.uncertainty_deg)) est[e.estimator]["budget"] = offline_budget_json(e);
        }
        const auto judging = est::judging_estimate(c.analysis, est::kSineFit);
        channels.push_back({{"column", c.column},
                            {"points", c.points},
                            {"noise_v", c.analysis.noise_v},
                            {"crb_deg", c.analysis.crb.crb_deg},
                            {"crb_known_sensitivity_deg", c.analysis.crb.crb_known_b_deg},
                            {"notes", c.analysis.notes},
                            {"outliers", outliers_json(c.analysis.outliers)},
                            {"inclinometer_scale", scale_json(c.scale)},
                            {"judging", {{"method", est::kSineFit},
                                         {"estimator", judging.estimate ? json(judging.estimate->estimator) : json(nullptr)},
                                         {"note", judging.note}}},
                            {"estimators", std::move(est)}});
    }
    return {{"file", r.file}, {"points", r.points}, {"channels", std::move(channels)}};
}

std::string report_text(const FileReport& r) {
    std::string out;
    char buf[512];
    auto num = [](double v, const char* f) {
        char b[32];
        if (!std::isfinite(v)) return std::string("-");
        std::snprintf(b, sizeof b, f, v);
        return std::string(b);
    };
    for (const auto& c : r.channels) {
        const auto& a = c.analysis;
        std::snprintf(buf, sizeof buf, "%s, column %s: %zu points\n", r.file.c_str(), c.column.c_str(), c.points);
        out += buf;
        for (const auto& n : a.notes) out += "  (" + n + ")\n";
        if (const auto judging = est::judging_estimate(a, est::kSineFit); !judging.note.empty())
            out += "  a part judged by sine_fit: " + judging.note + "\n";
        std::snprintf(buf, sizeof buf, "noise %s mV   CRB u(E) %s deg (with B known %s deg)\n\n",
                      num(a.noise_v * 1e3, "%.3f").c_str(), num(a.crb.crb_deg, "%.4f").c_str(),
                      num(a.crb.crb_known_b_deg, "%.4f").c_str());
        out += buf;
        if (const auto line = scale_text(c.scale); !line.empty()) out += line + "\n";
        std::snprintf(buf, sizeof buf, "%-24s %9s %9s %9s %10s %6s  %s\n", "estimator", "E deg", "u(E) deg",
                      "A V", "B V/g", "eff", "notes");
        out += buf;
        for (const auto& e : a.estimates) {
            if (!e.ok()) {
                std::snprintf(buf, sizeof buf, "%-24s %9s  could not run: %s\n", e.estimator.c_str(), "-",
                              e.error.c_str());
                out += buf;
                continue;
            }
            std::string notes = e.informative()
                                    ? ""
                                    : strformat("UNINFORMATIVE: u(E) is no better than a guess over its +/-%.1f deg "
                                                "zone (%.2f deg)",
                                                e.zone_half_width_deg, e.uninformed_u_deg);
            for (const auto& n : e.notes) notes += (notes.empty() ? "" : "; ") + n;
            std::snprintf(buf, sizeof buf, "%-24s %9s %9s %9s %10s %6s  %s\n", e.estimator.c_str(),
                          num(e.misalignment_deg, "%+.4f").c_str(), num(e.uncertainty_deg, "%.4f").c_str(),
                          num(e.offset_v.value_or(est::kNaN), "%.5f").c_str(),
                          num(e.sensitivity_v_per_g.value_or(est::kNaN), "%.6f").c_str(),
                          num(e.efficiency.value_or(est::kNaN), "%.3f").c_str(), notes.c_str());
            out += buf;
            for (const auto& p : e.positions) {
                if (p.ok)
                    std::snprintf(buf, sizeof buf, "%-24s   %s near %+.0f deg: found at %+.3f deg, E %+.4f +- %s deg\n",
                                  "", p.feature.c_str(), p.near_deg, p.found_deg, p.misalignment_deg,
                                  num(p.uncertainty_deg, "%.4f").c_str());
                else
                    std::snprintf(buf, sizeof buf, "%-24s   %s near %+.0f deg: %s\n", "", p.feature.c_str(),
                                  p.near_deg, p.error.c_str());
                out += buf;
            }
        }
        out += "\n";
    }
    return out;
}

}  // namespace tiltbench::daemon
