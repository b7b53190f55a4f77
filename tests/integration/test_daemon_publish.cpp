// The station hands its events to the factory (issue 33): a real tiltbenchd
// in virtual time, eight devices a run, posts each event to a webhook
// receiver of the test's own (it checks the HMAC with OpenSSL and records
// every delivery id) through a TCP proxy, while the receiver answers 500,
// is down, answers too slowly, has its line cut mid-request, and while the
// station is killed with kill -9 and started again; and to a real mosquitto
// broker that is stopped and started again. Afterwards every event is
// delivered, each once by its delivery id, in the station's order; a
// repeat (sent again because its acknowledgement was lost) is the same
// message; every message validates against docs/schema (python3-jsonschema).
#include <gtest/gtest.h>
#include <httplib.h>
#include <sys/wait.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "daemon_process.hpp"
#include "mosquitto_broker.hpp"
#include "prometheus.hpp"
#include "raw_db.hpp"
#include "tcp_proxy.hpp"
#include "temp_dir.hpp"
#include "test_pki.hpp"
#include "webhook_receiver.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench::testing_support;
using nlohmann::json;

namespace {

const std::string kSecret = "mes-shared-secret-7f3a";

// Eight simulated devices on the default bench, one part with a limit.
json eight_device_config(const std::string& station, const std::string& dir) {
    const double e[] = {0.30, -0.20, 0.45, 0.10, -0.35, 0.25, 0.60, 0.05};
    json duts = json::array(), slots = json::array();
    for (int k = 0; k < 8; ++k) {
        duts.push_back({{"name", "D" + std::to_string(k)}, {"offset_v", 2.0 + 0.05 * k}, {"sensitivity_v_per_g", 0.1},
                        {"misalignment_deg", e[k]}, {"noise_v", 0.002}});
        slots.push_back({{"slot", std::string(1, static_cast<char>('A' + k))}, {"channel", k}});
    }
    return {{"station", station},
            {"fixture_name", "plate"},
            {"database", dir + "/t.db"},
            {"drivers",
             {{"fixture", {{"type", "sim"}, {"slew_deg_per_s", 30}, {"ringing_deg", 0.05}, {"settle_time_constant_s", 0.2}}},
              {"inclinometer", {{"type", "sim"}, {"resolution_deg", 0.1}, {"noise_deg", 0.03}, {"sample_period_s", 0.02}}},
              {"accelerometer", {{"type", "sim"}, {"sample_period_s", 0.002}, {"duts", duts}}}}},
            {"duts", slots},
            {"profiles",
             {{{"name", "quick"},
               {"ranges", {{{"from_deg", -180}, {"to_deg", 0}, {"step_deg", 5}}}},
               {"dense", {{{"from_deg", -110}, {"to_deg", -70}, {"step_deg", 1}}}},
               {"settle", {{"window_s", 0.3}, {"max_deviation_deg", 0.1}, {"max_drift_deg_per_s", 0.2}, {"timeout_s", 20}}},
               {"samples_per_point", 8}}}},
            {"limits", {{{"part_number", "MA-100"}, {"max_abs_misalignment_deg", 1.0}}}}};
}

// One station: its folder, config and daemon.
class Station {
public:
    // `publish` sets the config's "publish" block, given the secret file's path.
    explicit Station(const std::function<void(json&, const std::string&)>& publish, const std::string& name = "pub-station")
        : dir_("tiltbench-publish") {
        auto j = eight_device_config(name, dir_.str());
        std::ofstream(dir_ / "mes.secret") << kSecret << "\n";
        publish(j, secret_path());
        std::ofstream(config_path()) << j.dump(2);
        start();
    }
    std::string config_path() const { return (dir_ / "station.json").string(); }
    std::string db_path() const { return (dir_ / "t.db").string(); }
    std::string secret_path() const { return (dir_ / "mes.secret").string(); }
    const TempDir& dir() const { return dir_; }
    void start() {
        d_ = std::make_unique<DaemonProcess>(TILTBENCHD, dir_.str(), std::vector<std::string>{"--virtual-time", "--config", config_path()});
        http_ = std::make_unique<httplib::Client>("127.0.0.1", d_->port);
        http_->set_read_timeout(10, 0);
    }
    void kill9() { d_->kill9(); }
    int terminate() { return d_->terminate(); }
    int port() const { return d_->port; }
    const std::string& token() const { return d_->token; }
    json get(const std::string& path) {
        auto r = http_->Get(path.c_str(), {{"Authorization", "Bearer " + d_->token}});
        return r && r->status == 200 ? json::parse(r->body, nullptr, false) : json();
    }
    std::string text(const std::string& path) {
        auto r = http_->Get(path.c_str(), {{"Authorization", "Bearer " + d_->token}});
        return r ? r->body : "";
    }
    std::pair<int, json> post(const std::string& path, const json& body) {
        auto r = http_->Post(path.c_str(), {{"Authorization", "Bearer " + d_->token}}, body.dump(), "application/json");
        return r ? std::make_pair(r->status, json::parse(r->body, nullptr, false)) : std::make_pair(0, json());
    }
    std::string state(std::int64_t run) { return get("/api/v1/sweeps/" + std::to_string(run)).value("state", ""); }
    // A run of the eight devices (serials k-1 ... k-8), started.
    std::int64_t start_run(int k) {
        json devices = json::array();
        for (int i = 1; i <= 8; ++i) devices.push_back("P" + std::to_string(k) + "-" + std::to_string(i));
        const auto [status, body] = post("/api/v1/sweeps", {{"devices", devices}, {"lot", "L-PUB-" + std::to_string(k / 10)},
                                                            {"part_number", "MA-100"}, {"profile", "quick"}, {"operator", "alice"}});
        EXPECT_EQ(status, 202) << body.dump();
        return body.value("id", std::int64_t{0});
    }
    bool wait_for(std::int64_t run, const std::string& want, double timeout_s = 60) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (std::chrono::steady_clock::now() < until) {
            if (state(run) == want) return true;
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        return false;
    }
    std::int64_t run(int k) {
        const auto id = start_run(k);
        EXPECT_TRUE(wait_for(id, "completed")) << "run " << id << ": " << state(id);
        return id;
    }
    // The publisher as /health shows it ({} when it shows none such).
    json publisher(const std::string& name) {
        const auto health = get("/api/v1/health");
        if (health.is_object() && health["publish"].is_array())
            for (const auto& p : health["publish"])
                if (p.value("name", "") == name) return p;
        ADD_FAILURE() << "/health shows no publisher " << name << ": " << health.dump();
        return json::object();
    }
    // The events in the station's database: seq -> (delivery id, kind).
    std::map<std::int64_t, std::pair<std::string, std::string>> events() {
        std::map<std::int64_t, std::pair<std::string, std::string>> out;
        RawDb db(db_path());
        sqlite3_stmt* st = nullptr;
        sqlite3_prepare_v2(db.db, "SELECT seq, delivery_id, kind FROM events ORDER BY seq", -1, &st, nullptr);
        while (sqlite3_step(st) == SQLITE_ROW)
            out[sqlite3_column_int64(st, 0)] = {reinterpret_cast<const char*>(sqlite3_column_text(st, 1)),
                                                reinterpret_cast<const char*>(sqlite3_column_text(st, 2))};
        sqlite3_finalize(st);
        return out;
    }

private:
    TempDir dir_;
    std::unique_ptr<DaemonProcess> d_;
    std::unique_ptr<httplib::Client> http_;
};

bool wait_until(const std::function<bool()>& f, double timeout_s = 120) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < until) {
        if (f()) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return f();
}

