#include "certificate.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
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
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; font-size: 10pt; color: #111; max-width: 182mm; margin: 0 auto; }
h1 { font-size: 17pt; margin: 0 0 2mm; }
h2 { font-size: 12pt; margin: 5mm 0 2mm; border-bottom: 1px solid #999; }
.sub { color: #444; margin: 3mm 0 3mm; }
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
.lab { margin: 0 0 3mm; } .lab strong { font-size: 12pt; }
.banner { border: 2px solid; padding: 2mm 3mm; margin: 2mm 0; font-weight: bold; }
.banner.draft { color: #8a4b00; } .banner.withdrawn { color: #b02a1f; } .banner.amended { color: #1d4f91; }
.statement { font-weight: bold; }
.appendix { margin-top: 8mm; }
)css";

// A CSS string's content: quotes, backslashes and markup escaped (UTF-8 kept as it is).
std::string css_string(const std::string& s) {
    std::string o;
    for (unsigned char c : s) {
        if (c == '"' || c == '\\' || c == '<' || c == '>' || c == '&' || c < 0x20 || c == 0x7f) o += strformat("\\%x ", c);
        else o += static_cast<char>(c);
    }
    return o;
}

// The printed page: A4, the laboratory and the certificate's number at the
// top of every page, "Page x of y" at its foot (CSS paged media margin boxes).
std::string page_style(const CertificateInput& in, const json& lab) {
    const std::string id = in.certificate ? "Certificate " + in.certificate->number : std::string("DRAFT: not a certificate");
    const std::string name = lab.is_object() ? lab.value("name", "") : "";
    return "@page { size: A4; margin: 18mm 14mm 16mm; "
           "@top-left { content: \"" + css_string(name) + "\"; font-size: 8pt; color: #444; } "
           "@top-right { content: \"" + css_string(id) + "\"; font-size: 8pt; color: #444; } "
           "@bottom-right { content: \"Page \" counter(page) \" of \" counter(pages); font-size: 8pt; color: #444; } "
           "@bottom-left { content: \"" + css_string(id) + "\"; font-size: 8pt; color: #444; } }\n";
}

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
    std::string o = "<h2>Authorisation and signatures</h2>\n";
    const CertificateInput::Signed* approving = nullptr;  // the latest, if it approves and still matches
    if (!in.signatures.empty() && in.signatures.back().row.meaning == db::SignatureMeaning::approved && in.signatures.back().valid)
        approving = &in.signatures.back();
    o += "<table>\n" +
         row("authorised by", approving ? "<strong>" + xml_escape(approving->row.printed_name) + "</strong> (" +
                                              xml_escape(approving->row.role) + "), signed " + xml_escape(approving->row.signed_utc)
                                        : std::string("not authorised: no valid approving signature")) +
         "</table>\n";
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

// Every estimate with u, k and U = k u (GUM), and what E means; in the
// appendix (`appendix`), the ones that failed or carry no information, which
// judge nothing and are shown only so that nothing computed is hidden.
std::string estimates_section(const CertificateInput& in, bool appendix) {
    std::string rows;
    for (const auto& e : in.estimates) {
        const bool aside = !e.ok || (e.informative && !*e.informative);
        if (aside != appendix) continue;
        const auto x = expanded_uncertainty(e);
        std::string notes = x ? x->basis : std::string("failed");
        if (e.informative && !*e.informative) notes += "; uninformative (never judges)";
        for (const auto& f : e.flag_list())
            if (f != "uninformative") notes += "; " + f;
        if (!e.ok) {  // the estimator's own word on why
            const auto result = json::parse(e.result_json, nullptr, false);
            const auto why = result.is_object() ? result.find("error") : result.end();
            if (why != result.end() && why->is_string()) notes += ": " + why->get<std::string>();
        }
        rows += "<tr><td>" + xml_escape(e.estimator) + "</td><td class=\"num\">" + (e.ok ? deg(e.misalignment_deg) : "&mdash;") +
                "</td><td class=\"num\">" + (e.ok && e.uncertainty_deg ? strformat("%.4f&deg;", *e.uncertainty_deg) : "&mdash;") +
                "</td><td class=\"num\">" + (x ? strformat("%.2f", x->k) : "&mdash;") + "</td><td class=\"num\">" +
                (x ? strformat("%.4f&deg;", x->expanded_u_deg) : "&mdash;") + "</td><td>" + xml_escape(notes) + "</td></tr>\n";
    }
    if (appendix && rows.empty()) return "";
    const char* head = "<table>\n<thead><tr><th>estimator</th><th class=\"num\">E</th><th class=\"num\">u(E)</th>"
                       "<th class=\"num\">k</th><th class=\"num\">U = k u</th><th>basis of k; notes</th></tr></thead>\n<tbody>\n";
    if (appendix)
        return std::string("<section class=\"appendix\">\n<h2>Appendix A: estimates not used (uninformative or failed)</h2>\n"
                           "<p class=\"note\">These estimators ran on the same points but failed, or their uncertainty "
                           "is too large to say anything about the item; they judge nothing and are not results of "
                           "this certificate.</p>\n") + head + rows + "</tbody>\n</table>\n</section>\n";
    return std::string("<h2>Results by each estimator</h2>\n") + head + rows +
           "</tbody>\n</table>\n<p class=\"note\">E: the tilt of the sensing axis from the mounting surface in the tilt plane, "
           "as the device was mounted: the phase in V = A + B sin(&theta; + &phi;0 + E); a reversal's E is the device's own, "
           "the fixture's offset taken out by the 180&deg; pair. u: 1&sigma; standard uncertainty; U = k u, a coverage "
           "probability of about 95 % (GUM). The verdict above is made from the determination's result only.</p>\n";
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

// A config text, or what to print when the station's config does not give it.
std::string given(const json& block, const char* key, const char* missing = "(not given)") {
    const std::string v = block.is_object() ? block.value(key, "") : "";
    return v.empty() ? std::string(missing) : xml_escape(v);
}

// The laboratory that issues it, and what this document is: its number and
// date of issue, amended (it replaces one), withdrawn (replaced), or a draft.
std::string heading_section(const CertificateInput& in, const json& lab) {
    std::string o = "<h1>Calibration certificate</h1>\n<p class=\"lab\">";
    if (lab.is_object() && !lab.value("name", "").empty()) {
        o += "<strong>" + xml_escape(lab.value("name", "")) + "</strong>";
        if (!lab.value("address", "").empty()) o += "<br>" + xml_escape(lab.value("address", ""));
        if (!lab.value("accreditation", "").empty()) o += "<br>Accreditation " + xml_escape(lab.value("accreditation", ""));
    } else {
        o += "Laboratory: (not given: the station config has no \"laboratory\")";
    }
    o += "</p>\n<table>\n";
    if (in.certificate) {
        const auto& c = *in.certificate;
        o += row("certificate number", "<strong>" + xml_escape(c.number) + "</strong>");
        o += row("date of issue", xml_escape(c.issued_utc.substr(0, 10)) + " (" + xml_escape(c.issued_utc) + ")");
        o += row("issued by", xml_escape(c.issued_by.empty() ? "(a reader not signed in)" : c.issued_by) + " at station " + xml_escape(in.run.station));
    } else {
        o += row("certificate number", "none: a draft");
    }
    o += "</table>\n";
    if (!in.certificate)
        o += "<p class=\"banner draft\">DRAFT: NOT A CERTIFICATE. " + xml_escape(in.draft_reason) + "</p>\n";
    else if (!in.certificate->replaces.empty())
        o += "<p class=\"banner amended\">Amended certificate: it replaces certificate " + xml_escape(in.certificate->replaces) +
             ", which is withdrawn (ISO/IEC 17025 7.8.8).</p>\n";
    if (in.certificate && !in.certificate->replaced_by.empty())
        o += "<p class=\"banner withdrawn\">WITHDRAWN: replaced by certificate " + xml_escape(in.certificate->replaced_by) +
             ". This certificate is no longer valid.</p>\n";
    return o;
}

// Whom for and what: the customer, the item, its receipt and condition (7.8.2.1 e, f).
std::string item_section(const CertificateInput& in) {
    const auto& r = in.run;
    const auto& rc = r.receipt;
    const auto or_not = [](const std::string& v) { return v.empty() ? std::string("(not given)") : xml_escape(v); };
    return "<h2>Customer and item</h2>\n<table>\n" + row("customer", or_not(rc.customer)) +
           row("item", "MEMS accelerometer, serial " + xml_escape(in.sweep.serial) + " (part " +
                           xml_escape(r.part_number.empty() ? "(none)" : r.part_number) + ", lot " +
                           xml_escape(r.lot.empty() ? "(none)" : r.lot) + ")") +
           row("received", or_not(rc.received_date)) + row("condition on receipt", or_not(rc.condition)) + "</table>\n";
}

// How it was measured, where and when (7.8.2.1 c, g, h, i).
std::string method_section(const CertificateInput& in, const json& lab) {
    const auto& r = in.run;
    const json procedure = lab.is_object() ? lab.value("procedure", json::object()) : json::object();
    std::string proc = given(procedure, "id", "(not given: the station config's laboratory names no procedure)");
    if (procedure.is_object() && !procedure.value("version", "").empty()) proc += ", version " + xml_escape(procedure.value("version", ""));
    std::string swept = xml_escape(in.sweep.started_utc) + " to " + xml_escape(in.sweep.finished_utc.empty() ? "(not finished)" : in.sweep.finished_utc);
    if (in.partner) swept += "; its reversal partner " + xml_escape(in.partner->started_utc) + " to " + xml_escape(in.partner->finished_utc);
    std::string judged = "&mdash;";
    if (in.determination)
        judged = xml_escape(db::to_string(in.determination->quantity)) + " by " +
                 xml_escape(in.determination->estimator.empty() ? "(none)" : in.determination->estimator) + ", " +
                 db::to_string(in.determination->kind) + " plan";
    return "<h2>Method</h2>\n<table>\n" +
           row("method", "Input-axis misalignment by tilting the item in gravity and fitting its output against the "
                         "inclinometer's angle: R. K. Bhan et al., &ldquo;An Improved Analytical Approach for Estimation of "
                         "Misalignment Error of Sensing Axis in MEMS Accelerometers using Simple Tilt Measurements&rdquo;, "
                         "Sensors &amp; Transducers, 2015") +
           row("procedure", proc) + row("result judged", judged) +
           row("tilt profile", xml_escape(r.profile) + strformat(", %d points", in.sweep.points)) +
           row("date of measurement", swept) +
           row("place", "station " + xml_escape(r.station) + (lab.is_object() && !lab.value("address", "").empty()
                                                                  ? ", " + xml_escape(lab.value("address", "")) : "")) +
           "</table>\n";
}

// Temperature and humidity during the sweep (7.8.3.1 a): one reading per point by the station's
// environment sensor (its make and model as the run's config has them).
std::string environment_section(const CertificateInput& in, const json& config) {
    const auto& t = in.room.temperature_c;
    const auto& h = in.room.humidity_pct;
    std::string o = "<h2>Environmental conditions</h2>\n";
    if (t.n == 0)
        return o + "<p class=\"note\">Not recorded: the station had no environment sensor during this sweep "
                   "(temperature and humidity are not stated for this measurement).</p>\n";
    const json drivers = config.is_object() ? config.value("drivers", json::object()) : json::object();
    const json sensor = drivers.is_object() ? drivers.value("environment", json::object()) : json::object();
    const std::string make = given(sensor, "make", ""), model = given(sensor, "model", "(model not given)");
    const std::string by = sensor.is_object() && sensor.value("type", "") == "sim" ? std::string("the simulated room sensor")
                                                                                   : make + (make.empty() ? "" : " ") + model;
    o += "<table>\n" + row("temperature", strformat("%.1f &deg;C (%.1f to %.1f &deg;C)", t.mean(), t.min, t.max)) +
         row("relative humidity", h.n ? strformat("%.1f %%RH (%.1f to %.1f %%RH)", h.mean(), h.min, h.max)
                                      : std::string("not measured by the sensor")) +
         row("recorded", strformat("at %d of the sweep's %d points, by ", t.n, in.room.points) + by) + "</table>\n";
    return o;
}

// The judged estimate's budget (GUM): each term, u_c, the effective degrees of freedom, k, U, coverage.
std::string budget_section(const CertificateInput& in) {
    std::string o = "<h2>Measurement uncertainty</h2>\n";
    const db::EstimateRow* judged = nullptr;
    const std::string name = in.determination ? in.determination->estimator : in.verdict ? in.verdict->estimator : "";
    for (const auto& e : in.estimates)
        if (e.estimator == name) judged = &e;
    const auto result = judged ? json::parse(judged->result_json, nullptr, false) : json();
    const auto b = result.is_object() ? result.find("budget") : result.end();
    if (!judged || b == result.end() || !b->is_object()) {
        const auto x = judged ? expanded_uncertainty(*judged) : std::nullopt;
        return o + "<p class=\"note\">" +
               (x ? strformat("U = %.4f&deg; (k = %.2f, %s), coverage probability about 95 %%; no itemised budget is recorded for %s.",
                              x->expanded_u_deg, x->k, xml_escape(x->basis).c_str(), xml_escape(name).c_str())
                  : std::string("No uncertainty budget is recorded for this result.")) +
               "</p>\n";
    }
    o += "<table>\n<thead><tr><th>term</th><th>type</th><th class=\"num\">u</th><th class=\"num\">c</th>"
         "<th class=\"num\">|c u|</th><th class=\"num\">dof</th><th>basis</th></tr></thead>\n<tbody>\n";
    for (const auto& t : b->value("terms", json::array())) {
        if (!t.is_object()) continue;
        const auto* u = number_at(t, "u_deg");
        const auto* c = number_at(t, "sensitivity");
        const auto* dof = number_at(t, "dof");
        const double cu = u && c ? std::fabs(u->get<double>() * c->get<double>()) : 0.0;
        o += "<tr><td>" + xml_escape(t.value("name", "")) + "</td><td>" + xml_escape(t.value("type", "")) + "</td><td class=\"num\">" +
             (u ? strformat("%.4f&deg;", u->get<double>()) : "&mdash;") + "</td><td class=\"num\">" +
             (c ? strformat("%g", c->get<double>()) : "&mdash;") + "</td><td class=\"num\">" + strformat("%.4f&deg;", cu) +
             "</td><td class=\"num\">" + (dof ? strformat("%.0f", dof->get<double>()) : std::string("&infin;")) + "</td><td>" +
             xml_escape(t.value("basis", "")) + "</td></tr>\n";
    }
    const auto* uc = number_at(*b, "combined_u_deg");
    const auto* k = number_at(*b, "coverage_factor");
    const auto* U = number_at(*b, "expanded_u_deg");
    const auto* nu = number_at(*b, "effective_dof");
    o += "</tbody>\n</table>\n<p>" +
         strformat("Combined standard uncertainty u<sub>c</sub> = %.4f&deg; on %s effective degrees of freedom "
                   "(Welch&ndash;Satterthwaite); coverage factor k = %.3f; expanded uncertainty U = k u<sub>c</sub> = "
                   "<strong>%.4f&deg;</strong>, for a coverage probability of approximately 95 %% (GUM, JCGM 100:2008).",
                   uc ? uc->get<double>() : 0.0, nu ? strformat("%.0f", nu->get<double>()).c_str() : "infinitely many",
                   k ? k->get<double>() : 0.0, U ? U->get<double>() : 0.0) +
         " Budget of " + xml_escape(name) + ".</p>\n";
    return o;
}

// The instruments the result is traceable through (7.8.4.1 b, 6.5): their calibration certificates and due dates.
std::string traceability_section(const CertificateInput& in, const json& config) {
    const auto& r = in.run;
    const json instruments = config.is_object() ? config.value("instruments", json::object()) : json::object();
    std::string o = "<h2>Metrological traceability</h2>\n<table>\n<thead><tr><th>instrument</th><th>model, serial</th>"
                    "<th>calibration certificate</th><th>calibrated by</th><th>calibration due</th></tr></thead>\n<tbody>\n";
    bool all_stated = true;
    for (const auto& [what, key, ins] : {std::tuple{"inclinometer (angle)", "inclinometer", &r.inclinometer},
                                         std::tuple{"tilt fixture", "fixture", &r.fixture_instrument}}) {
        const json block = instruments.is_object() ? instruments.value(key, json::object()) : json::object();
        const bool stated = block.is_object() && !block.value("certificate", "").empty();
        all_stated = all_stated && (stated || std::string(key) == "fixture");
        o += "<tr><td>" + std::string(what) + "</td><td>" + xml_escape(ins->model.empty() ? "(not given)" : ins->model) +
             (ins->serial.empty() ? "" : ", serial " + xml_escape(ins->serial)) + "</td><td>" + given(block, "certificate") +
             "</td><td>" + given(block, "calibrated_by") + "</td><td>" +
             (ins->calibration_due.empty() ? std::string("(not given)") : xml_escape(ins->calibration_due)) + "</td></tr>\n";
    }
    o += "</tbody>\n</table>\n<p class=\"note\">";
    o += all_stated ? "The angle, and so the result, is traceable to the SI (the radian) through the inclinometer's calibration "
                      "named above; the output voltage enters only as a ratio (the fit's amplitude), so its scale cancels."
                    : "Traceability is not stated: the station's instruments config names no calibration certificate for "
                      "the inclinometer.";
    if (!r.calibration_override.empty()) o += " The run went ahead with a calibration overdue: " + xml_escape(r.calibration_override) + ".";
    return o + "</p>\n";
}

// What the results mean and how the document may be used (7.8.2.1 k, 7.8.2.2).
std::string statements_section() {
    return "<h2>Statements</h2>\n<p class=\"statement\">The results relate only to the item calibrated, as received.</p>\n"
           "<p>This certificate shall not be reproduced except in full without the written approval of the laboratory. "
           "Every raw point of the measurement is kept with its record.</p>\n";
}

}  // namespace

std::string certificate_html(const CertificateInput& in) {
    const auto& r = in.run;
    const auto& s = in.sweep;
    const auto config = json::parse(r.config_json, nullptr, false);
    const json lab = config.is_object() ? config.value("laboratory", json(nullptr)) : json(nullptr);
    std::string o;
    o.reserve(16384 + in.fit_svg.size());
    o += "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
    if (in.certificate) o += "<meta name=\"certificate-number\" content=\"" + xml_escape(in.certificate->number) + "\">\n";
    o += "<title>" + std::string(in.certificate ? "Calibration certificate " + xml_escape(in.certificate->number) + ": "
                                                 : "Draft certificate: ") +
         xml_escape(s.serial) + ", sweep " + std::to_string(s.id) + "</title>\n<style>";
    o += page_style(in, lab);
    o += kStyle;
    o += "</style>\n</head>\n<body>\n";
    o += heading_section(in, lab);
    o += "<p class=\"sub\">Device <strong>" + xml_escape(s.serial) + "</strong> &middot; sweep " + std::to_string(s.id) + " of run " +
         std::to_string(r.id) + " &middot; " + xml_escape(s.finished_utc.empty() ? s.started_utc : s.finished_utc) + "</p>\n";
    o += item_section(in);
    // The verdict first of the results: what the reader came for.
    o += verdict_section(in);
    o += signatures_section(in);
    o += method_section(in, lab);
    o += record_section(in);
    o += environment_section(in, config);
    o += estimates_section(in, false);
    o += budget_section(in);
    o += traceability_section(in, config);
    o += reversal_section(in);
    o += "<h2>Fit</h2>\n";
    o += in.fit_svg.empty() ? std::string("<p class=\"note\">The fit cannot be drawn for this sweep.</p>\n")
                            : "<div class=\"figure\">" + in.fit_svg + "</div>\n";
    o += statements_section();
    o += estimates_section(in, true);
    o += std::string("<footer>") + (in.certificate ? "Issued " + xml_escape(in.certificate->issued_utc) : "Draft made " + xml_escape(in.made_utc)) +
         "; shown by tiltbenchd " + xml_escape(in.software_version) + " (" + xml_escape(in.git_commit) + ")" +
         (in.issued_by.empty() ? "" : ", " + xml_escape(in.issued_by)) + ". The run was recorded by tiltbench " +
         xml_escape(r.software_version) + " (" + xml_escape(r.git_commit) + ") with config " + xml_escape(r.config_hash) +
         "; every raw point is at /api/v1/sweeps/" + std::to_string(r.id) + "/points.csv" + (in.issued_by.empty() ? "" : " there") +
         ". End of certificate.</footer>\n";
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

namespace {

// Mean, least and most of the readings the points have.
CertificateInput::Room room_of(const std::vector<db::PointRow>& points) {
    CertificateInput::Room m;
    m.points = static_cast<int>(points.size());
    for (const auto& p : points) {
        if (p.temperature_c) m.temperature_c.add(*p.temperature_c);
        if (p.humidity_pct) m.humidity_pct.add(*p.humidity_pct);
    }
    return m;
}

}  // namespace

http::Response certificate_reply(CertificateInput in, const std::vector<db::PointRow>& points) {
    in.room = room_of(points);
    const auto fit = figures::sweep_svg_or_why("fit.svg", in.sweep, points, in.run.config_json);
    in.fit_svg = fit.rfind("<svg", 0) == 0 ? fit : std::string();
    in.made_utc = db::utc_now();
    in.git_commit = tiltbench::git_commit();
    http::Response res;
    res.content_type = "text/html; charset=utf-8";
    res.body = certificate_html(in);
    res.headers.emplace_back("Content-Security-Policy", kCertificatePolicy);
    res.headers.emplace_back("X-Content-Type-Options", "nosniff");
    return res;
}

}  // namespace tiltbench::daemon
