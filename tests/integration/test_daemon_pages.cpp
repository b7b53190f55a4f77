// What people look at, over real HTTP from the real tiltbenchd: the records'
// figures (lot histogram, device history, part trend), the certificate (and
// through the CLI, its PDF), and the web page's documents and assets with
// their Content-Security-Policy. The page's behaviour in a browser is
// tests/web/station.test.mjs.
#include <gtest/gtest.h>
#include <httplib.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "daemon_fixture.hpp"
#include "files.hpp"
#include "tiltbench/core/format.hpp"

using namespace tiltbench::testing_support;

namespace {

std::string read(const fs::path& p) { return read_file(p.string()); }

std::size_t count(const std::string& s, const std::string& what) {
    std::size_t n = 0;
    for (auto p = s.find(what); p != std::string::npos; p = s.find(what, p + 1)) ++n;
    return n;
}

class Pages : public Daemon {
protected:
    // Two lots of three devices, then one device retested in the second lot.
    void sweep_two_lots() {
        for (const auto& [lot, prefix] : {std::pair{"L-1", "P1-"}, {"L-2", "P2-"}}) {
            auto body = json::parse(sweep_body("quick", prefix));
            body["lot"] = lot;
            auto [status, r] = post("/api/v1/sweeps", body.dump());
            ASSERT_EQ(status, 202) << r.dump();
            wait_state(r["id"].get<std::int64_t>(), "completed");
        }
        auto [status, r] = post("/api/v1/sweeps",
                                json{{"devices", {"P2-7"}}, {"lot", "L-2"}, {"part_number", "MA-100"}, {"profile", "quick"}}.dump());
        ASSERT_EQ(status, 202) << r.dump();
        wait_state(r["id"].get<std::int64_t>(), "completed");
    }
    httplib::Result fetch(const std::string& path) {
        auto r = cli_->Get(path.c_str());
        EXPECT_TRUE(r) << path;
        return r;
    }
};

}  // namespace

// The records' figures are SVG of the stored numbers: the histogram counts
// each device of the lot once (its latest sweep), the history has one mark
// per sweep with its ±u bar, the trend one lot per category in time order.
TEST_F(Pages, RecordFiguresDrawTheStoredNumbers) {
    start();
    sweep_two_lots();
    const auto stats = get("/api/v1/lots/L-2");
    ASSERT_EQ(stats["devices"], 3);
    auto h = fetch("/api/v1/lots/L-2/plots/histogram.svg");
    ASSERT_EQ(h->status, 200) << h->body;
    EXPECT_EQ(h->get_header_value("Content-Type"), "image/svg+xml");
    EXPECT_NE(h->body.find("lot L-2: misalignment E of its devices"), std::string::npos);
    EXPECT_NE(h->body.find("3 devices (latest determination each), spec |E| &lt;= 1 deg: 0 outside"), std::string::npos);
    EXPECT_NE(h->body.find("spec +1 deg"), std::string::npos);
    // Another estimator by name; a wrong one is refused as the statistics refuse it.
    auto hh = fetch("/api/v1/lots/L-2/plots/histogram.svg?estimator=harmonic_fit");
    ASSERT_EQ(hh->status, 200);
    EXPECT_NE(hh->body.find("E by harmonic_fit (deg)"), std::string::npos);
    EXPECT_EQ(hh->body.find("spec +1 deg"), std::string::npos);  // the limit judges sine_fit's E, not this one's
    EXPECT_EQ(get("/api/v1/lots/L-2/plots/histogram.svg?estimator=pie", 400)["error"], "bad_request");

    // P2-7: swept twice in L-2; both sweeps in its history, oldest first.
    const auto history = get("/api/v1/devices/P2-7/history");
    ASSERT_EQ(history["sweeps"].size(), 2u);
    auto d = fetch("/api/v1/devices/P2-7/plots/history.svg");
    ASSERT_EQ(d->status, 200) << d->body;
    EXPECT_NE(d->body.find("P2-7: misalignment E over its sweeps"), std::string::npos);
    EXPECT_NE(d->body.find("2 sweeps, spec |E| &lt;= 1 deg"), std::string::npos);
    const auto older = history["sweeps"][1]["run_id"].get<int>(), newer = history["sweeps"][0]["run_id"].get<int>();
    const auto at_old = d->body.find(">" + std::to_string(older) + " "), at_new = d->body.find(">" + std::to_string(newer) + " ");
    ASSERT_NE(at_old, std::string::npos);
    ASSERT_NE(at_new, std::string::npos);
    EXPECT_LT(at_old, at_new);  // time order along x
    EXPECT_EQ(get("/api/v1/devices/NOPE/plots/history.svg", 404)["error"], "not_found");

    auto t = fetch("/api/v1/parts/MA-100/plots/trend.svg");
    ASSERT_EQ(t->status, 200) << t->body;
    const auto trend = get("/api/v1/parts/MA-100/lots");
    ASSERT_EQ(trend["lots"].size(), 2u);
    const double centre = (trend["lots"][0]["mean_deg"].get<double>() + trend["lots"][1]["mean_deg"].get<double>()) / 2;
    EXPECT_NE(t->body.find(tiltbench::strformat("centre %+.4f deg", centre)), std::string::npos) << t->body.substr(0, 600);
    EXPECT_LT(t->body.find(">L-1</text>"), t->body.find(">L-2</text>"));
    EXPECT_EQ(count(t->body, ">100 %</text>"), 2u);  // every device passed: the yield above each lot
}