// Every message validated by tools/validate-events (python3-jsonschema): "" when all are valid, else its report.
std::string schema_problems(const std::vector<std::string>& bodies, const std::filesystem::path& dir) {
    const auto file = dir / "messages.jsonl";
    {
        std::ofstream out(file);
        for (const auto& b : bodies) out << b << "\n";
    }
    const std::string cmd = std::string("python3 ") + TILTBENCH_SOURCE_DIR + "/tools/validate-events " + file.string() + " > " +
                            (dir / "validate.out").string() + " 2>&1";
    const int rc = std::system(cmd.c_str());
    std::ifstream in(dir / "validate.out");
    std::stringstream ss;
    ss << in.rdbuf();
    return rc == 0 ? "" : ss.str();
}

// What every delivery check asks of the receiver's record against the station's events.
void expect_each_event_once_in_order(const std::map<std::int64_t, std::pair<std::string, std::string>>& events,
                                     const std::vector<WebhookReceiver::Request>& all,
                                     const std::vector<WebhookReceiver::Request>& accepted) {
    std::set<std::string> ids;
    for (const auto& [seq, e] : events) EXPECT_TRUE(ids.insert(e.first).second) << "two events share delivery id " << e.first;
    ASSERT_EQ(accepted.size(), events.size()) << "events delivered (by delivery id) against events committed";
    std::int64_t last = 0;
    auto it = events.begin();
    for (const auto& r : accepted) {
        const auto j = json::parse(r.body);
        const auto seq = j.at("seq").get<std::int64_t>();
        EXPECT_GT(seq, last) << "delivered out of order";
        last = seq;
        ASSERT_NE(it, events.end());
        EXPECT_EQ(seq, it->first) << "an event missing before seq " << seq;
        EXPECT_EQ(r.delivery_id, it->second.first) << "seq " << seq;
        EXPECT_EQ(j.at("delivery_id"), r.delivery_id) << "the header and the body name the same delivery";
        EXPECT_EQ(r.event, it->second.second);
        EXPECT_EQ(j.at("event"), r.event);
        ++it;
    }
    // A delivery id sent again is the same message, byte for byte.
    std::map<std::string, std::string> body_of;
    for (const auto& r : all) {
        EXPECT_TRUE(r.signature_ok) << "a request without a valid signature: " << r.delivery_id;
        const auto [at, fresh] = body_of.emplace(r.delivery_id, r.body);
        if (!fresh) {
            EXPECT_EQ(at->second, r.body) << "delivery " << r.delivery_id << " sent again as another message";
        }
    }
}

}  // namespace

