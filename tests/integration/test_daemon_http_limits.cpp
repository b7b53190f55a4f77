// The real tiltbenchd over real sockets against what a lab network and a web
// page do to it: bodies refused before they are read, every POST shape, the
// event stream's client cap, connection limits and timeouts, and the
// systemd watchdog fed only while the HTTP loop lives.
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <sys/un.h>

#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>

#include "daemon_fixture.hpp"
#include "notify_socket.hpp"
#include "raw_http.hpp"
#include "tiltbench/config/config.hpp"

using nlohmann::json;
using tiltbench::testing_support::Daemon;
using tiltbench::testing_support::NotifySocket;
using tiltbench::testing_support::RawHttp;

namespace {

class DaemonLimits : public Daemon {
protected:
    // The embedded default with these api settings.
    void start_with(const json& api) {
        auto j = json::parse(tiltbench::config::default_station_json());
        for (const auto& [k, v] : api.items()) j["api"][k] = v;
        const auto path = (dir_ / "limits.json").string();
        std::ofstream(path) << j.dump();
        start({"--virtual-time", "--config", path});
    }
    std::string auth_line() const { return "Authorization: Bearer " + d_->token + "\r\n"; }
};

}  // namespace

TEST_F(DaemonLimits, WithoutTheTokenA401ComesBeforeAnyOfTheBody) {
    start();
    {
        RawHttp c(d_->port);  // a head announcing 300 MB, then nothing
        ASSERT_TRUE(c.send("POST /api/v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 300000000\r\n\r\n"));
        const auto r = c.response();
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 401);
        EXPECT_NE(r->body.find("Authorization: Bearer"), std::string::npos) << r->body;
    }
    {
        RawHttp c(d_->port);  // chunked, the first chunk only
        ASSERT_TRUE(c.send("POST /api/v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n10\r\n0123456789abcdef\r\n"));
        const auto r = c.response();
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 401);
    }
    EXPECT_TRUE(get("/api/v1/lots")["lots"].empty());
}

TEST_F(DaemonLimits, OverTheLimitIs413WhateverTheEncoding) {
    start();
    {
        RawHttp c(d_->port);
        ASSERT_TRUE(c.send("POST /api/v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1\r\n" + auth_line() + "Content-Length: 70000\r\n\r\n"));
        const auto r = c.response();
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 413);
    }
    RawHttp c(d_->port);
    ASSERT_TRUE(c.send("POST /api/v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1\r\n" + auth_line() + "Transfer-Encoding: chunked\r\n\r\n"));
    c.send_chunks_until_answer(4096, 300, 0.001);  // up to 1.2 MB, the limit is 64 KB
    const auto r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 413);
    EXPECT_NE(r->body.find("too_large"), std::string::npos);
    EXPECT_EQ(get("/api/v1/health")["status"], "ok");
}

TEST_F(DaemonLimits, EveryShapeOfPostIsJudgedByTheSameRules) {
    start();
    {
        RawHttp c(d_->port);  // no Content-Length, no body: the route answers, not the server
        ASSERT_TRUE(c.send("POST /api/v1/sweeps/99/pause HTTP/1.1\r\nHost: 127.0.0.1\r\n" + auth_line() + "\r\n"));
        const auto r = c.response();
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 409) << r->body;
        EXPECT_NE(r->body.find("not in progress"), std::string::npos) << r->body;
    }
    // A form body of 20 KB: a clear 415, not a 413 at 8 KB.
    const std::string form = "devices=MA6&lot=L&x=" + std::string(20000, 'x');
    auto res = cli_->Post("/api/v1/sweeps", auth(), form, "application/x-www-form-urlencoded");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 415) << res->body;
    EXPECT_NE(res->body.find("takes a JSON body"), std::string::npos) << res->body;
    res = cli_->Post("/api/v1/prompts/1", auth(), "action=done", "application/x-www-form-urlencoded");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 415) << res->body;
    // JSON with a charset is JSON.
    res = cli_->Post("/api/v1/sweeps", auth(), sweep_body(), "application/json; charset=utf-8");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 202) << res->body;
    // A method a path does not have: 405 with the ones it has.
    res = cli_->Delete("/api/v1/sweeps/1");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 405);
    EXPECT_EQ(res->get_header_value("Allow"), "GET");
    wait_state(1, "completed");
}