// The certificate: the sweep's record, each estimate with U = k u and k's
// basis, the verdict with its rule, the fit inline; self-contained HTML with
// a policy that allows no script. ?sweep picks an older sweep.
TEST_F(Pages, TheCertificateCarriesTheRecordTheEstimatesWithUAndTheVerdict) {
    start();
    sweep_two_lots();
    auto c = fetch("/api/v1/devices/P2-7/certificate");
    ASSERT_EQ(c->status, 200) << c->body;
    EXPECT_EQ(c->get_header_value("Content-Type"), "text/html; charset=utf-8");
    EXPECT_EQ(c->get_header_value("Content-Security-Policy"), "default-src 'none'; style-src 'unsafe-inline'; img-src data:");
    const auto& html = c->body;
    const auto history = get("/api/v1/devices/P2-7/history");
    const auto latest = history["sweeps"][0]["sweep_id"].get<int>();
    EXPECT_NE(html.find("sweep " + std::to_string(latest) + " of run"), std::string::npos);
    EXPECT_EQ(html.find("<script"), std::string::npos);
    EXPECT_NE(html.find("@page { size: A4;"), std::string::npos);
    const auto run = get("/api/v1/sweeps/" + std::to_string(history["sweeps"][0]["run_id"].get<int>()));
    const auto& sweep = run["sweeps"][0];
    for (const char* field : {"inclinometer", "fixture", "station", "lot", "part", "operator", "profile"})
        EXPECT_NE(html.find(std::string("<th scope=\"row\">") + field + "</th>"), std::string::npos) << field;
    EXPECT_NE(html.find(run["config_hash"].get<std::string>()), std::string::npos);
    EXPECT_NE(html.find(run["software_version"].get<std::string>()), std::string::npos);
    // The device's determination is the verdict: its state, plan, value with u, U and k (sine_fit's budget), the rule.
    const auto& d = run["determinations"][0];
    ASSERT_EQ(d["serial"], "P2-7");
    EXPECT_NE(html.find(d["state"] == "pass" ? "verdict pass\">PASS" : "verdict fail\">FAIL"), std::string::npos);
    EXPECT_NE(html.find(tiltbench::strformat("determination</th><td>%lld: single plan", d["id"].get<long long>())), std::string::npos);
    EXPECT_NE(html.find(tiltbench::strformat("U = k u</th><td>%.4f&deg; (k = %.2f)", d["U_deg"].get<double>(), d["k"].get<double>())),
              std::string::npos);
    EXPECT_EQ(d["U_deg"], sweep["verdict"]["expanded_uncertainty_deg"]);  // the budget of the sweep's judged estimate
    EXPECT_NE(html.find("decision rule</th><td>simple acceptance: pass when |E| &le; 1&deg;"), std::string::npos);
    EXPECT_EQ(html.find("probability of a false accept</th><td>") != std::string::npos, d["state"] == "pass");
    // No pair has measured the fixture's offset: the certificate says its bound is in the budget.
    EXPECT_NE(html.find("fixture offset unmeasured</th><td>u 0.1155&deg; in the budget of sine_fit: not subtracted"), std::string::npos);
    for (const auto& e : sweep["estimates"]) {
        const auto name = e["estimator"].get<std::string>();
        const auto at = html.find("<tr><td>" + name + "</td>");
        ASSERT_NE(at, std::string::npos) << name;
        const auto line = html.substr(at, html.find("</tr>", at) - at);
        if (!e["ok"].get<bool>()) {  // analytical_fit on the symmetric quick arc: no +1 g flip point
            EXPECT_NE(line.find("&mdash;"), std::string::npos) << line;
            EXPECT_NE(line.find("failed"), std::string::npos) << line;
            continue;
        }
        EXPECT_NE(line.find(tiltbench::strformat("%+.4f&deg;", e["misalignment_deg"].get<double>())), std::string::npos) << line;
        const auto& r = e["result"];
        if (r.contains("budget")) {
            EXPECT_NE(line.find(tiltbench::strformat("%.4f&deg;", r["budget"]["expanded_u_deg"].get<double>())), std::string::npos) << line;
        } else if (r.contains("coverage_factor_95")) {  // a fit: Student's t on its residual degrees of freedom
            const double k = r["coverage_factor_95"].get<double>();
            EXPECT_NE(line.find(tiltbench::strformat("%.2f</td>", k)), std::string::npos) << line;
            EXPECT_NE(line.find(tiltbench::strformat("t(0.975) on %d residual degrees of freedom", r["residual_dof"].get<int>())),
                      std::string::npos) << line;
            EXPECT_NE(line.find(tiltbench::strformat("%.4f&deg;", k * e["uncertainty_deg"].get<double>())), std::string::npos) << line;
        } else {  // a derivative method: k = 2
            EXPECT_NE(line.find("k = 2 (normal"), std::string::npos) << line;
        }
    }
    EXPECT_EQ(count(html, "<svg"), 1u);  // the fit, inline
    // No environment sensor on this station: said, not left out.
    EXPECT_NE(html.find("Not recorded: the station had no environment sensor during this sweep"), std::string::npos);
    // An older sweep by id; wrong ids named.
    const auto earlier = history["sweeps"][1]["sweep_id"].get<int>();
    auto old = fetch("/api/v1/devices/P2-7/certificate?sweep=" + std::to_string(earlier));
    ASSERT_EQ(old->status, 200);
    EXPECT_NE(old->body.find("sweep " + std::to_string(earlier) + " of run"), std::string::npos);
    EXPECT_EQ(get("/api/v1/devices/P2-7/certificate?sweep=1", 404)["detail"], "device 'P2-7' has no sweep 1");
    EXPECT_EQ(get("/api/v1/devices/P2-7/certificate?sweep=x", 400)["error"], "bad_request");
}