// 64 runs of eight devices (512 determinations) through a 500, a receiver
// down, a receiver slower than the timeout, a cut line and a kill -9.
TEST(Publish, AWebhookGetsEveryEventOnceInOrderThroughOutagesACutAndAKill) {
    WebhookReceiver receiver(kSecret);
    TcpProxy proxy(receiver.port());
    Station s([&](json& j, const std::string& secret) {
        j["publish"] = {{"retry_min_s", 0.05},
                        {"retry_max_s", 0.4},
                        {"base_url", "http://bench-a.lab:8470"},
                        {"webhooks", {{{"name", "mes"},
                                       {"url", "http://127.0.0.1:" + std::to_string(proxy.port()) + "/hook"},
                                       {"secret_file", secret},
                                       {"timeout_s", 1}}}}};
    });
    int k = 0;
    for (; k < 10; ++k) s.run(k);
    ASSERT_TRUE(wait_until([&] { return receiver.accepted_count() == s.events().size(); }, 30)) << receiver.accepted_count();

    receiver.answer_with(500);  // refused: retried, in order, never set aside (dead_letter_after_s is a day)
    for (; k < 16; ++k) s.run(k);
    EXPECT_TRUE(wait_until([&] { return s.publisher("mes").value("last_error", "").find("HTTP 500") != std::string::npos; }, 10))
        << s.publisher("mes").dump();
    EXPECT_GT(s.publisher("mes").value("backlog", 0), 0);
    receiver.answer_with(200);

    receiver.down();  // nothing listens: runs go on, the events wait
    for (; k < 24; ++k) s.run(k);
    const auto waiting = s.publisher("mes");
    EXPECT_GT(waiting.value("backlog", 0), 40) << waiting.dump();
    EXPECT_FALSE(waiting.value("last_error", "").empty());
    EXPECT_TRUE(waiting["oldest_age_s"].is_number()) << waiting.dump();
    const auto metrics = samples(s.text("/metrics"));
    EXPECT_GT(metrics.at("tiltbench_publish_backlog_events{publisher=\"mes\",kind=\"webhook\"}"), 40);
    EXPECT_GT(metrics.at("tiltbench_publish_failures_total{publisher=\"mes\",kind=\"webhook\"}"), 0);
    EXPECT_EQ(promtool_check(s.text("/metrics"), s.dir().path()), "");
    receiver.up();

    receiver.answer_after(1.5);  // slower than the station's timeout (1 s): it took them, the station did not hear it
    for (; k < 30; ++k) s.run(k);
    EXPECT_TRUE(wait_until([&] { return receiver.requests().size() > receiver.accepted_count() + 2; }, 20));
    receiver.answer_after(0);

    const auto id = s.start_run(k++);  // the line cut while it sweeps and its events go
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    proxy.cut();
    EXPECT_TRUE(s.wait_for(id, "completed"));
    for (; k < 36; ++k) s.run(k);
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    proxy.restore();

    // kill -9 with events committed and not yet acknowledged (the receiver takes 0.3 s for each,
    // so some are on the wire when it dies), and a run started just before.
    receiver.answer_after(0.3);
    s.run(k++);
    const std::size_t before_kill = receiver.requests().size();
    EXPECT_TRUE(wait_until([&] { return receiver.requests().size() >= before_kill + 2; }, 10));
    const auto killed = s.start_run(k++);
    s.kill9();
    EXPECT_GT(s.events().size(), receiver.accepted_count()) << "events were waiting when the station died";
    receiver.answer_after(0);
    s.start();
    if (s.state(killed) == "interrupted") {
        const auto resumed = s.post("/api/v1/sweeps/" + std::to_string(killed) + "/resume", json::object());
        EXPECT_EQ(resumed.first / 100, 2) << resumed.second.dump();
    }
    EXPECT_TRUE(s.wait_for(killed, "completed")) << s.state(killed);
    for (; k < 65; ++k) s.run(k);

    ASSERT_TRUE(wait_until([&] { return receiver.accepted_count() >= s.events().size() && s.publisher("mes").value("backlog", -1) == 0; }, 120))
        << receiver.accepted_count() << " of " << s.events().size() << ": " << s.publisher("mes").dump();
    const auto events = s.events();
    std::int64_t determinations = 0;
    for (const auto& [seq, e] : events) determinations += e.second == "determination";
    EXPECT_GE(determinations, 500);
    RawDb db(s.db_path());
    EXPECT_EQ(std::to_string(determinations), db.value("SELECT COUNT(*) FROM determinations"));
    const auto all = receiver.requests();
    const auto accepted = receiver.accepted();
    expect_each_event_once_in_order(events, all, accepted);
    std::vector<std::string> bodies;
    for (const auto& r : accepted) bodies.push_back(r.body);
    EXPECT_EQ(schema_problems(bodies, s.dir().path()), "");
    const auto done = s.publisher("mes");
    EXPECT_EQ(done.value("delivered", 0), static_cast<std::int64_t>(events.size())) << done.dump();
    EXPECT_EQ(done.value("last_error", "x"), "");
    EXPECT_EQ(done.value("dead_letters", -1), 0);
    // Each outage was one: the 500s were answered and retried, the slow answers sent again.
    std::size_t refused = 0, repeats = 0;
    std::set<std::string> seen;
    for (const auto& r : all) {
        refused += r.answered == 500;
        repeats += !seen.insert(r.delivery_id).second;
    }
    EXPECT_GT(refused, 0u);
    EXPECT_GT(repeats, 0u);
    std::cout << events.size() << " events (" << determinations << " determinations), " << all.size() << " requests, "
              << all.size() - accepted.size() << " of them refused or repeated\n";
}


