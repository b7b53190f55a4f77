// People (issue 31) on the real tiltbenchd over real HTTP: every role against
// every route of the route table, sign-in with a password and a PIN, the
// lockout, the users named in runs and the audit log, disabling, signing out.
#include <gtest/gtest.h>
#include <httplib.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "daemon_fixture.hpp"
#include "raw_db.hpp"
#include "raw_http.hpp"
#include "tiltbench/config/config.hpp"

using nlohmann::json;
using tiltbench::testing_support::Daemon;
using tiltbench::testing_support::RawDb;
using tiltbench::testing_support::RawHttp;

namespace {

class People : public Daemon {
protected:
    // The embedded default with reads closed: nothing answers without credentials but the open routes.
    void start_closed(bool approval = false) {
        auto j = json::parse(tiltbench::config::default_station_json());
        j["api"]["open_reads"] = false;
        if (approval) j["limits"][0]["approval"] = "required";
        const auto path = (dir_ / "closed.json").string();
        std::ofstream(path) << j.dump();
        start({"--virtual-time", "--config", path});
    }
    httplib::Result call(const std::string& method, const std::string& path, const std::string& token, const std::string& body = "{}") {
        httplib::Headers h;
        if (!token.empty()) h.emplace("Authorization", "Bearer " + token);
        if (method == "GET") return cli_->Get(path.c_str(), h);
        if (method == "DELETE") return cli_->Delete(path.c_str(), h);
        if (method == "PUT") return cli_->Put(path.c_str(), h, body, "application/json");
        return cli_->Post(path.c_str(), h, body, "application/json");
    }
    json ok(httplib::Result r, int status) {
        EXPECT_TRUE(r);
        if (!r) return {};
        EXPECT_EQ(r->status, status) << r->body;
        return json::parse(r->body, nullptr, false);
    }
    void add_user(const std::string& name, const std::string& role, const std::string& password, const std::string& pin = "") {
        json body = {{"name", name}, {"role", role}, {"password", password}};
        if (!pin.empty()) body["pin"] = pin;
        ok(call("POST", "/api/v1/users", d_->token, body.dump()), 201);
    }
    std::string api_token(const std::string& name, const std::string& as) {
        return ok(call("POST", "/api/v1/users/" + name + "/tokens", as, json{{"label", "test"}}.dump()), 201).value("token", "");
    }
    std::string sign_in(const std::string& name, const char* key, const std::string& secret, int expect = 201) {
        return ok(call("POST", "/api/v1/sessions", "", json{{"name", name}, {key, secret}}.dump()), expect).value("token", "");
    }
    void wait_ended(long long id, const std::string& token) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
        std::string state;
        while (std::chrono::steady_clock::now() < until) {
            state = ok(call("GET", "/api/v1/sweeps/" + std::to_string(id), token), 200).value("state", "");
            if (state == "completed" || state == "aborted" || state == "failed") return;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        ADD_FAILURE() << "run " << id << " still " << state;
    }
    std::vector<json> audit() {
        return ok(call("GET", "/api/v1/audit?limit=1000", d_->token), 200)["entries"].get<std::vector<json>>();
    }
};

// A privilege's rank, as people.hpp states it: each role has the ones before it.
int needs(const std::string& privilege) {
    static const std::map<std::string, int> rank = {{"open", 0}, {"read", 0}, {"operate", 1}, {"engineer", 2}, {"admin", 3}};
    return rank.at(privilege);
}

constexpr int kLockAfter = 5;  // failed sign-ins in a row (people.hpp)

// The status of a response's head (a stream's too), 0 if none came.
int status_of(RawHttp& raw) {
    const auto r = raw.response(10);
    return r ? r->status : 0;
}

std::string filled(std::string path, const std::string& name) {
    const std::map<std::string, std::string> values = {{"{id}", "999999"},     {"{serial}", "MA6"}, {"{lot}", "L2015-06"},
                                                       {"{part}", "MA-100"},   {"{plot}", "fit.svg"}, {"{name}", name}};
    for (const auto& [k, v] : values)
        for (auto at = path.find(k); at != std::string::npos; at = path.find(k)) path.replace(at, k.size(), v);
    return path;
}

}  // namespace