// The second sweep of a reversal pair: its certificate names the partner,
// judges by the reversal, and shows the fixture offset the pair measured.
TEST_F(Pages, AReversalPairsCertificateShowsItsPartnerAndTheOffsetThePairMeasured) {
    start();
    auto [s0, r0] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(s0, 202) << r0.dump();
    wait_state(r0["id"].get<std::int64_t>(), "completed");
    auto second = json::parse(sweep_body());
    second["orientation"] = 180;
    second["partner"] = r0["id"];
    auto [s1, r1] = post("/api/v1/sweeps", second.dump());
    ASSERT_EQ(s1, 202) << r1.dump();
    const auto run = wait_state(r1["id"].get<std::int64_t>(), "completed");
    const auto fixture = get("/api/v1/fixture");
    ASSERT_TRUE(fixture["current"].is_object()) << fixture.dump();
    auto c = fetch("/api/v1/devices/MA7/certificate");
    ASSERT_EQ(c->status, 200);
    const auto& html = c->body;
    EXPECT_NE(html.find("sweep " + std::to_string(run["sweeps"][1]["id"].get<int>()) + " of run"), std::string::npos);
    EXPECT_NE(html.find("quantity judged</th><td>E (from reversal)"), std::string::npos);
    EXPECT_NE(html.find(tiltbench::strformat("sweeps used</th><td>%d, %d", run["sweeps"][1]["partner_sweep_id"].get<int>(),
                                             run["sweeps"][1]["id"].get<int>())),
              std::string::npos);
    EXPECT_NE(html.find("<tr><td>reversal</td>"), std::string::npos);
    EXPECT_NE(html.find(tiltbench::strformat("reversal partner</th><td>sweep %d (run %d) at 0&deg;",
                                             run["sweeps"][1]["partner_sweep_id"].get<int>(), r0["id"].get<int>())),
              std::string::npos);
    EXPECT_NE(html.find(tiltbench::strformat("fixture offset measured</th><td>%+.4f&deg; &plusmn; %.4f&deg;",
                                             fixture["current"]["offset_deg"].get<double>(),
                                             fixture["current"]["uncertainty_deg"].get<double>())),
              std::string::npos);
    EXPECT_NE(html.find("over 3 devices"), std::string::npos);
}