// The broker stopped while runs go on and started again: every event arrives
// on <prefix>/<station>/<event> at QoS 1, each once by delivery id and in
// order; the retained state topic says running while a run sweeps, idle
// after, and the broker's last will says offline when the station is killed.
TEST(Publish, MqttThroughABrokerStoppedAndStartedAgainWithTheStateRetainedAndALastWill) {
    TempDir broker_dir("tiltbench-broker");
    Broker broker(broker_dir.path());
    Subscriber mes(broker.port(), "plant/pub-mqtt/#");
    ASSERT_TRUE(mes.subscribed());
    Station s(
        [&](json& j, const std::string&) {
            j["publish"] = {{"retry_min_s", 0.05},
                            {"retry_max_s", 0.4},
                            {"mqtt", {{"host", "127.0.0.1"}, {"port", broker.port()}, {"topic_prefix", "plant"}, {"timeout_s", 2},
                                      {"keepalive_s", 5}, {"events", {"determination", "run_end", "fault"}}}}};
        },
        "pub-mqtt");
    int k = 0;
    for (; k < 4; ++k) s.run(k);
    broker.stop();
    for (; k < 10; ++k) s.run(k);
    EXPECT_TRUE(wait_until([&] { return s.publisher("mqtt").value("connected", true) == false; }, 10));
    EXPECT_GT(s.publisher("mqtt").value("backlog", 0), 20) << s.publisher("mqtt").dump();
    broker.start();
    for (; k < 14; ++k) s.run(k);
    ASSERT_TRUE(wait_until([&] { return s.publisher("mqtt").value("backlog", -1) == 0; }, 60)) << s.publisher("mqtt").dump();

    // The events it takes, in the station's order; each message once by its delivery id.
    std::map<std::int64_t, std::pair<std::string, std::string>> events;
    for (const auto& [seq, e] : s.events())
        if (e.second != "signature" && e.second != "lot_release" && e.second != "certificate") events[seq] = e;
    ASSERT_TRUE(wait_until([&] {
        std::set<std::string> ids;
        for (const auto& m : mes.messages())
            if (m.topic != "plant/pub-mqtt/state") ids.insert(json::parse(m.payload).value("delivery_id", ""));
        return ids.size() >= events.size();
    }, 30));
    std::vector<WebhookReceiver::Request> all, accepted;
    std::set<std::string> seen;
    std::vector<std::string> states;
    for (const auto& m : mes.messages()) {
        if (m.topic == "plant/pub-mqtt/state") {
            states.push_back(m.payload);
            continue;
        }
        const auto j = json::parse(m.payload);
        WebhookReceiver::Request r;
        r.event = j.value("event", "");
        r.delivery_id = j.value("delivery_id", "");
        r.body = m.payload;
        r.signature_ok = true;  // MQTT's trust is the broker's (its TLS and accounts), not a signature
        EXPECT_EQ(m.topic, "plant/pub-mqtt/" + r.event);
        all.push_back(r);
        if (seen.insert(r.delivery_id).second) accepted.push_back(r);
    }
    expect_each_event_once_in_order(events, all, accepted);
    std::vector<std::string> bodies;
    for (const auto& r : accepted) bodies.push_back(r.body);
    EXPECT_EQ(schema_problems(bodies, s.dir().path()), "");
    ASSERT_FALSE(states.empty());
    EXPECT_NE(std::find(states.begin(), states.end(), "running"), states.end());
    EXPECT_EQ(states.back(), "idle");

    s.kill9();  // the broker says the last will
    EXPECT_TRUE(wait_until([&] {
        const auto m = mes.messages();
        for (auto it = m.rbegin(); it != m.rend(); ++it)
            if (it->topic == "plant/pub-mqtt/state") return it->payload == "offline";
        return false;
    }, 20));
    std::cout << events.size() << " events, " << all.size() << " messages, states:";
    for (const auto& w : states) std::cout << " " << w;
    std::cout << "\n";
}