// Every route of the table (from its OpenAPI, whose x-privilege is the
// table's row) against no credentials, each role's API token, an engineer
// signed in with a PIN (an operator's privileges), and the token file: the
// allowed ones pass the door (any answer but 401 and 403), the others are
// 403 naming the missing privilege, and none passes without credentials.
TEST_F(People, EveryRoleAgainstEveryRoute) {
    start_closed();
    add_user("olga", "operator", "olga-password");
    add_user("emil", "engineer", "emil-password", "2468");
    add_user("ada", "admin", "ada-password");
    struct Who {
        std::string name, token;
        int rank;
    };
    const std::vector<Who> people = {{"olga", api_token("olga", d_->token), 1},
                                     {"emil", api_token("emil", d_->token), 2},
                                     {"emil", sign_in("emil", "pin", "2468"), 1},  // a PIN: operator privileges
                                     {"ada", api_token("ada", d_->token), 3},
                                     {"token-file", d_->token, 3}};
    const auto api = ok(call("GET", "/api/v1/openapi.json", ""), 200);
    // The table's rows that decide the most, checked by name (the rest follow from x-privilege).
    EXPECT_EQ(api["paths"]["/api/v1/sweeps"]["post"]["x-privilege"], "operate");
    EXPECT_EQ(api["paths"]["/api/v1/prompts/{id}"]["post"]["x-privilege"], "operate");
    EXPECT_EQ(api["paths"]["/api/v1/determinations/{id}/review"]["post"]["x-privilege"], "engineer");
    EXPECT_EQ(api["paths"]["/api/v1/users"]["post"]["x-privilege"], "admin");
    EXPECT_EQ(api["paths"]["/api/v1/users/{name}/tokens"]["post"]["x-privilege"], "own");
    EXPECT_EQ(api["paths"]["/api/v1/health"]["get"]["x-privilege"], "open");
    int routes = 0, refused = 0, passed = 0;
    for (const auto& [pattern, methods] : api["paths"].items())
        for (const auto& [m, op] : methods.items()) {
            std::string method = m;
            for (auto& c : method) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
            const auto privilege = op.at("x-privilege").get<std::string>();
            ++routes;
            const bool stream = pattern == "/api/v1/events";
            // No credentials: only the open routes answer.
            if (privilege != "open") {
                const auto path = filled(pattern, "olga");
                if (stream) {
                    RawHttp raw(d_->port);
                    raw.send("GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n");
                    EXPECT_EQ(status_of(raw), 401) << path;
                } else {
                    const auto r = call(method, path, "");
                    ASSERT_TRUE(r) << method << " " << path;
                    EXPECT_EQ(r->status, 401) << method << " " << path << ": " << r->body;
                }
            }
            for (const auto& who : people) {
                for (const std::string& named : {who.name, std::string("nobody-else")}) {
                    const auto path = filled(pattern, named);
                    const bool allowed = privilege == "own" ? who.rank == 3 || (named == who.name && who.token != people[2].token)
                                                            : who.rank >= needs(privilege);
                    if (stream) {
                        RawHttp raw(d_->port);
                        raw.send("GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer " + who.token + "\r\n\r\n");
                        EXPECT_EQ(status_of(raw), 200) << path << " as " << who.name;
                        continue;
                    }
                    // Nothing here may change who the others are: no user disabled, no session ended;
                    // nor reload the service under the test (a config change: ConfigChanges tests those).
                    const bool harmless = !(pattern == "/api/v1/users/{name}/disable" && named == who.name) &&
                                          pattern != "/api/v1/sessions/current" && !(method == "PUT" && pattern.rfind("/api/v1/config/", 0) == 0);
                    if (!harmless && allowed) continue;
                    const auto r = call(method, path, who.token);
                    ASSERT_TRUE(r) << method << " " << path;
                    if (allowed) {
                        ++passed;
                        EXPECT_NE(r->status, 401) << method << " " << path << " as " << who.name << ": " << r->body;
                        EXPECT_NE(r->status, 403) << method << " " << path << " as " << who.name << ": " << r->body;
                    } else {
                        ++refused;
                        EXPECT_EQ(r->status, 403) << method << " " << path << " as " << who.name << ": " << r->body;
                        const auto j = json::parse(r->body, nullptr, false);
                        const std::string missing = privilege == "own" ? "admin" : privilege;
                        EXPECT_EQ(j.value("missing_privilege", ""), missing) << r->body;
                        EXPECT_NE(j.value("detail", "").find("needs the " + missing + " privilege"), std::string::npos) << r->body;
                    }
                }
            }
        }
    EXPECT_GT(routes, 45);
    EXPECT_GT(refused, 30);  // the operator's, the PIN's and the engineer's refusals (36 with today's table)
    EXPECT_GT(passed, 200);
    // Refused requests that would change something are in the audit log, with who asked.
    bool seen = false;
    for (const auto& e : audit())
        if (e["action"] == "POST /api/v1/users" && e["status"] == 403 && e["user"] == "olga") seen = true;
    EXPECT_TRUE(seen);
}

