#include "certificate.hpp"

#include <nlohmann/json.hpp>

#include <cmath>

#include "figures.hpp"
#include "tiltbench/daemon/build_info.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/estimators/result.hpp"
#include "tiltbench/plots/plot.hpp"

namespace tiltbench::daemon {

namespace {

using nlohmann::json;
using plot::xml_escape;

const json* number_at(const json& j, const char* key) {
    const auto it = j.find(key);
    return it != j.end() && it->is_number() ? &*it : nullptr;
}

std::string deg(std::optional<double> v, int decimals = 4) {
    return v ? strformat("%+.*f&deg;", decimals, *v) : std::string("&mdash;");
}

std::string row(const char* name, const std::string& html_value) {
    return std::string("<tr><th scope=\"row\">") + name + "</th><td>" + html_value + "</td></tr>\n";
}

std::string instrument(const db::Instrument& i) {
    std::string s = xml_escape(i.model.empty() ? "(not given)" : i.model);
    if (!i.serial.empty()) s += ", serial " + xml_escape(i.serial);
    s += ", calibration due " + (i.calibration_due.empty() ? std::string("(not given)") : xml_escape(i.calibration_due));
    return s;
}

const char* kStyle = R"css(
@page { size: A4; margin: 16mm 14mm; }
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; font-size: 10pt; color: #111; max-width: 182mm; margin: 0 auto; }
h1 { font-size: 17pt; margin: 0 0 2mm; }
h2 { font-size: 12pt; margin: 5mm 0 2mm; border-bottom: 1px solid #999; }
.sub { color: #444; margin: 0 0 3mm; }
table { border-collapse: collapse; width: 100%; }
th, td { text-align: left; padding: 1.2mm 2mm; border-bottom: 1px solid #ccc; vertical-align: top; }
th[scope="row"] { width: 48mm; color: #333; font-weight: normal; }
thead th { background: #eee; white-space: nowrap; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.verdict { font-size: 20pt; font-weight: bold; padding: 2mm 4mm; display: inline-block; border: 2px solid; margin: 1mm 0; }
.pass { color: #17703c; } .fail { color: #b02a1f; } .none { color: #555; }
.figure svg { width: 100%; height: auto; }
.note { color: #444; font-size: 9pt; }
h2 { break-after: avoid; } table, .figure, section { break-inside: avoid; }
footer { margin-top: 6mm; color: #444; font-size: 8.5pt; border-top: 1px solid #999; padding-top: 2mm; }
)css";

}  // namespace

std::optional<Expanded> expanded_uncertainty(const db::EstimateRow& e) {
    if (!e.ok || !e.uncertainty_deg) return std::nullopt;
    const auto result = json::parse(e.result_json, nullptr, false);
    Expanded x;
    if (result.is_object()) {
        if (const auto b = result.find("budget"); b != result.end() && b->is_object()) {
            const auto* k = number_at(*b, "coverage_factor");
            const auto* u = number_at(*b, "expanded_u_deg");
            const auto* dof = number_at(*b, "effective_dof");
            if (k && u) {
                x.k = k->get<double>();
                x.expanded_u_deg = u->get<double>();
                x.basis = dof ? strformat("budget, %.0f effective degrees of freedom", dof->get<double>()) : "budget";
                return x;
            }
        }
        const auto* k = number_at(result, "coverage_factor_95");
        const auto* dof = number_at(result, "residual_dof");
        if (k && std::isfinite(k->get<double>())) {
            x.k = k->get<double>();
            x.expanded_u_deg = x.k * *e.uncertainty_deg;
            x.basis = dof ? strformat("t(0.975) on %d residual degrees of freedom", dof->get<int>()) : "t(0.975)";
            return x;
        }
    }
    x.k = 2.0;
    x.expanded_u_deg = 2.0 * *e.uncertainty_deg;
    x.basis = "k = 2 (normal; no degrees of freedom)";
    return x;
}

namespace {

// The device's determination: its state, what it judged (plan, quantity with u, U, k), the decision rule
// (ISO/IEC 17025 7.8.6) with the probability of a false accept, and the sweeps it used.
std::string determination_section(const db::Determination& d, const std::string& part) {
    static const std::pair<db::DeterminationState, const char*> kWords[] = {
        {db::DeterminationState::pass, "pass\">PASS"},
        {db::DeterminationState::fail, "fail\">FAIL"},
        {db::DeterminationState::no_verdict, "none\">NO VERDICT"},
        {db::DeterminationState::pending, "none\">PENDING"},
        {db::DeterminationState::review, "none\">IN REVIEW"}};
    std::string word = "none\">?";
    for (const auto& [st, w] : kWords)
        if (st == d.state) word = w;
    std::string o = "<p><span class=\"verdict " + word + "</span></p>\n";
    if (!d.reason.empty()) o += "<p class=\"note\">" + xml_escape(d.reason) + "</p>\n";
    const double limit = d.limit_deg.value_or(0.0);
    const std::string q = db::to_string(d.quantity);
    std::string rule = d.rule == "guard_band"
                           ? strformat("guard band (ILAC-G8): pass when |%s| + U &le; %.4g&deg;, fail when |%s| &minus; U &gt; %.4g&deg;, "
                                       "else no verdict",
                                       q.c_str(), limit, q.c_str(), limit)
                       : d.rule == "simple"
                           ? strformat("simple acceptance: pass when |%s| &le; %.4g&deg; (U stated, not subtracted)", q.c_str(), limit)
                           : std::string("none: not judged against a limit");
    std::string sweeps;
    for (auto id : d.sweep_ids) sweeps += (sweeps.empty() ? "" : ", ") + std::to_string(id);
    o += "<table>\n" + row("determination", strformat("%lld: %s plan", static_cast<long long>(d.id), db::to_string(d.kind))) +
         row("quantity judged", xml_escape(q) + (d.estimator.empty() ? "" : " (from " + xml_escape(d.estimator) + ")")) +
         row("value", d.value_deg ? strformat("%+.4f&deg;", *d.value_deg) : std::string("&mdash;")) +
         row("u (1&sigma;)", d.u_deg ? strformat("%.4f&deg;", *d.u_deg) : std::string("&mdash;")) +
         row("U = k u", d.expanded_u_deg ? strformat("%.4f&deg; (k = %.2f)", *d.expanded_u_deg, d.k.value_or(2.0)) : std::string("&mdash;")) +
         (d.limit_deg ? row("limit", strformat("|%s| &le; %.4g&deg; (part %s)", q.c_str(), limit, xml_escape(part).c_str())) : "") +
         row("decision rule", rule) +
         (d.false_accept_probability
              ? row("probability of a false accept", strformat("%.2g (normal model: P(|true value| &gt; limit))", *d.false_accept_probability))
              : "") +
         row("sweeps used", xml_escape(sweeps)) + "</table>\n";
    return o;
}

// The electronic signatures of the determination (21 CFR 11.50): printed
// name, role, meaning, time, comment, and whether the record still matches.
std::string signatures_section(const CertificateInput& in) {
    if (!in.determination) return "";
    std::string o = "<h2>Signatures</h2>\n";
    if (in.signatures.empty()) return o + "<p class=\"note\">Not signed.</p>\n";
    o += "<table>\n<thead><tr><th>signed by</th><th>meaning</th><th>time (UTC)</th><th>comment</th><th>record</th></tr></thead>\n<tbody>\n";
    for (const auto& [g, valid] : in.signatures)
        o += "<tr><td>" + xml_escape(g.printed_name) + " (" + xml_escape(g.user_name) + ", " + xml_escape(g.role) + ")</td><td>" +
             xml_escape(db::to_string(g.meaning)) + "</td><td>" + xml_escape(g.signed_utc) + "</td><td>" + xml_escape(g.comment) +
             "</td><td>" + (valid ? "matches (SHA-256 " + xml_escape(g.record_sha256.substr(0, 16)) + "&hellip;)"
                                  : std::string("<strong>CHANGED since signing: the signature is void</strong>")) +
             "</td></tr>\n";
    return o + "</tbody>\n</table>\n";
}

// The verdict: the determination, else the sweep's verdict, else why there is none.
std::string verdict_section(const CertificateInput& in) {
    const auto& r = in.run;
    std::string o;
    o += "<h2>Verdict</h2>\n";
    if (in.determination) {
        o += determination_section(*in.determination, r.part_number);
    } else if (in.verdict) {
        const auto& v = *in.verdict;
        o += std::string("<p><span class=\"verdict ") + (v.pass ? "pass\">PASS" : "fail\">FAIL") + "</span></p>\n";
        std::string rule = v.rule == "guard_band"
                               ? strformat("guard band (ISO 14253-1 conformance zone): pass when |E| + U &le; %.4g&deg;", v.limit_deg)
                               : strformat("simple acceptance: pass when |E| &le; %.4g&deg; (U stated, not subtracted)", v.limit_deg);
        o += "<table>\n" + row("estimator judged", xml_escape(v.estimator)) +
             row("|E|", v.misalignment_deg ? strformat("%.4f&deg;", std::fabs(*v.misalignment_deg)) : "&mdash; " + xml_escape(v.reason)) +
             row("limit", strformat("|E| &le; %.4g&deg; (part %s)", v.limit_deg, xml_escape(r.part_number).c_str())) + row("rule", rule) +
             (v.expanded_uncertainty_deg ? row("U (k from the budget)", strformat("%.4f&deg;", *v.expanded_uncertainty_deg)) : "") +
             "</table>\n";
    } else {
        o += std::string("<p><span class=\"verdict none\">NO VERDICT</span></p>\n<p class=\"note\">") +
             (r.judged ? "The sweep has no verdict (it did not complete, or the part has no spec limit)."
                       : "The run was started without a verdict (\"verdict\": false).") +
             "</p>\n";
    }

    return o;
}

// The device and its record: part, lot, station, instruments, operator, profile, status.
std::string record_section(const CertificateInput& in) {
    const auto& r = in.run;
    const auto& s = in.sweep;
    std::string o;
    o += "<h2>Device and record</h2>\n<table>\n";
    o += row("device", xml_escape(s.serial) + " (slot " + xml_escape(s.channel) + strformat(", mounted at %d&deg;)", s.orientation_deg));
    o += row("part", xml_escape(r.part_number.empty() ? "(none)" : r.part_number));
    o += row("lot", xml_escape(r.lot.empty() ? "(none)" : r.lot));
    o += row("station", xml_escape(r.station));
    o += row("fixture", xml_escape(r.fixture) + "; " + instrument(r.fixture_instrument));
    o += row("inclinometer", instrument(r.inclinometer));
    if (!r.calibration_override.empty()) o += row("calibration override", xml_escape(r.calibration_override));
    o += row("swept", xml_escape(s.started_utc) + " to " + xml_escape(s.finished_utc.empty() ? "(not finished)" : s.finished_utc));
    o += row("operator", xml_escape(r.operator_name.empty() ? "(not given)" : r.operator_name));
    o += row("profile", xml_escape(r.profile) + strformat(", %d points", s.points));
    o += row("status", xml_escape(db::to_string(s.status)) + (s.reason.empty() ? "" : ": " + xml_escape(s.reason)));
    o += "</table>\n";

    return o;
}

// Every estimate with u, k and U = k u (GUM), and what E means.
std::string estimates_section(const CertificateInput& in) {
    std::string o;
    o += "<h2>Estimates</h2>\n<table>\n<thead><tr><th>estimator</th><th class=\"num\">E</th><th class=\"num\">u(E)</th>"
         "<th class=\"num\">k</th><th class=\"num\">U = k u</th><th>basis of k; notes</th></tr></thead>\n<tbody>\n";
    for (const auto& e : in.estimates) {
        const auto x = expanded_uncertainty(e);
        std::string notes = x ? x->basis : std::string("failed");
        if (e.informative && !*e.informative) notes += "; uninformative (never judges)";
        for (const auto& f : e.flag_list())
            if (f != "uninformative") notes += "; " + f;
        o += "<tr><td>" + xml_escape(e.estimator) + "</td><td class=\"num\">" + (e.ok ? deg(e.misalignment_deg) : "&mdash;") +
             "</td><td class=\"num\">" + (e.ok && e.uncertainty_deg ? strformat("%.4f&deg;", *e.uncertainty_deg) : "&mdash;") +
             "</td><td class=\"num\">" + (x ? strformat("%.2f", x->k) : "&mdash;") + "</td><td class=\"num\">" +
             (x ? strformat("%.4f&deg;", x->expanded_u_deg) : "&mdash;") + "</td><td>" + xml_escape(notes) + "</td></tr>\n";
    }
    o += "</tbody>\n</table>\n<p class=\"note\">E: the tilt of the sensing axis from the mounting surface in the tilt plane, "
         "as the device was mounted: the phase in V = A + B sin(&theta; + &phi;0 + E); a reversal's E is the device's own, "
         "the fixture's offset taken out by the 180&deg; pair. u: 1&sigma; standard uncertainty; U = k u, about 95 % "
         "coverage (GUM).</p>\n";

    return o;
}

// The reversal partner, the fixture offset a pair measured, the one subtracted, an unmeasured one's bound.
std::string reversal_section(const CertificateInput& in) {
    std::string o;
    o += "<h2>Reversal and fixture offset</h2>\n<table>\n";
    if (in.partner)
        o += row("reversal partner", strformat("sweep %lld (run %lld) at %d&deg;", static_cast<long long>(in.partner->id),
                                               static_cast<long long>(in.partner->run_id), in.partner->orientation_deg));
    else
        o += row("reversal partner", "none: the sweep was not paired 180&deg; away");
    for (const auto& e : in.estimates) {  // the pair's own measurement of the fixture's zero offset
        if (e.estimator != est::kReversal) continue;
        const auto result = json::parse(e.result_json, nullptr, false);
        const auto pair = result.is_object() ? result.find("pair") : result.end();
        if (pair == result.end() || !pair->is_object()) continue;
        const auto* f = number_at(*pair, "fixture_offset_deg");
        const auto* u = number_at(*pair, "fixture_uncertainty_deg");
        const auto* chi2 = number_at(*pair, "chi2");
        const auto* p = number_at(*pair, "p_value");
        if (!f || !u) continue;
        std::string text = deg(f->get<double>()) + strformat(" &plusmn; %.4f&deg; (1&sigma;), over %d devices", u->get<double>(),
                                                           pair->value("devices", 0));
        if (chi2 && p)
            text += strformat("; chi2 = %.2f on %d dof, p = %.3g: %s", chi2->get<double>(), pair->value("dof", 0), p->get<double>(),
                              pair->value("consistent", false) ? "consistent" : "inconsistent (sweep the pair again)");
        o += row("fixture offset measured", text);
    }
    std::optional<double> offset_applied;
    for (const auto& e : in.estimates)
        if (e.fixture_offset_deg) offset_applied = e.fixture_offset_deg;
    o += row("fixture offset subtracted", offset_applied ? deg(offset_applied) : std::string("none"));
    for (const auto& e : in.estimates) {  // none subtracted from a single sweep: its bound is in the judged result's budget
        const auto result = json::parse(e.result_json, nullptr, false);
        if (!result.is_object() || !result.contains("budget") || !result["budget"].is_object()) continue;
        for (const auto& t : result["budget"].value("terms", json::array()))
            if (t.is_object() && t.value("name", "") == "fixture offset (unmeasured)")
                o += row("fixture offset unmeasured",
                         strformat("u %.4f&deg; in the budget of %s: ", t.value("u_deg", 0.0), xml_escape(e.estimator).c_str()) +
                             xml_escape(t.value("basis", "")));
    }
    o += "</table>\n";

    return o;
}

}  // namespace

std::string certificate_html(const CertificateInput& in) {
    const auto& r = in.run;
    const auto& s = in.sweep;
    std::string o;
    o.reserve(8192 + in.fit_svg.size());
    o += "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>";
    o += "Misalignment certificate " + xml_escape(s.serial) + ", sweep " + std::to_string(s.id) + "</title>\n<style>";
    o += kStyle;
    o += "</style>\n</head>\n<body>\n";
    o += "<h1>Input-axis misalignment certificate</h1>\n";
    o += "<p class=\"sub\">Device <strong>" + xml_escape(s.serial) + "</strong> &middot; sweep " + std::to_string(s.id) + " of run " +
         std::to_string(r.id) + " &middot; " + xml_escape(s.finished_utc.empty() ? s.started_utc : s.finished_utc) + "</p>\n";

    // The verdict first: what the reader came for.
    o += verdict_section(in);
    o += signatures_section(in);
    o += record_section(in);
    o += estimates_section(in);
    o += reversal_section(in);
    o += "<h2>Fit</h2>\n";
    o += in.fit_svg.empty() ? std::string("<p class=\"note\">The fit cannot be drawn for this sweep.</p>\n")
                            : "<div class=\"figure\">" + in.fit_svg + "</div>\n";

    o += "<footer>Made " + xml_escape(in.issued_utc) + " by tiltbenchd " + xml_escape(in.software_version) + " (" +
         xml_escape(in.git_commit) + ")" + (in.issued_by.empty() ? "" : ", " + xml_escape(in.issued_by)) + ". The run was recorded by tiltbench " + xml_escape(r.software_version) + " (" +
         xml_escape(r.git_commit) + ") with config " + xml_escape(r.config_hash) +
         "; every raw point is at /api/v1/sweeps/" + std::to_string(r.id) + "/points.csv" +
         (in.issued_by.empty() ? "" : " there") + ".</footer>\n";
    o += "</body>\n</html>\n";
    return o;
}

std::optional<http::Response> asked_sweep(const http::Request& rq, std::int64_t& sweep_id) {
    sweep_id = 0;
    const auto v = rq.param("sweep");
    if (!v) return std::nullopt;
    const auto n = requests::id_of(*v);
    if (!n || *n < 1) return http::error(400, "bad_request", "sweep must be a sweep id, a whole number from 1");
    sweep_id = *n;
    return std::nullopt;
}

http::Response certificate_reply(CertificateInput in, const std::vector<db::PointRow>& points) {
    const auto fit = figures::sweep_svg_or_why("fit.svg", in.sweep, points, in.run.config_json);
    in.fit_svg = fit.rfind("<svg", 0) == 0 ? fit : std::string();
    in.issued_utc = db::utc_now();
    in.git_commit = tiltbench::git_commit();
    http::Response res;
    res.content_type = "text/html; charset=utf-8";
    res.body = certificate_html(in);
    res.headers.emplace_back("Content-Security-Policy", kCertificatePolicy);
    res.headers.emplace_back("X-Content-Type-Options", "nosniff");
    return res;
}

}  // namespace tiltbench::daemon