namespace {

// `tiltbench ARGS --url ... --token-file ...` against the station: its exit code and output.
std::pair<int, std::string> cli(Station& s, const std::string& args) {
    const auto out = s.dir() / "cli.out";
    const std::string cmd = std::string(TILTBENCH_CLI) + " " + args + " --url http://127.0.0.1:" + std::to_string(s.port()) +
                            " --token-file " + (s.dir() / "token").string() + " > " + out.string() + " 2>&1";
    const int rc = std::system(cmd.c_str());
    std::ifstream in(out);
    std::stringstream ss;
    ss << in.rdbuf();
    return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, ss.str()};
}

}  // namespace

// An event the receiver answers and refuses (422) for longer than
// dead_letter_after_s is set aside, the ones after it go; it is listed as a
// dead letter (REST, CLI, /metrics), never dropped, and `tiltbench publish
// retry` sends it again once the receiver takes it.
TEST(Publish, ARefusedEventBecomesADeadLetterThatRetrySendsAgain) {
    WebhookReceiver receiver(kSecret);
    Station s([&](json& j, const std::string& secret) {
        j["publish"] = {{"retry_min_s", 0.05}, {"retry_max_s", 0.2}, {"dead_letter_after_s", 0.5},
                        {"webhooks", {{{"name", "mes"}, {"url", "http://127.0.0.1:" + std::to_string(receiver.port()) + "/hook"},
                                       {"secret_file", secret}, {"events", {"determination", "run_end"}}}}}};
    });
    receiver.refuse_seq(3);  // the run's third determination
    s.run(0);
    const auto events = s.events();
    ASSERT_EQ(events.size(), 9u);  // eight determinations and the run's end
    ASSERT_TRUE(wait_until([&] { return s.publisher("mes").value("backlog", -1) == 0; }, 20)) << s.publisher("mes").dump();
    EXPECT_EQ(receiver.accepted_count(), 8u);
    const auto p = s.publisher("mes");
    EXPECT_EQ(p.value("dead_letters", 0), 1) << p.dump();
    const auto dead = s.get("/api/v1/publish/mes/dead-letters")["dead_letters"];
    ASSERT_EQ(dead.size(), 1u) << dead.dump();
    EXPECT_EQ(dead[0]["seq"], 3);
    EXPECT_EQ(dead[0]["delivery_id"], events.at(3).first);
    EXPECT_EQ(dead[0]["last_error"], "HTTP 422 Unprocessable Entity");
    EXPECT_GE(dead[0].value("attempts", 0), 2);
    EXPECT_EQ(samples(s.text("/metrics")).at("tiltbench_publish_dead_letters{publisher=\"mes\",kind=\"webhook\"}"), 1);
    auto [rc, text] = cli(s, "publish dead-letters mes");
    EXPECT_EQ(rc, 0);
    EXPECT_NE(text.find("event 3 determination"), std::string::npos) << text;
    EXPECT_NE(text.find("HTTP 422"), std::string::npos) << text;
    std::tie(rc, text) = cli(s, "station");
    EXPECT_NE(text.find("publish mes: webhook to http://127.0.0.1:" + std::to_string(receiver.port()) + "/hook, connected; 0 event(s) waiting"),
              std::string::npos) << text;
    EXPECT_NE(text.find("1 dead letter(s)"), std::string::npos) << text;
    std::tie(rc, text) = cli(s, "publish retry nobody");
    EXPECT_EQ(rc, 1);
    EXPECT_NE(text.find("no publisher is named nobody"), std::string::npos) << text;

    receiver.refuse_seq(0);
    std::tie(rc, text) = cli(s, "publish retry mes");
    EXPECT_EQ(rc, 0) << text;
    EXPECT_NE(text.find("1 dead letter(s) to be sent again"), std::string::npos) << text;
    ASSERT_TRUE(wait_until([&] { return s.publisher("mes").value("dead_letters", -1) == 0; }, 20)) << s.publisher("mes").dump();
    const auto accepted = receiver.accepted();
    ASSERT_EQ(accepted.size(), 9u);
    EXPECT_EQ(accepted.back().delivery_id, events.at(3).first) << "the dead letter, delivered last under its own id";
    EXPECT_EQ(s.publisher("mes").value("delivered", 0), 9);
    std::tie(rc, text) = cli(s, "publish status");
    EXPECT_NE(text.find("9 delivered"), std::string::npos) << text;
}