// A PIN's session acts as an operator whatever the user's role, and the 403 says why.
TEST_F(People, PinSignInActsAsAnOperatorOnly) {
    start_closed();
    add_user("emil", "engineer", "emil-password", "2468");
    const auto pin = sign_in("emil", "pin", "2468");
    const auto me = ok(call("GET", "/api/v1/sessions/current", pin), 200);
    EXPECT_EQ(me["name"], "emil");
    EXPECT_EQ(me["role"], "engineer");
    EXPECT_EQ(me["acting_role"], "operator");
    EXPECT_EQ(me["via"], "pin_session");
    const auto r = call("POST", "/api/v1/determinations/1/review", pin, R"({"decision": "accept"})");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 403);
    EXPECT_NE(r->body.find("signed in with a PIN"), std::string::npos) << r->body;
    // The same user with the password: an engineer (the determination does not exist: 404, past the door).
    const auto pw = sign_in("emil", "password", "emil-password");
    EXPECT_EQ(ok(call("GET", "/api/v1/sessions/current", pw), 200)["acting_role"], "engineer");
    EXPECT_EQ(call("POST", "/api/v1/determinations/1/review", pw, R"({"decision": "accept"})")->status, 404);
}

// Five wrong passwords in a row lock the user (423), the right one too while
// locked; an admin's enable lifts it. The same for a PIN. Every attempt is in
// the audit log with the name tried, and no secret is written down.
TEST_F(People, PasswordAndPinLockout) {
    start_closed();
    add_user("olga", "operator", "olga-password", "1357");
    for (int i = 1; i <= kLockAfter; ++i)
        sign_in("olga", "password", "wrong-guess-" + std::to_string(i), i < kLockAfter ? 401 : 423);
    const auto locked = call("POST", "/api/v1/sessions", "", json{{"name", "olga"}, {"password", "olga-password"}}.dump());
    ASSERT_TRUE(locked);
    EXPECT_EQ(locked->status, 423) << locked->body;
    EXPECT_NE(locked->body.find("locked until"), std::string::npos);
    EXPECT_EQ(ok(call("GET", "/api/v1/users", d_->token), 200)["users"][0]["locked_until_utc"].is_string(), true);
    ok(call("POST", "/api/v1/users/olga/enable", d_->token), 200);
    EXPECT_FALSE(sign_in("olga", "password", "olga-password").empty());
    // A success starts the count again: four wrong PINs and the right one sign in.
    for (int i = 0; i < kLockAfter - 1; ++i) sign_in("olga", "pin", "000" + std::to_string(i), 401);
    EXPECT_FALSE(sign_in("olga", "pin", "1357").empty());
    for (int i = 0; i < kLockAfter; ++i) sign_in("olga", "pin", "999" + std::to_string(i), i < kLockAfter - 1 ? 401 : 423);
    sign_in("olga", "pin", "1357", 423);
    // An unknown name is refused as a wrong password is, and locks nothing.
    sign_in("nobody", "password", "whatever-it-is", 401);
    int attempts = 0;
    for (const auto& e : audit()) {
        if (e["action"] != "POST /api/v1/sessions") continue;
        ++attempts;
        const auto text = e.dump();
        for (const char* secret : {"olga-password", "wrong-guess-1"})
            EXPECT_EQ(text.find(secret), std::string::npos) << "the audit log holds a secret: " << text;
        // A PIN's digits may stand in a port or a time: the body's secret itself is what is checked.
        const auto& asked = e["detail"];
        EXPECT_EQ(asked.value("pin", asked.value("password", std::string())), "(given)") << text;
        EXPECT_TRUE(e["user"] == "olga" || e["user"] == "nobody") << text;
    }
    EXPECT_EQ(attempts, kLockAfter + 1 + 1 + (kLockAfter - 1) + 1 + kLockAfter + 1 + 1);
}