// tiltbench certificate writes the HTML the service serves, and with --pdf an
// A4 PDF through headless Chromium; a missing Chromium is said, the HTML kept.
TEST_F(Pages, TheCliWritesTheCertificateAsHtmlAndAsPdf) {
    start();
    auto [status, r] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(status, 202);
    wait_state(r["id"].get<std::int64_t>(), "completed");
    const auto cli = [&](const std::string& args, const std::string& env = "") {
        const std::string cmd = env + std::string(TILTBENCH_CLI) + " certificate " + args + " --url http://127.0.0.1:" +
                                std::to_string(d_->port) + " --token-file " + (dir_ / "token").string() + " >" +
                                (dir_ / "o").string() + " 2>" + (dir_ / "e").string();
        const int st = std::system(cmd.c_str());
        return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    };
    const auto html_path = dir_ / "MA7.html";
    ASSERT_EQ(cli("MA7 -o " + html_path.string()), 0) << read(dir_ / "e");
    const auto html = read(html_path);
    EXPECT_NE(html.find("Device <strong>MA7</strong>"), std::string::npos);
    EXPECT_EQ(read(dir_ / "o"), "wrote " + html_path.string() + " (HTML, " + std::to_string(html.size()) + " bytes)\n");
    EXPECT_EQ(cli("ZZ9 -o " + (dir_ / "x.html").string()), 1);
    EXPECT_NE(read(dir_ / "e").find("ZZ9"), std::string::npos);
    EXPECT_FALSE(fs::exists(dir_ / "x.html"));

    if (std::system("command -v chromium >/dev/null 2>&1") != 0) GTEST_SKIP() << "chromium is not installed (.ci/setup installs it)";
    const auto pdf_path = dir_ / "MA7.pdf";
    ASSERT_EQ(cli("MA7 --pdf -o " + pdf_path.string()), 0) << read(dir_ / "e");
    const auto pdf = read(pdf_path);
    EXPECT_EQ(pdf.rfind("%PDF-", 0), 0u);
    EXPECT_GT(pdf.size(), 20000u);
    EXPECT_NE(pdf.find("/MediaBox [0 0 594.95996 841.91998]"), std::string::npos) << "not A4 (210 x 297 mm = 595 x 842 pt)";
    EXPECT_FALSE(fs::exists(dir_ / "MA7.pdf.html"));  // the intermediate HTML is gone
    EXPECT_EQ(cli("MA7 --pdf -o " + (dir_ / "n.pdf").string(), "PATH=/nonexistent "), 2);
    EXPECT_NE(read(dir_ / "e").find("--pdf prints through headless Chromium (apt-get install chromium)"), std::string::npos);
    EXPECT_TRUE(fs::exists(dir_ / "n.pdf.html"));
}

// The web page: one document for each page path, its script and style from
// the binary, all under a policy without inline script; unknown assets 404.
TEST_F(Pages, ThePageAndItsAssetsAreServedUnderAPolicyWithoutInlineScript) {
    start();
    for (const char* path : {"/", "/runs/1", "/devices/A001", "/lots/L-1", "/parts/MA-100", "/review"}) {
        auto r = fetch(path);
        ASSERT_EQ(r->status, 200) << path;
        EXPECT_EQ(r->get_header_value("Content-Type"), "text/html; charset=utf-8") << path;
        const auto csp = r->get_header_value("Content-Security-Policy");
        EXPECT_NE(csp.find("script-src 'self'"), std::string::npos) << csp;
        EXPECT_EQ(csp.find("unsafe"), std::string::npos) << csp;
        EXPECT_NE(csp.find("frame-ancestors 'none'"), std::string::npos) << csp;
        EXPECT_EQ(r->get_header_value("X-Content-Type-Options"), "nosniff");
        for (const char* js : {"app.js", "bench.js", "desk.js"})
            EXPECT_NE(r->body.find(std::string("<script src=\"/assets/") + js + "\" defer></script>"), std::string::npos) << js;
        EXPECT_EQ(count(r->body, "<script"), 3u) << "only the three from /assets";
        EXPECT_EQ(count(r->body, "<script src=\"/assets/"), 3u) << "none inline";
    }
    auto js = fetch("/assets/app.js");
    ASSERT_EQ(js->status, 200);
    EXPECT_EQ(js->get_header_value("Content-Type"), "text/javascript; charset=utf-8");
    EXPECT_NE(js->body.find("sessionStorage"), std::string::npos);
    EXPECT_EQ(js->body.find("innerHTML"), std::string::npos) << "text from the API goes in as text only";
    EXPECT_EQ(js->body.find("document.cookie"), std::string::npos);
    auto css = fetch("/assets/style.css");
    ASSERT_EQ(css->status, 200);
    EXPECT_EQ(css->get_header_value("Content-Type"), "text/css; charset=utf-8");
    EXPECT_EQ(get("/assets/nope.js", 404)["detail"], "no asset 'nope.js'");
    EXPECT_EQ(get("/assets/index.html", 404)["error"], "not_found");  // the document is at the page paths
    EXPECT_EQ(get("/runs", 404)["error"], "not_found");
    // The page needs no token to load: only its data and actions ask for it.
    auto [status, body] = post("/api/v1/sweeps", sweep_body(), false);
    EXPECT_EQ(status, 401) << body.dump();
}