// A secret file it cannot read holds the events back and says why; once the
// file is there they go (it is read at each attempt).
TEST(Publish, AMissingSecretFileHoldsTheEventsAndSaysWhy) {
    WebhookReceiver receiver(kSecret);
    std::string secret_path;
    Station s([&](json& j, const std::string& secret) {
        secret_path = secret + ".later";
        j["publish"] = {{"retry_min_s", 0.05}, {"retry_max_s", 0.2},
                        {"webhooks", {{{"name", "mes"}, {"url", "http://127.0.0.1:" + std::to_string(receiver.port()) + "/hook"},
                                       {"secret_file", secret_path}}}}};
    });
    s.run(0);
    EXPECT_TRUE(wait_until([&] { return s.publisher("mes").value("last_error", "").find("cannot read the secret file " + secret_path) != std::string::npos; }, 10))
        << s.publisher("mes").dump();
    EXPECT_EQ(s.publisher("mes").value("backlog", 0), 9);
    EXPECT_TRUE(receiver.requests().empty());
    std::ofstream(secret_path) << kSecret << "\n";
    EXPECT_TRUE(wait_until([&] { return receiver.accepted_count() == 9; }, 20));
    for (const auto& r : receiver.requests()) EXPECT_TRUE(r.signature_ok);
}