// The user who starts a run is on it (started_by, and the operator unless the
// request names one), and on its audit entry; disabling a user stops their
// tokens; signing out ends a session.
TEST_F(People, RunsAndAuditNameTheUserDisableAndSignOut) {
    start_closed();
    add_user("olga", "operator", "olga-password");
    const auto session = sign_in("olga", "password", "olga-password");
    auto body = json::parse(sweep_body());
    body.erase("operator");
    const auto started = ok(call("POST", "/api/v1/sweeps", session, body.dump()), 202);
    const auto id = started.value("id", 0LL);
    ASSERT_GT(id, 0);
    const auto run = ok(call("GET", "/api/v1/sweeps/" + std::to_string(id), session), 200);
    EXPECT_EQ(run["started_by"], "olga") << run.dump();
    EXPECT_EQ(run["operator"], "olga");
    bool audited = false;
    for (const auto& e : audit())
        if (e["action"] == "POST /api/v1/sweeps" && e["run_id"] == id) audited = e["user"] == "olga";
    EXPECT_TRUE(audited);
    wait_ended(id, session);
    // The token file's run names it, and keeps the operator typed.
    const auto by_file = ok(call("POST", "/api/v1/sweeps", d_->token, sweep_body()), 202).value("id", 0LL);
    const auto r2 = ok(call("GET", "/api/v1/sweeps/" + std::to_string(by_file), d_->token), 200);
    EXPECT_EQ(r2["started_by"], "token-file");
    EXPECT_EQ(r2["operator"], "alice");
    wait_ended(by_file, d_->token);
    // Sign out: the session is gone, another one of the same user is not.
    const auto other = sign_in("olga", "password", "olga-password");
    ok(call("DELETE", "/api/v1/sessions/current", session), 200);
    EXPECT_EQ(call("GET", "/api/v1/sweeps", session)->status, 401);
    EXPECT_EQ(call("GET", "/api/v1/sweeps", other)->status, 200);
    // Disabled: every credential of the user is refused, and sign-in too.
    const auto script = api_token("olga", d_->token);
    ok(call("POST", "/api/v1/users/olga/disable", d_->token), 200);
    for (const auto& t : {other, script}) {
        const auto r = call("GET", "/api/v1/sweeps", t);
        EXPECT_EQ(r->status, 401);
        EXPECT_NE(r->body.find("disabled"), std::string::npos) << r->body;
    }
    sign_in("olga", "password", "olga-password", 401);
    ok(call("POST", "/api/v1/users/olga/enable", d_->token), 200);
    EXPECT_EQ(call("GET", "/api/v1/sweeps", script)->status, 200);
}

// Bad input names the field; a name taken is 409; a user is never deleted.
TEST_F(People, BadRequestsNameTheProblem) {
    start_closed();
    const auto bad = [&](const json& body, const std::string& says) {
        const auto r = call("POST", "/api/v1/users", d_->token, body.dump());
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 400) << body.dump();
        EXPECT_NE(r->body.find(says), std::string::npos) << r->body;
    };
    bad({{"name", "x"}, {"role", "operator"}, {"password", "short"}}, "password: a password needs at least 8 bytes");
    bad({{"name", "x"}, {"role", "boss"}, {"password", "long enough"}}, "role: must be one of operator, engineer, admin");
    bad({{"name", "x"}, {"role", "operator"}, {"password", "long enough"}, {"pin", "12a4"}}, "pin: a PIN is digits only");
    bad({{"name", "a/b"}, {"role", "operator"}, {"password", "long enough"}}, "user name");
    bad({{"name", "token-file"}, {"role", "operator"}, {"password", "long enough"}}, "token-file");
    bad({{"role", "operator"}, {"password", "long enough"}}, "name");
    add_user("olga", "operator", "olga-password");
    EXPECT_EQ(call("POST", "/api/v1/users", d_->token, json{{"name", "olga"}, {"role", "admin"}, {"password", "another one"}}.dump())->status, 409);
    EXPECT_EQ(call("POST", "/api/v1/users/nobody/tokens", d_->token)->status, 404);
    const auto r = call("POST", "/api/v1/sessions", "", R"({"name": "olga", "password": "x", "pin": "1234"})");
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(r->body.find("one of them"), std::string::npos) << r->body;
}

