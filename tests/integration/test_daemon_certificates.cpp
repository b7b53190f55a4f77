// Calibration certificates to ISO/IEC 17025 7.8 from the real tiltbenchd over
// real HTTP (issue 31): every field the clause asks for, the number issued
// once (the same across renders and after a restart, on every printed page
// with "page x of y"), the record by number, drafts that are not
// certificates, and an amended certificate that replaces its predecessor.
#include <gtest/gtest.h>
#include <httplib.h>
#include <sys/wait.h>

#include <cstdlib>
#include <fstream>
#include <regex>

#include "daemon_fixture.hpp"
#include "files.hpp"
#include "tiltbench/core/format.hpp"

using namespace tiltbench::testing_support;

namespace {

int run_status(const std::string& cmd) {
    const int st = std::system(cmd.c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

class Certificates : public Daemon {
protected:
    // The embedded default with a laboratory, a procedure and the instruments' calibration certificates.
    void start_lab() {
        auto j = json::parse(tiltbench::config::default_station_json());
        j["laboratory"] = {{"name", "Example Sensor Lab"},
                           {"address", "12 Gauge Street, 10115 Berlin"},
                           {"accreditation", "DAkkS D-K-00000-01-00"},
                           {"procedure", {{"id", "TB-P-017"}, {"version", "3.1"}}}};
        j["instruments"] = {{"inclinometer", {{"model", "SIM-INC"}, {"serial", "INC-42"}, {"calibration_due", "2099-01-31"},
                                              {"certificate", "PTB-2026-0815"}, {"calibrated_by", "Angle Cal GmbH"},
                                              {"calibration_u_deg", 0.01}, {"calibration_k", 2}}},
                            {"fixture", {{"model", "SIM-PLATE"}, {"serial", "FX-7"}, {"calibration_due", "2098-06-30"},
                                         {"certificate", "FX-CAL-0099"}}}};
        j["drivers"]["environment"] = {{"type", "sim"}, {"temperature_c", 21.7}, {"humidity_pct", 44.0}, {"noise_c", 0.02}};
        config_ = (dir_ / "lab.json").string();
        std::ofstream(config_) << j.dump();
        start({"--config", config_, "--virtual-time"});
    }
    // `devices` in slot order, null an empty slot.
    std::int64_t sweep(const json& extra = json::object(), json devices = json{"CT-1", "CT-2", "CT-3"}) {
        json body = {{"devices", devices}, {"lot", "L-CERT"}, {"part_number", "MA-100"}, {"profile", "quick"}, {"operator", "alice"}};
        body.update(extra);
        auto [status, r] = post("/api/v1/sweeps", body.dump());
        EXPECT_EQ(status, 202) << r.dump();
        const auto id = r.value("id", std::int64_t{0});
        wait_state(id, "completed");
        return id;
    }
    httplib::Result fetch(const std::string& path) {
        auto r = cli_->Get(path.c_str());
        EXPECT_TRUE(r) << path;
        return r;
    }
    static std::string number_of(const std::string& html) {
        std::smatch m;
        static const std::regex meta("<meta name=\"certificate-number\" content=\"([^\"]+)\">");
        return std::regex_search(html, m, meta) ? m[1].str() : std::string();
    }
    static std::string row_of(const std::string& html, const std::string& th) {
        const auto at = html.find("<th scope=\"row\">" + th + "</th><td>");
        if (at == std::string::npos) return "";
        const auto from = html.find("<td>", at) + 4;
        return html.substr(from, html.find("</td>", from) - from);
    }
    std::string config_;
};

}  // namespace

// Each field of ISO/IEC 17025 7.8.2.1, 7.8.3.1, 7.8.4.1 and 7.8.6 the
// station can state, on the certificate of a device swept for a customer.
TEST_F(Certificates, CarryEveryFieldOfClause78) {
    start_lab();
    const auto run_id = sweep({{"customer", "Acme Motion Ltd"}, {"received_date", "2026-12-01"},
                               {"item_condition", "sealed tray, no visible damage"}});
    const auto run = get("/api/v1/sweeps/" + std::to_string(run_id));
    EXPECT_EQ(run["customer"], "Acme Motion Ltd");
    EXPECT_EQ(run["received_date"], "2026-12-01");
    EXPECT_EQ(run["item_condition"], "sealed tray, no visible damage");
    auto c = fetch("/api/v1/devices/CT-2/certificate");
    ASSERT_EQ(c->status, 200) << c->body;
    const std::string& html = c->body;
    std::ofstream("screenshots/certificate-issued.html") << html;

    // a) title; b) the laboratory; number on the document and in its head.
    EXPECT_NE(html.find("<h1>Calibration certificate</h1>"), std::string::npos);
    EXPECT_NE(html.find("<strong>Example Sensor Lab</strong><br>12 Gauge Street, 10115 Berlin<br>Accreditation DAkkS D-K-00000-01-00"),
              std::string::npos);
    const auto number = number_of(html);
    EXPECT_EQ(number, "sim-station-C000001");
    EXPECT_EQ(row_of(html, "certificate number"), "<strong>" + number + "</strong>");
    // Every printed page: the number at its head and foot, and "Page x of y".
    EXPECT_NE(html.find("@top-right { content: \"Certificate " + number + "\""), std::string::npos);
    EXPECT_NE(html.find("@bottom-right { content: \"Page \" counter(page) \" of \" counter(pages)"), std::string::npos);
    // e, f) the customer and the item, its receipt and condition.
    EXPECT_EQ(row_of(html, "customer"), "Acme Motion Ltd");
    EXPECT_EQ(row_of(html, "item"), "MEMS accelerometer, serial CT-2 (part MA-100, lot L-CERT)");
    EXPECT_EQ(row_of(html, "received"), "2026-12-01");
    EXPECT_EQ(row_of(html, "condition on receipt"), "sealed tray, no visible damage");
    // c) the method and the lab's procedure with its version.
    EXPECT_NE(row_of(html, "method").find("R. K. Bhan et al."), std::string::npos);
    EXPECT_EQ(row_of(html, "procedure"), "TB-P-017, version 3.1");
    // g, h, i) dates of measurement and issue; place.
    const auto& s = run["sweeps"][1];
    EXPECT_EQ(row_of(html, "date of measurement"), s["started_utc"].get<std::string>() + " to " + s["finished_utc"].get<std::string>());
    const auto record = get("/api/v1/certificates/" + number);
    EXPECT_EQ(row_of(html, "date of issue"),
              record["issued_utc"].get<std::string>().substr(0, 10) + " (" + record["issued_utc"].get<std::string>() + ")");
    EXPECT_NE(row_of(html, "place").find("station sim-station, 12 Gauge Street"), std::string::npos);
    // 7.8.3.1 a) environmental conditions: the room sensor's reading at every point, summarised.
    EXPECT_NE(html.find("<h2>Environmental conditions</h2>"), std::string::npos);
    const auto temperature = row_of(html, "temperature");
    ASSERT_FALSE(temperature.empty());
    EXPECT_NEAR(std::stod(temperature), 21.7, 0.05) << temperature;  // the mean of 69 readings, noise 0.02 degC
    EXPECT_NE(temperature.find(" &deg;C ("), std::string::npos) << temperature;
    EXPECT_EQ(row_of(html, "relative humidity").substr(0, 10), "44.0 %RH (") << row_of(html, "relative humidity");
    EXPECT_EQ(row_of(html, "recorded"), "at 69 of the sweep's 69 points, by the simulated room sensor");
    // j, 7.8.3.1 b) results with units, U, k and coverage probability; the budget table.
    const auto det = get("/api/v1/devices/CT-2/determinations")["determinations"][0];
    EXPECT_EQ(row_of(html, "value"), tiltbench::strformat("%+.4f&deg;", det["value_deg"].get<double>()));
    EXPECT_EQ(row_of(html, "U = k u"), tiltbench::strformat("%.4f&deg; (k = %.2f)", det["U_deg"].get<double>(), det["k"].get<double>()));
    EXPECT_NE(html.find(tiltbench::strformat("coverage factor k = %.3f; expanded uncertainty U = k u<sub>c</sub> = <strong>%.4f&deg;</strong>, "
                                             "for a coverage probability of approximately 95 %%",
                                             det["k"].get<double>(), det["U_deg"].get<double>())),
              std::string::npos);
    EXPECT_NE(html.find("<td>inclinometer calibration</td><td>B</td>"), std::string::npos) << "the budget's type-B row";
    EXPECT_NE(html.find("<td>fit (type A)</td><td>A</td>"), std::string::npos) << "the budget's type-A row";
    // 7.8.4.1 b) traceability: each instrument's calibration certificate and due date.
    EXPECT_NE(html.find("<td>inclinometer (angle)</td><td>SIM-INC, serial INC-42</td><td>PTB-2026-0815</td><td>Angle Cal GmbH</td><td>2099-01-31</td>"),
              std::string::npos);
    EXPECT_NE(html.find("<td>tilt fixture</td><td>SIM-PLATE, serial FX-7</td><td>FX-CAL-0099</td><td>(not given)</td><td>2098-06-30</td>"),
              std::string::npos);
    EXPECT_NE(html.find("traceable to the SI (the radian) through the inclinometer's calibration"), std::string::npos);
    // 7.8.6 the decision rule with its risk; o) the authorisation (none signed yet: said so).
    EXPECT_NE(row_of(html, "decision rule").find("simple acceptance: pass when |E| &le; 1&deg;"), std::string::npos);
    EXPECT_EQ(row_of(html, "probability of a false accept").empty(), det["state"] != "pass");
    EXPECT_EQ(row_of(html, "authorised by"), "not authorised: no valid approving signature");
    // k) the results relate only to the item.
    EXPECT_NE(html.find("The results relate only to the item calibrated, as received."), std::string::npos);
    // The estimators that judge nothing are in an appendix labelled so, not among the results.
    const auto appendix = html.find("<h2>Appendix A: estimates not used (uninformative or failed)</h2>");
    ASSERT_NE(appendix, std::string::npos);
    for (const auto& e : run["sweeps"][1]["estimates"]) {
        const auto at = html.find("<tr><td>" + e["estimator"].get<std::string>() + "</td>");
        ASSERT_NE(at, std::string::npos) << e["estimator"];
        const bool aside = !e["ok"].get<bool>() || e.value("informative", true) == false;
        EXPECT_EQ(at > appendix, aside) << e["estimator"] << " in the wrong part";
    }
    // The record by number; its audit entry, once.
    EXPECT_EQ(record["serial"], "CT-2");
    EXPECT_EQ(record["determination_id"], det["id"]);
    EXPECT_TRUE(record["replaces"].is_null());
    EXPECT_EQ(get("/api/v1/determinations/" + std::to_string(det["id"].get<long long>()))["certificate"]["number"], number);
    EXPECT_EQ(get("/api/v1/certificates/nope-C000009", 404)["detail"], "no certificate nope-C000009 is issued");
    fetch("/api/v1/devices/CT-2/certificate");
    int issued = 0;
    const auto audit = get("/api/v1/audit");  // kept: a range-for over a part of a temporary reads freed memory
    for (const auto& a : audit["entries"])
        if (a.value("action", "") == "issue certificate " + number) ++issued;
    EXPECT_EQ(issued, 1) << audit.dump().substr(0, 1500);
}

// Issued once: every render, the document by number, and after a restart
// the same bytes; each device its own number.
TEST_F(Certificates, AreNumberedOnceTheSameAcrossRendersAndRestarts) {
    start_lab();
    sweep();
    const auto first = fetch("/api/v1/devices/CT-1/certificate")->body;
    const auto number = number_of(first);
    ASSERT_FALSE(number.empty()) << first.substr(0, 400);
    EXPECT_EQ(fetch("/api/v1/devices/CT-1/certificate")->body, first);
    EXPECT_EQ(fetch("/api/v1/certificates/" + number + "/document")->body, first);
    const auto other = number_of(fetch("/api/v1/devices/CT-3/certificate")->body);
    EXPECT_NE(other, number);
    EXPECT_FALSE(other.empty());
    d_.reset();
    start({"--config", config_, "--virtual-time"});
    EXPECT_EQ(fetch("/api/v1/devices/CT-1/certificate")->body, first) << "a restart changed the certificate";
    EXPECT_EQ(number_of(fetch("/api/v1/devices/CT-3/certificate")->body), other);
}

// A retest in the lot supersedes: its certificate is amended and names the
// one it replaces, which now shows itself withdrawn. The superseded
// determination's own sweep, never certified, gets a draft with no number.
TEST_F(Certificates, AnAmendedCertificateReplacesItsPredecessorAndADraftIsNoCertificate) {
    start_lab();
    sweep();
    const auto old = number_of(fetch("/api/v1/devices/CT-1/certificate")->body);
    ASSERT_FALSE(old.empty());
    sweep(json::object(), json{"CT-1", nullptr, nullptr});
    auto c = fetch("/api/v1/devices/CT-1/certificate");
    const auto amended = number_of(c->body);
    ASSERT_FALSE(amended.empty());
    EXPECT_NE(amended, old);
    EXPECT_NE(c->body.find("Amended certificate: it replaces certificate " + old + ", which is withdrawn"), std::string::npos);
    const auto rec = get("/api/v1/certificates/" + amended);
    EXPECT_EQ(rec["replaces"], old);
    EXPECT_EQ(get("/api/v1/certificates/" + old)["replaced_by"], amended);
    const auto withdrawn = fetch("/api/v1/certificates/" + old + "/document")->body;
    EXPECT_EQ(number_of(withdrawn), old);
    EXPECT_NE(withdrawn.find("WITHDRAWN: replaced by certificate " + amended), std::string::npos);
    // tiltbench determination show says it too.
    const auto old_det = get("/api/v1/certificates/" + old)["determination_id"].get<long long>();
    ASSERT_EQ(run_status(std::string(TILTBENCH_CLI) + " determination show " + std::to_string(old_det) + " --url http://127.0.0.1:" +
                         std::to_string(d_->port) + " > " + (dir_ / "show").string() + " 2>&1"),
              0);
    const auto shown = read_file((dir_ / "show").string());
    EXPECT_NE(shown.find("  certificate " + old + ", issued "), std::string::npos) << shown;
    EXPECT_NE(shown.find(", WITHDRAWN: replaced by " + amended + "\n"), std::string::npos) << shown;

    // CT-2's first determination was never certified; a retest supersedes it: its sweep's page is a draft.
    const auto first_sweep = get("/api/v1/devices/CT-2/history")["sweeps"][0]["sweep_id"].get<long long>();
    sweep(json::object(), json{nullptr, "CT-2", nullptr});
    const auto draft = fetch("/api/v1/devices/CT-2/certificate?sweep=" + std::to_string(first_sweep))->body;
    EXPECT_TRUE(number_of(draft).empty());
    EXPECT_NE(draft.find("DRAFT: NOT A CERTIFICATE."), std::string::npos);
    EXPECT_NE(draft.find("before a certificate was issued for it"), std::string::npos);
    EXPECT_NE(draft.find("@top-right { content: \"DRAFT: not a certificate\""), std::string::npos);
    EXPECT_EQ(row_of(draft, "certificate number"), "none: a draft");
}

// The PDF: A4 pages, each with the certificate's number and "Page x of y"
// (pdfinfo, pdftotext per page).
TEST_F(Certificates, EveryPdfPageCarriesTheNumberAndPageXOfY) {
    if (run_status("command -v chromium >/dev/null 2>&1 && command -v pdftotext >/dev/null 2>&1") != 0)
        GTEST_SKIP() << "chromium or pdftotext is not installed (.ci/setup installs them)";
    start_lab();
    sweep();
    const auto number = number_of(fetch("/api/v1/devices/CT-1/certificate")->body);
    ASSERT_FALSE(number.empty());
    const auto pdf = (dir_ / "CT-1.pdf").string();
    ASSERT_EQ(run_status(std::string(TILTBENCH_CLI) + " certificate CT-1 --pdf -o " + pdf + " --url http://127.0.0.1:" +
                         std::to_string(d_->port) + " --token-file " + (dir_ / "token").string() + " >/dev/null 2>&1"),
              0);
    ASSERT_EQ(run_status("pdfinfo " + pdf + " | sed -n 's/^Pages: *//p' > " + (dir_ / "pages").string()), 0);
    const int pages = std::stoi(read_file((dir_ / "pages").string()));
    EXPECT_GE(pages, 2) << "a full certificate takes more than one A4 page";
    for (int p = 1; p <= pages; ++p) {
        const auto txt = (dir_ / ("page" + std::to_string(p) + ".txt")).string();
        ASSERT_EQ(run_status(tiltbench::strformat("pdftotext -f %d -l %d -layout %s %s", p, p, pdf.c_str(), txt.c_str())), 0);
        const auto text = read_file(txt);
        EXPECT_NE(text.find("Certificate " + number), std::string::npos) << "page " << p << ":\n" << text.substr(0, 400);
        EXPECT_NE(text.find(tiltbench::strformat("Page %d of %d", p, pages)), std::string::npos) << "page " << p;
        EXPECT_NE(text.find("Example Sensor Lab"), std::string::npos) << "page " << p;
    }
    run_status("mkdir -p screenshots && pdftoppm -png -r 60 -f 1 -l 1 " + pdf + " screenshots/certificate-page1 >/dev/null 2>&1");
}

// tiltbench sweep start --customer --received --condition: the run records
// them (its certificates state them); a date that is no date is refused,
// naming the field, and starts nothing.
TEST_F(Certificates, TheCliStartsARunForACustomerAndRefusesADateThatIsNone) {
    start_lab();
    const std::string tail = " --url http://127.0.0.1:" + std::to_string(d_->port) + " --token-file " + (dir_ / "token").string() +
                             " >" + (dir_ / "o").string() + " 2>" + (dir_ / "e").string();
    const std::string cmd = std::string(TILTBENCH_CLI) + " sweep start --device A=CT-9 --lot L-CLI --part MA-100 --profile quick " +
                            "--no-follow --customer 'Acme Motion Ltd' --condition 'in its ESD bag'";
    EXPECT_EQ(run_status(cmd + " --received 2026-13-01" + tail), 1) << read_file((dir_ / "e").string());
    EXPECT_NE(read_file((dir_ / "e").string()).find("received_date: '2026-13-01' is not a date YYYY-MM-DD"), std::string::npos)
        << read_file((dir_ / "e").string());
    EXPECT_TRUE(get("/api/v1/sweeps")["runs"].empty()) << "a refused start left a run";
    ASSERT_EQ(run_status(cmd + " --received 2026-12-02" + tail), 0) << read_file((dir_ / "e").string());
    const auto runs = get("/api/v1/sweeps");
    ASSERT_EQ(runs["runs"].size(), 1u);
    const auto id = runs["runs"][0]["id"].get<std::int64_t>();
    const auto run = wait_state(id, "completed");
    EXPECT_EQ(run["customer"], "Acme Motion Ltd");
    EXPECT_EQ(run["received_date"], "2026-12-02");
    EXPECT_EQ(run["item_condition"], "in its ESD bag");
    const auto html = fetch("/api/v1/devices/CT-9/certificate")->body;
    EXPECT_EQ(row_of(html, "customer"), "Acme Motion Ltd");
    EXPECT_EQ(row_of(html, "condition on receipt"), "in its ESD bag");
}