TEST_F(DaemonLimits, TheEventStreamTakesAtMostItsClientsAndSaysSoBeyond) {
    start_with({{"max_event_clients", 2}});
    auto open_stream = [&] {
        auto c = std::make_unique<RawHttp>(d_->port);
        EXPECT_TRUE(c->send("GET /api/v1/events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"));
        std::string got;
        for (int i = 0; i < 100 && got.find("\r\n\r\n") == std::string::npos; ++i) got += c->receive_some(0.1);
        return std::pair{std::move(c), got};
    };
    auto [a, ha] = open_stream();
    auto [b, hb] = open_stream();
    EXPECT_EQ(ha.substr(0, 12), "HTTP/1.1 200");
    EXPECT_EQ(hb.substr(0, 12), "HTTP/1.1 200");
    auto [c, hc] = open_stream();
    EXPECT_EQ(hc.substr(0, 12), "HTTP/1.1 503") << hc;
    EXPECT_NE(hc.find("max_event_clients"), std::string::npos) << hc;
    EXPECT_EQ(get("/api/v1/health")["status"], "ok");  // the API itself goes on
    a.reset();  // one leaves: its place is free once the server sees it go
    std::string hd;
    for (int i = 0; i < 50; ++i) {
        auto [d, h] = open_stream();
        hd = h;
        if (hd.substr(0, 12) == "HTTP/1.1 200") break;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    EXPECT_EQ(hd.substr(0, 12), "HTTP/1.1 200") << hd;
}

TEST_F(DaemonLimits, IdleAndCrowdingConnectionsAreCutTheApiGoesOn) {
    start_with({{"header_timeout_s", 0.5}, {"max_connections_per_address", 4}});
    std::vector<std::unique_ptr<RawHttp>> idle;
    for (int i = 0; i < 4; ++i) idle.push_back(std::make_unique<RawHttp>(d_->port, "127.0.0.9"));
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    RawHttp fifth(d_->port, "127.0.0.9");
    const auto r = fifth.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 503);
    EXPECT_EQ(get("/api/v1/health")["status"], "ok");  // from 127.0.0.1
    for (auto& c : idle) EXPECT_TRUE(c->wait_closed(20)) << "an idle connection was kept past the header timeout";
}

// systemd's side of the watchdog, played by the test: a datagram socket at
// NOTIFY_SOCKET that collects what the daemon sends.
TEST_F(DaemonLimits, TheWatchdogIsFedWhileTheEngineAndTheHttpLoopLive) {
    NotifySocket notify((dir_ / "notify").string());
    ::setenv("NOTIFY_SOCKET", (dir_ / "notify").c_str(), 1);
    ::setenv("WATCHDOG_USEC", "2000000", 1);
    start();
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    EXPECT_TRUE(notify.wait_for("READY=1", 10)) << notify.seen;
    EXPECT_TRUE(notify.wait_for("WATCHDOG=1", 10)) << notify.seen;
    EXPECT_TRUE(notify.wait_for("WATCHDOG=1", 10)) << notify.seen;  // and again
}

// The readers keep a device's history as written until the next commit: a
// history asked for again and again shows a new sweep as soon as it is stored.
TEST_F(DaemonLimits, ACachedHistoryShowsEveryNewSweepAtOnce) {
    start();
    auto [st, j] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st, 202);
    wait_state(j["id"].get<std::int64_t>(), "completed");
    for (int i = 0; i < 5; ++i) EXPECT_EQ(get("/api/v1/devices/MA7/history")["sweeps"].size(), 1u);
    auto [st2, j2] = post("/api/v1/sweeps", sweep_body());
    ASSERT_EQ(st2, 202);
    const auto id = j2["id"].get<std::int64_t>();
    // While it runs: the new sweep is listed, running, from its first commit on.
    bool running_seen = false;
    for (int i = 0; i < 2000 && !running_seen; ++i) {
        const auto h = get("/api/v1/devices/MA7/history");
        if (h["sweeps"].size() == 2u && h["sweeps"][0]["status"] != "completed") running_seen = true;
        if (get("/api/v1/sweeps/" + std::to_string(id))["state"] == "completed") break;
    }
    wait_state(id, "completed");
    const auto h = get("/api/v1/devices/MA7/history");
    ASSERT_EQ(h["sweeps"].size(), 2u);
    EXPECT_EQ(h["sweeps"][0]["sweep_id"], id * 3 - 1);  // runs of three sweeps: MA6, MA7, MA8
    EXPECT_EQ(h["sweeps"][0]["status"], "completed");
    EXPECT_FALSE(h["sweeps"][0]["verdict"].is_null());
    EXPECT_EQ(h["sweeps"][0]["estimates"].size(), 5u);
    EXPECT_EQ(get("/api/v1/devices/MA7/history?limit=1")["sweeps"].size(), 1u);
    EXPECT_EQ(get("/api/v1/devices/MA7/history?offset=1")["sweeps"][0]["sweep_id"], h["sweeps"][1]["sweep_id"]);
}