// An engineer signs a determination with their password again, a meaning and
// a comment; a part that requires approval issues its certificate only then,
// with the signature on it. An operator, the token file (no one) and a wrong
// password do not sign; a lot's release is signed alike. A record changed in
// the file afterwards (its append-only trigger dropped) voids the signature:
// shown invalid, and the certificate is refused again.
TEST_F(People, ASignatureApprovesADeterminationAndAChangedRecordVoidsIt) {
    start_closed(true);
    ok(call("POST", "/api/v1/users", d_->token,
            json{{"name", "emil"}, {"role", "engineer"}, {"password", "emil-password"}, {"full_name", "Emil Example"}}.dump()),
       201);
    add_user("olga", "operator", "olga-password");
    const auto emil = api_token("emil", d_->token), olga = api_token("olga", d_->token);
    const auto run = ok(call("POST", "/api/v1/sweeps", d_->token, sweep_body()), 202).value("id", 0LL);
    wait_ended(run, d_->token);
    const auto dets = ok(call("GET", "/api/v1/devices/MA6/determinations", d_->token), 200)["determinations"];
    ASSERT_FALSE(dets.empty());
    const auto id = std::to_string(dets[0]["id"].get<long long>());
    const auto path = "/api/v1/determinations/" + id + "/signatures";
    auto cert = call("GET", "/api/v1/devices/MA6/certificate", d_->token);
    EXPECT_EQ(cert->status, 409);
    EXPECT_NE(cert->body.find("needs an approval before its certificates are issued"), std::string::npos) << cert->body;
    const json approve = {{"meaning", "approved"}, {"password", "emil-password"}, {"comment", "checked against the drawing"}};
    EXPECT_EQ(call("POST", path, olga, json{{"meaning", "approved"}, {"password", "olga-password"}}.dump())->status, 403);
    auto r = call("POST", path, d_->token, approve.dump());
    EXPECT_EQ(r->status, 403);
    EXPECT_NE(r->body.find("a signature is a person's"), std::string::npos) << r->body;
    r = call("POST", path, emil, json{{"meaning", "approved"}, {"password", "not emil's"}}.dump());
    EXPECT_EQ(r->status, 403);
    EXPECT_NE(r->body.find("that is not emil's password: nothing was signed"), std::string::npos) << r->body;
    r = call("POST", path, emil, json{{"meaning", "rejected"}, {"password", "emil-password"}}.dump());
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(r->body.find("comment: say why it is rejected"), std::string::npos) << r->body;
    EXPECT_TRUE(ok(call("GET", "/api/v1/determinations/" + id, emil), 200)["signatures"].empty());  // none of those signed
    const auto signed_ = ok(call("POST", path, emil, approve.dump()), 201);
    EXPECT_EQ(signed_["signature"]["printed_name"], "Emil Example");
    EXPECT_EQ(signed_["signature"]["meaning"], "approved");
    EXPECT_EQ(signed_["signature"]["role"], "engineer");
    EXPECT_EQ(signed_["signature"]["valid"], true);
    EXPECT_EQ(signed_["signature"]["record_sha256"].get<std::string>().size(), 64u);
    auto shown = ok(call("GET", "/api/v1/determinations/" + id, emil), 200);
    ASSERT_EQ(shown["signatures"].size(), 1u);
    EXPECT_EQ(shown["signatures"][0]["valid"], true);
    EXPECT_EQ(shown["signatures"][0]["record_sha256"], shown["record_sha256"]);
    cert = call("GET", "/api/v1/devices/MA6/certificate", emil);
    ASSERT_EQ(cert->status, 200) << cert->body;
    EXPECT_NE(cert->body.find("Emil Example (emil, engineer)"), std::string::npos);
    EXPECT_NE(cert->body.find("checked against the drawing"), std::string::npos);
    // MA7 is not approved: its certificate waits.
    EXPECT_EQ(call("GET", "/api/v1/devices/MA7/certificate", emil)->status, 409);
    // The lot's release.
    const auto lot = ok(call("POST", "/api/v1/lots/L2015-06/signatures", emil,
                             json{{"meaning", "approved"}, {"password", "emil-password"}}.dump()),
                        201);
    EXPECT_EQ(lot["signature"]["valid"], true);
    EXPECT_EQ(ok(call("GET", "/api/v1/lots/L2015-06", emil), 200)["release"]["signatures"][0]["valid"], true);
    EXPECT_EQ(call("POST", "/api/v1/lots/NO-SUCH-LOT/signatures", emil, approve.dump())->status, 404);
    // The exports show them: the release in the CSV's metadata (its sidecar, or # lines when asked), each row its
    // determination's signatures and certificate.
    const auto csv = call("GET", "/api/v1/lots/L2015-06/devices.csv", emil)->body;
    EXPECT_EQ(csv.rfind("serial,state,", 0), 0u) << "the header is the first line: " << csv.substr(0, 400);
    EXPECT_NE(csv.find(",signatures,certificate\n"), std::string::npos) << csv.substr(0, 600);
    const auto meta = ok(call("GET", "/api/v1/lots/L2015-06/devices.csv-metadata.json", emil), 200);
    EXPECT_EQ(meta["url"], "/api/v1/lots/L2015-06/devices.csv");
    EXPECT_EQ(meta["tiltbench:about"]["released"].get<std::string>().rfind("approved by Emil Example 20", 0), 0u) << meta.dump();
    const auto commented = call("GET", "/api/v1/lots/L2015-06/devices.csv?metadata=comments", emil)->body;
    EXPECT_NE(commented.find("\n# released: approved by Emil Example 20"), std::string::npos) << commented.substr(0, 400);
    const auto ma6 = csv.substr(csv.find("\nMA6,"), csv.find('\n', csv.find("\nMA6,") + 1) - csv.find("\nMA6,"));
    EXPECT_NE(ma6.find(",approved by Emil Example 20"), std::string::npos) << ma6;
    EXPECT_NE(ma6.find(",sim-station-C000001"), std::string::npos) << ma6;
    const auto exported = ok(call("GET", "/api/v1/lots/L2015-06/devices.json", emil), 200)["devices"];
    for (const auto& dev : exported)
        if (dev["serial"] == "MA6") {
            EXPECT_EQ(dev["signatures"][0]["printed_name"], "Emil Example");
            EXPECT_EQ(dev["certificate"], "sim-station-C000001");
        }
    for (const auto& e : audit())
        EXPECT_EQ(e.dump().find("emil-password"), std::string::npos) << "the audit log holds a password: " << e.dump();

    // Changed in the file behind the service's back: the signature is void.
    d_.reset();
    {
        RawDb raw((dir_ / "t.db").string());
        ASSERT_EQ(raw.exec("DROP TRIGGER determinations_append_only_u"), SQLITE_OK) << raw.error();
        ASSERT_EQ(raw.exec("UPDATE determinations SET value_deg = value_deg + 0.001 WHERE id = " + id), SQLITE_OK) << raw.error();
    }
    start_closed(true);
    shown = ok(call("GET", "/api/v1/determinations/" + id, d_->token), 200);
    ASSERT_EQ(shown["signatures"].size(), 1u);
    EXPECT_EQ(shown["signatures"][0]["valid"], false);
    EXPECT_NE(shown["signatures"][0]["record_sha256"], shown["record_sha256"]);
    cert = call("GET", "/api/v1/devices/MA6/certificate", d_->token);
    EXPECT_EQ(cert->status, 409);
    EXPECT_NE(cert->body.find("no longer matches what was approved"), std::string::npos) << cert->body;
    EXPECT_EQ(ok(call("GET", "/api/v1/lots/L2015-06", d_->token), 200)["release"]["signatures"][0]["valid"], false);
    const auto after = call("GET", "/api/v1/lots/L2015-06/devices.csv", d_->token)->body;
    EXPECT_NE(after.find("(VOID: changed since)"), std::string::npos) << after.substr(0, 600);
}