// https: a receiver whose certificate a CA file of the config vouches for
// gets the events; the same receiver is refused where the system's CA store
// is the judge (a certificate no public CA signed), and says why.
TEST(Publish, HttpsIsVerifiedAgainstTheCaFileOrTheSystemStore) {
    TempDir dir("tiltbench-pki");
    const TestPki pki(dir.path());
    WebhookReceiver receiver(kSecret, pki.server_cert(), pki.server_key());
    const std::string url = "https://localhost:" + std::to_string(receiver.port()) + "/hook";
    Station s([&](json& j, const std::string& secret) {
        j["publish"] = {{"retry_min_s", 0.05}, {"retry_max_s", 0.2},
                        {"webhooks", {{{"name", "mes"}, {"url", url}, {"secret_file", secret}, {"ca_file", pki.ca()}},
                                      {{"name", "stranger"}, {"url", url}, {"secret_file", secret}}}}};
    });
    s.run(0);
    ASSERT_TRUE(wait_until([&] { return s.publisher("mes").value("delivered", 0) == 9; }, 20)) << s.publisher("mes").dump();
    EXPECT_EQ(receiver.accepted_count(), 9u);
    for (const auto& r : receiver.requests()) EXPECT_TRUE(r.signature_ok);
    EXPECT_TRUE(wait_until([&] { return s.publisher("stranger").value("last_error", "").find("certificate") != std::string::npos; }, 10))
        << s.publisher("stranger").dump();
    EXPECT_EQ(s.publisher("stranger").value("delivered", -1), 0);
    EXPECT_EQ(s.publisher("stranger").value("backlog", 0), 9);
    EXPECT_EQ(receiver.requests().size(), 9u) << "nothing reached the receiver from the publisher that does not trust it";
}

namespace {

// One run of the station (9 events) acknowledged by the broker and each
// received by the MES's subscriber, once by its delivery id.
void expect_one_run_delivered(Station& s, const Subscriber& mes, const std::string& state_topic) {
    s.run(0);
    ASSERT_TRUE(wait_until([&] { return s.publisher("mqtt").value("delivered", 0) == 9; }, 20)) << s.publisher("mqtt").dump();
    EXPECT_TRUE(s.publisher("mqtt").value("connected", false));
    std::set<std::string> ids;
    EXPECT_TRUE(wait_until([&] {
        for (const auto& m : mes.messages())
            if (m.topic != state_topic) ids.insert(json::parse(m.payload).value("delivery_id", ""));
        return ids.size() == 9;
    }, 10)) << ids.size();
}

}  // namespace

// MQTT over TLS with an account: the station trusts the broker through the
// config's CA file and signs in with its password file; a wrong password is
// refused by the broker and said so, and nothing is lost by it.
TEST(Publish, MqttOverTlsWithAnAccount) {
    TempDir d("tiltbench-mqtt-tls");
    const std::string dir = d.str();
    const TestPki pki(d.path());
    const std::string make = "cd " + dir + " && touch passwd && mosquitto_passwd -b passwd bench-a right-password && "
                             "mosquitto_passwd -b passwd mes mes-password && printf 'wrong-password\\n' > wrong.pw && "
                             "printf 'right-password\\n' > right.pw";
    ASSERT_EQ(std::system(make.c_str()), 0) << make;
    Broker broker(d.path(), "cafile " + pki.ca() + "\ncertfile " + pki.server_cert() + "\nkeyfile " + pki.server_key() +
                                "\npassword_file " + dir + "/passwd\n");
    Subscriber mes(broker.port(), "tiltbench/pub-tls/#", pki.ca(), "mes", "mes-password", "localhost");
    ASSERT_TRUE(mes.subscribed());
    const auto config = [&](const std::string& pw) {
        return [&, pw](json& j, const std::string&) {
            j["publish"] = {{"retry_min_s", 0.05}, {"retry_max_s", 0.4},
                            {"mqtt", {{"host", "localhost"}, {"port", broker.port()}, {"timeout_s", 2}, {"username", "bench-a"},
                                      {"password_file", dir + "/" + pw}, {"tls", {{"ca_file", pki.ca()}}},
                                      {"events", {"determination", "run_end"}}}}};
        };
    };
    {
        Station wrong(config("wrong.pw"), "pub-tls");
        wrong.run(0);
        EXPECT_TRUE(wait_until([&] { return wrong.publisher("mqtt").value("last_error", "").find("not authorised") != std::string::npos; }, 15))
            << wrong.publisher("mqtt").dump();
        EXPECT_EQ(wrong.publisher("mqtt").value("backlog", 0), 9);
    }
    Station s(config("right.pw"), "pub-tls");
    expect_one_run_delivered(s, mes, "tiltbench/pub-tls/state");
    EXPECT_EQ(s.publisher("mqtt").value("target", ""), "mqtts://localhost:" + std::to_string(broker.port()));
}