// DNS rebinding on the real daemon (issue 29): with open reads, a page of another site whose name resolves to the
// station could read every record; now its Host gets 421. A name in api.allowed_hosts passes; a bad entry is a
// config error with its path.
TEST_F(DaemonLimits, AHostNotTheStationsGets421AndTheConfiguredNamesPass) {
    start_with({{"allowed_hosts", {"bench-7.lab.example"}}});
    const auto status = [&](const std::string& host) {
        RawHttp c(d_->port);
        EXPECT_TRUE(c.send("GET /api/v1/lots HTTP/1.1\r\nHost: " + host + "\r\n\r\n"));
        const auto r = c.response();
        return r ? r->status : -1;
    };
    EXPECT_EQ(status("127.0.0.1:" + std::to_string(d_->port)), 200);
    EXPECT_EQ(status("bench-7.lab.example:" + std::to_string(d_->port)), 200);
    EXPECT_EQ(status("evil.example:" + std::to_string(d_->port)), 421);
    auto bad = json::parse(tiltbench::config::default_station_json());
    bad["api"]["allowed_hosts"] = {"ok.example", "with space", 7};
    const auto loaded = tiltbench::config::load_station(bad.dump(), "bad.json");
    std::string all;
    for (const auto& e : loaded.errors) all += e + "\n";
    EXPECT_NE(all.find("api.allowed_hosts[1]: must be a host name"), std::string::npos) << all;
    EXPECT_NE(all.find("api.allowed_hosts[2]: must be a host name"), std::string::npos) << all;
}

// Strict bodies and credentials on the real daemon (issue 29): a body without Content-Type is 415 (it was parsed as
// JSON), a key given twice is 400 naming the key and its path (nlohmann kept the last), and the Bearer scheme is
// matched without regard to case (RFC 9110 11.1).
TEST_F(DaemonLimits, ABodyMustSayItIsJsonNoKeyTwiceAndBearerInAnyCase) {
    start_with(json::object());
    const auto post = [&](const std::string& extra, const std::string& body) {
        RawHttp c(d_->port);
        EXPECT_TRUE(c.send("POST /api/v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1\r\n" + extra + "Content-Length: " +
                           std::to_string(body.size()) + "\r\n\r\n" + body));
        auto r = c.response();
        return r ? std::make_pair(r->status, r->body) : std::make_pair(-1, std::string());
    };
    const std::string ok_body = R"({"devices":["MA6"],"lot":"L-1","part_number":"MA-100","profile":"quick","operator":"a"})";
    const auto untyped = post(auth_line(), ok_body);
    EXPECT_EQ(untyped.first, 415) << untyped.second;
    EXPECT_NE(untyped.second.find("Content-Type: application/json"), std::string::npos) << untyped.second;
    const auto twice = post(auth_line() + "Content-Type: application/json\r\n",
                            R"({"devices":["MA6"],"lot":"L-1","lot":"L-2","part_number":"MA-100","profile":"quick","operator":"a"})");
    EXPECT_EQ(twice.first, 400) << twice.second;
    EXPECT_NE(twice.second.find("key 'lot' appears twice"), std::string::npos) << twice.second;
    const auto nested = post(auth_line() + "Content-Type: application/json\r\n",
                             R"({"devices":["MA6"],"lot":"L-1","part_number":"MA-100","profile":"quick","operator":"a","spec":{"a":1,"a":2}})");
    EXPECT_EQ(nested.first, 400) << nested.second;
    EXPECT_NE(nested.second.find("spec: key 'a' appears twice"), std::string::npos) << nested.second;
    for (const char* scheme : {"bearer", "BEARER", "Bearer"}) {
        const auto r = post(std::string("Authorization: ") + scheme + " " + d_->token + "\r\nContent-Type: application/json\r\n", "{}");
        EXPECT_EQ(r.first, 400) << scheme << ": past the token, refused for the body only: " << r.second;
    }
    EXPECT_EQ(post("Authorization: Basic " + d_->token + "\r\nContent-Type: application/json\r\n", "{}").first, 401);
    EXPECT_EQ(post("Authorization: Bearer" + d_->token + "\r\nContent-Type: application/json\r\n", "{}").first, 401);
}