// MQTT with a client certificate: a broker that requires one and takes its
// CN as the user name (use_identity_as_username) lets the station in on the
// certificate its CA signed; a station without one is refused, says so, and
// keeps its events.
TEST(Publish, MqttWithAClientCertificate) {
    TempDir d("tiltbench-mqtt-cert");
    TestPki pki(d.path());
    pki.client("bench-b");
    pki.client("mes");
    Broker broker(d.path(), "cafile " + pki.ca() + "\ncertfile " + pki.server_cert() + "\nkeyfile " + pki.server_key() +
                                "\nrequire_certificate true\nuse_identity_as_username true\n");
    Subscriber mes(broker.port(), "tiltbench/pub-cert/#", pki.ca(), "", "", "localhost", pki.cert("mes"), pki.key("mes"));
    ASSERT_TRUE(mes.subscribed());
    const auto config = [&](bool with_cert) {
        return [&, with_cert](json& j, const std::string&) {
            json tls = {{"ca_file", pki.ca()}};
            if (with_cert) tls.update({{"cert_file", pki.cert("bench-b")}, {"key_file", pki.key("bench-b")}});
            j["publish"] = {{"retry_min_s", 0.05}, {"retry_max_s", 0.4},
                            {"mqtt", {{"host", "localhost"}, {"port", broker.port()}, {"timeout_s", 2}, {"tls", tls},
                                      {"events", {"determination", "run_end"}}}}};
        };
    };
    {
        Station without(config(false), "pub-cert");
        without.run(0);
        // The broker's verdict comes as the connection closed before its CONNACK, or as an error in the TLS
        // handshake (libmosquitto's log), or as nothing at all after the CONNECT (TLS 1.3 checks the client's
        // certificate after the handshake): each says which files to look at. Its first attempt may end
        // before any of them (no session yet, no CONNECT sent); a later one says it.
        EXPECT_TRUE(wait_until([&] { return without.publisher("mqtt").value("last_error", "").find("tls.cert_file") != std::string::npos; }, 20))
            << without.publisher("mqtt").dump();
        EXPECT_FALSE(without.publisher("mqtt").value("connected", true));
        std::cout << "without a client certificate: " << without.publisher("mqtt").value("last_error", "") << "\n";
        EXPECT_EQ(without.publisher("mqtt").value("backlog", 0), 9);
    }
    Station s(config(true), "pub-cert");
    expect_one_run_delivered(s, mes, "tiltbench/pub-cert/state");
}

// A run stored and its sweeps not yet (the engine's preflight commits them
// after it): its figures answer 409, as a sweep with too few points does
// (the bench screen asks for its live figure then), not 404; a run that is
// not there is 404. (Found by web.station_page under the sanitizers.)
TEST(Figures, ARunBegunWithoutItsSweepsYetAnswers409ForItsFigures) {
    TempDir dir("tiltbench-begun");
    {
        auto s = tiltbench::db::Store::open((dir / "t.db").string());
        tiltbench::db::RunInfo info;
        info.station_id = s.ensure_station("sim-station");
        info.lot_id = s.ensure_lot("L1", "MA-100");
        info.part_number = "MA-100";
        info.operator_name = "alice";
        info.profile = "quick";
        info.software_version = "test";
        s.begin_run(info);
    }
    ASSERT_EQ(tiltbench::testing_support::RawDb((dir / "t.db").string()).value("SELECT COUNT(*) FROM runs"), "1");
    DaemonProcess d(TILTBENCHD, dir.str(), {"--virtual-time"});
    httplib::Client c("127.0.0.1", d.port);
    const httplib::Headers auth = {{"Authorization", "Bearer " + d.token}};
    auto r = c.Get("/api/v1/sweeps/1/plots/fit.svg?device=MA6", auth);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 409) << r->body;
    EXPECT_NE(r->body.find("run 1 has begun no sweep yet"), std::string::npos) << r->body;
    r = c.Get("/api/v1/sweeps/1/fit.json?device=MA6", auth);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 409) << r->body;
    r = c.Get("/api/v1/sweeps/99/plots/fit.svg", auth);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 404) << r->body;
}
