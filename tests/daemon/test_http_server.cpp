// The HTTP server on its own (daemon/api/server.hpp), in this process on a
// real loopback socket, with a small application of its own: keep-alive,
// timeouts, connection limits, the body rules, streams and their clients,
// the worker pool, the heartbeat the watchdog reads.
#include <gtest/gtest.h>

#include <atomic>
#include <future>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "raw_http.hpp"
#include "server.hpp"
#include "tiltbench/daemon/api.hpp"

using namespace tiltbench::daemon;
using tiltbench::testing_support::RawHttp;

namespace {

double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// /ok (loop), /echo (pool: the body back), /secret (401 at the head),
// /slow (pool: waits for `release`), /stream (a stream: sinks kept).
class ServerTest : public ::testing::Test {
protected:
    void start(http::Limits limits = {}) {
        limits.allowed_hosts.push_back("t");  // the Host the raw requests name
        server_ = std::make_unique<http::Server>(limits, [this](http::Request& rq) { return admit(rq); });
        std::string err;
        port_ = server_->bind("127.0.0.1", 0, err);
        ASSERT_GT(port_, 0) << err;
        thread_ = std::thread([this] { server_->serve(); });
    }
    void TearDown() override {
        release_.set_value();
        if (server_) server_->stop();
        if (thread_.joinable()) thread_.join();
        server_.reset();
    }

    http::Admission admit(http::Request& rq) {
        ++admitted_;
        const auto reply = [](std::string body) {
            http::Response r;
            r.body = std::move(body);
            return r;
        };
        if (rq.path == "/ok") return {std::nullopt, [=](const http::Request&) { return reply("{}"); }, false};
        if (rq.path == "/loop") {  // which thread admits it: the connection's loop
            std::lock_guard<std::mutex> lock(mu_);
            loops_.insert(std::this_thread::get_id());
            return {std::nullopt, [=](const http::Request&) { return reply("{}"); }, false};
        }
        if (rq.path == "/echo")
            return {std::nullopt,
                    [this, reply](const http::Request& q) {
                        ++handled_;
                        return reply(q.body + "|" + q.param("q").value_or("-"));
                    },
                    true};
        if (rq.path == "/secret") return {http::error(401, "unauthorized", "no"), {}, false};
        if (rq.path == "/slow")
            return {std::nullopt,
                    [this, reply](const http::Request&) {
                        released_.wait();
                        return reply("slow");
                    },
                    true};
        if (rq.path == "/stream")
            return {std::nullopt,
                    [this](const http::Request&) {
                        http::Response r;
                        r.content_type = "text/event-stream";
                        r.heartbeat = ": hb\n\n";
                        r.open = [this](std::shared_ptr<http::Sink> s) {
                            std::lock_guard<std::mutex> lock(mu_);
                            sinks_.push_back(std::move(s));
                        };
                        return r;
                    },
                    false};
        if (rq.path.ends_with(".svg") || rq.path.ends_with(".csv"))
            return {std::nullopt,
                    [](const http::Request& q) {
                        http::Response r;
                        r.content_type = q.path.ends_with(".svg") ? "image/svg+xml" : "text/csv; charset=utf-8";
                        r.body = "x";
                        return r;
                    },
                    false};
        return {http::error(404, "not_found", rq.path), {}, false};
    }
    // The status of one request on a connection of its own (-1: no answer).
    int status_of(const std::string& head) {
        RawHttp c(port_);
        EXPECT_TRUE(c.send(head));
        const auto r = c.response();
        return r ? r->status : -1;
    }
    std::size_t sinks() {
        std::lock_guard<std::mutex> lock(mu_);
        return sinks_.size();
    }
    std::shared_ptr<http::Sink> sink(std::size_t i) {
        std::lock_guard<std::mutex> lock(mu_);
        return sinks_.at(i);
    }
    bool wait_sinks(std::size_t n) {
        for (int i = 0; i < 500 && sinks() < n; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
        return sinks() >= n;
    }

    std::unique_ptr<http::Server> server_;
    std::thread thread_;
    int port_ = -1;
    std::atomic<int> admitted_{0}, handled_{0};
    std::promise<void> release_;
    std::shared_future<void> released_ = release_.get_future().share();
    std::mutex mu_;
    std::vector<std::shared_ptr<http::Sink>> sinks_;
    std::set<std::thread::id> loops_;
};

const std::string kGet = "GET /ok HTTP/1.1\r\nHost: t\r\n\r\n";

}  // namespace

TEST_F(ServerTest, AThousandRequestsOnOneKeepAliveConnection) {
    start();
    RawHttp c(port_);
    for (int i = 0; i < 1000; ++i) {
        ASSERT_TRUE(c.send(kGet)) << "request " << i;
        const auto r = c.response();
        ASSERT_TRUE(r) << "request " << i;
        ASSERT_EQ(r->status, 200) << r->head;
        ASSERT_EQ(r->head.find("onnection: close"), std::string::npos) << "request " << i << ": " << r->head;
    }
    EXPECT_EQ(server_->connections(), 1u);
    EXPECT_FALSE(c.closed());
}

// Connections go to the loops in turn; each connection's answers still come
// in its order, those a worker made (posted back to its loop) among them.
TEST_F(ServerTest, ConnectionsAreSharedAmongTheLoopsAndEachIsAnsweredInOrder) {
    http::Limits l;
    l.loop_threads = 3;
    start(l);
    constexpr int kClients = 12, kRequests = 100;
    std::vector<std::future<std::string>> clients;
    for (int k = 0; k < kClients; ++k)
        clients.push_back(std::async(std::launch::async, [this, k]() -> std::string {
            RawHttp c(port_);
            for (int i = 0; i < kRequests; ++i) {
                const std::string q = std::to_string(k) + "-" + std::to_string(i);
                // Two at once: the worker's answer must not overtake the loop's, nor the next.
                if (!c.send("GET /loop HTTP/1.1\r\nHost: t\r\n\r\nPOST /echo?q=" + q + " HTTP/1.1\r\nHost: t\r\nContent-Length: 1\r\n\r\nx"))
                    return "send " + q;
                const auto a = c.response(), b = c.response();
                if (!a || a->status != 200 || a->body != "{}") return "the /loop answer before " + q;
                if (!b || b->body != "x|" + q) return "echo " + q + ": " + (b ? b->body : "none");
            }
            return "";
        }));
    for (auto& f : clients) EXPECT_EQ(f.get(), "");
    std::lock_guard<std::mutex> lock(mu_);
    EXPECT_EQ(loops_.size(), 3u);  // 12 connections, 3 loops in turn: each has some
}

TEST_F(ServerTest, PipelinedRequestsAreAnsweredInOrder) {
    start();
    RawHttp c(port_);
    ASSERT_TRUE(c.send("POST /echo?q=1 HTTP/1.1\r\nHost: t\r\nContent-Length: 1\r\n\r\naPOST /echo?q=2 HTTP/1.1\r\nHost: t\r\nContent-Length: 1\r\n\r\nb"));
    const auto a = c.response(), b = c.response();
    ASSERT_TRUE(a && b);
    EXPECT_EQ(a->body, "a|1");
    EXPECT_EQ(b->body, "b|2");
}

TEST_F(ServerTest, AnIdleConnectionIsClosedAfterTheHeaderTimeout) {
    http::Limits l;
    l.header_timeout_s = 0.3;
    start(l);
    RawHttp c(port_);
    const double t0 = now_s();
    EXPECT_TRUE(c.wait_closed(20));
    EXPECT_GE(now_s() - t0, 0.25);  // the timeout, not a refusal
    EXPECT_EQ(admitted_, 0);
}

TEST_F(ServerTest, ASlowlorisHeadIsCutAtTheHeaderTimeout) {
    http::Limits l;
    l.header_timeout_s = 0.5;
    start(l);
    RawHttp c(port_);
    const std::string head = "GET /ok HTTP/1.1\r\nHost: t\r\nX-Trickle: " + std::string(200, 'a') + "\r\n\r\n";
    std::size_t sent = 0;
    // A byte every 20 ms: the head would take 4.7 s; the server closes at 0.5 s.
    while (sent < head.size() && c.send(head.substr(sent, 1))) {
        ++sent;
        c.receive_some(0.02);
        if (c.closed()) break;
    }
    EXPECT_TRUE(c.wait_closed(20));
    EXPECT_LT(sent, head.size()) << "the whole head went through";
    EXPECT_EQ(admitted_, 0);
}

TEST_F(ServerTest, AKeptAliveConnectionIsClosedAfterTheIdleTimeout) {
    http::Limits l;
    l.idle_timeout_s = 0.3;
    start(l);
    RawHttp c(port_);
    ASSERT_TRUE(c.send(kGet));
    ASSERT_TRUE(c.response());
    EXPECT_TRUE(c.wait_closed(20));
}

TEST_F(ServerTest, ConnectionsFromOneAddressAreLimitedOthersStillServed) {
    http::Limits l;
    l.max_per_address = 3;
    start(l);
    std::vector<std::unique_ptr<RawHttp>> held;
    for (int i = 0; i < 3; ++i) {
        held.push_back(std::make_unique<RawHttp>(port_, "127.0.0.5"));
        ASSERT_TRUE(held.back()->send(kGet));
        ASSERT_TRUE(held.back()->response());  // counted by now
    }
    RawHttp fourth(port_, "127.0.0.5");
    const auto r = fourth.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 503);
    EXPECT_NE(r->body.find("too many connections from this address"), std::string::npos) << r->body;
    EXPECT_TRUE(fourth.wait_closed(10));

    RawHttp other(port_, "127.0.0.6");
    ASSERT_TRUE(other.send(kGet));
    const auto o = other.response();
    ASSERT_TRUE(o);
    EXPECT_EQ(o->status, 200);

    held.pop_back();  // one leaves: room again
    for (int i = 0; i < 200 && server_->connections() > 3; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    RawHttp again(port_, "127.0.0.5");
    ASSERT_TRUE(again.send(kGet));
    const auto a = again.response();
    ASSERT_TRUE(a);
    EXPECT_EQ(a->status, 200);
}

TEST_F(ServerTest, ARefusalAtTheHeadComesBeforeTheBodyIsSent) {
    start();
    RawHttp c(port_);
    // A head that announces 100 MB; not a byte of it is sent.
    ASSERT_TRUE(c.send("POST /secret HTTP/1.1\r\nHost: t\r\nContent-Length: 100000000\r\n\r\n"));
    const auto r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 401);
    EXPECT_NE(r->head.find("onnection: close"), std::string::npos) << r->head;  // its body is never read
    EXPECT_TRUE(c.wait_closed(10));
}

TEST_F(ServerTest, ABodyOverTheLimitIs413ByContentLengthBeforeItIsSent) {
    http::Limits l;
    l.max_body_bytes = 4096;
    start(l);
    RawHttp c(port_);
    ASSERT_TRUE(c.send("POST /echo HTTP/1.1\r\nHost: t\r\nContent-Length: 4097\r\n\r\n"));
    const auto r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 413);
    EXPECT_NE(r->body.find("larger than the limit"), std::string::npos);
    EXPECT_EQ(handled_, 0);
}

TEST_F(ServerTest, AChunkedBodyOverTheLimitIs413AndNeverReachesTheHandler) {
    http::Limits l;
    l.max_body_bytes = 4096;
    start(l);
    RawHttp c(port_);
    ASSERT_TRUE(c.send("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: chunked\r\n\r\n"));
    const int chunks = c.send_chunks_until_answer(1024, 10000, 0.001);  // up to 10 MB, 1 KB a chunk
    const auto r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 413);
    EXPECT_LT(chunks, 10000);  // it did not read 10 MB first
    EXPECT_EQ(handled_, 0);

    // A chunked body within the limit is read whole.
    RawHttp ok(port_);
    ASSERT_TRUE(ok.send("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: chunked\r\n\r\n3\r\nabc\r\n2\r\nde\r\n0\r\n\r\n"));
    const auto o = ok.response();
    ASSERT_TRUE(o);
    EXPECT_EQ(o->status, 200);
    EXPECT_EQ(o->body, "abcde|-");
}

TEST_F(ServerTest, APostWithoutABodyAndAFormBodyReachTheHandler) {
    start();
    RawHttp c(port_);
    ASSERT_TRUE(c.send("POST /echo HTTP/1.1\r\nHost: t\r\n\r\n"));  // no Content-Length at all
    auto r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(r->body, "|-");
    const std::string form = "a=" + std::string(20000, 'x');  // over 8 KB, under the 64 KB limit
    ASSERT_TRUE(c.send("POST /echo HTTP/1.1\r\nHost: t\r\nContent-Type: application/x-www-form-urlencoded\r\nContent-Length: " +
                       std::to_string(form.size()) + "\r\n\r\n" + form));
    r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(r->body, form + "|-");
}

TEST_F(ServerTest, ExpectContinueGetsA100ThenTheAnswer) {
    start();
    RawHttp c(port_);
    ASSERT_TRUE(c.send("POST /echo HTTP/1.1\r\nHost: t\r\nContent-Length: 5\r\nExpect: 100-continue\r\n\r\n"));
    const auto cont = c.response();
    ASSERT_TRUE(cont);
    EXPECT_EQ(cont->status, 100);
    ASSERT_TRUE(c.send("hello"));
    const auto r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->body, "hello|-");
}

TEST_F(ServerTest, MalformedRequestsGetA400AndTheServerGoesOn) {
    start();
    for (const std::string bad : {"NOT HTTP AT ALL\r\n\r\n", "GET /ok%zz HTTP/1.1\r\nHost: t\r\n\r\n", "GET /echo?q=%4 HTTP/1.1\r\nHost: t\r\n\r\n",
                                  "GET /ok HTTP/1.1\r\nHost: t\r\nContent-Length: x\r\n\r\n"}) {
        RawHttp c(port_);
        ASSERT_TRUE(c.send(bad));
        const auto r = c.response();
        ASSERT_TRUE(r) << bad;
        EXPECT_EQ(r->status, 400) << bad;
    }
    RawHttp big(port_);
    ASSERT_TRUE(big.send("GET /ok HTTP/1.1\r\nHost: t\r\nX-Big: " + std::string(20000, 'h') + "\r\n\r\n"));
    const auto r = big.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 431);
    RawHttp c(port_);
    ASSERT_TRUE(c.send("GET /echo?q=a%20b+c HTTP/1.1\r\nHost: t\r\n\r\n"));
    const auto ok = c.response();
    ASSERT_TRUE(ok);
    EXPECT_EQ(ok->body, "|a b c");
}

TEST_F(ServerTest, ABlockingHandlerDoesNotHoldTheLoop) {
    start();
    RawHttp slow(port_);
    ASSERT_TRUE(slow.send("GET /slow HTTP/1.1\r\nHost: t\r\n\r\n"));
    for (int i = 0; i < 200 && admitted_ < 1; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    RawHttp fast(port_);
    ASSERT_TRUE(fast.send(kGet));
    const auto f = fast.response();
    ASSERT_TRUE(f);  // answered while /slow still waits
    EXPECT_EQ(f->status, 200);
    EXPECT_TRUE(slow.pending().empty());
    release_.set_value();
    release_ = {};  // TearDown's set_value goes to a fresh promise
    const auto s = slow.response();
    ASSERT_TRUE(s);
    EXPECT_EQ(s->body, "slow");
}

TEST_F(ServerTest, AStreamGetsWhatIsPushedAndHeartbeatsWhenIdle) {
    start();
    RawHttp c(port_);
    ASSERT_TRUE(c.send("GET /stream HTTP/1.1\r\nHost: t\r\n\r\n"));
    ASSERT_TRUE(wait_sinks(1));
    EXPECT_TRUE(sink(0)->push("data: one\n\n"));
    std::string got;
    for (int i = 0; i < 100 && got.find(": hb") == std::string::npos; ++i) got += c.receive_some(0.1);
    EXPECT_NE(got.find("text/event-stream"), std::string::npos) << got;
    EXPECT_NE(got.find("Transfer-Encoding: chunked"), std::string::npos) << got;
    EXPECT_NE(got.find("data: one"), std::string::npos) << got;
    EXPECT_NE(got.find(": hb"), std::string::npos) << got;  // nothing pushed for a second
    EXPECT_LT(got.find("data: one"), got.find(": hb"));
}

TEST_F(ServerTest, AStalledStreamClientIsDroppedTheOthersGetEverything) {
    http::Limits l;
    l.stream_queue_bytes = 256 * 1024;
    start(l);
    RawHttp reader(port_), stalled(port_, "127.0.0.1", 4096);  // stalled never reads, with a small window
    ASSERT_TRUE(reader.send("GET /stream HTTP/1.1\r\nHost: t\r\n\r\n"));
    ASSERT_TRUE(wait_sinks(1));
    ASSERT_TRUE(stalled.send("GET /stream HTTP/1.1\r\nHost: t\r\n\r\n"));
    ASSERT_TRUE(wait_sinks(2));
    const std::string event = "data: " + std::string(4090, 'Q') + "\n\n";  // Q: in no head, no chunk size
    constexpr int kEvents = 4096;  // 16 MB: far beyond the kernel's buffers and the queue
    std::atomic<bool> pushing{true};
    std::atomic<std::size_t> received{0};
    std::thread drain([&] {
        while (pushing || received < kEvents * event.size()) {
            const auto s = reader.receive_some(0.5);
            if (s.empty() && !pushing) break;
            received += static_cast<std::size_t>(std::count(s.begin(), s.end(), 'Q'));
        }
    });
    int stalled_refused_at = -1;
    for (int i = 0; i < kEvents; ++i) {
        ASSERT_TRUE(sink(0)->push(event)) << "the reading client was dropped at event " << i;
        if (stalled_refused_at < 0 && !sink(1)->push(event)) stalled_refused_at = i;
        // The reader keeps up (within 64 KB of what was pushed), however loaded the machine.
        while (static_cast<std::size_t>(i) * 4090 > received + 64 * 1024) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    pushing = false;
    drain.join();
    EXPECT_GE(stalled_refused_at, 0) << "the stalled client was never dropped";
    EXPECT_FALSE(sink(1)->alive());
    EXPECT_TRUE(sink(0)->alive());
    EXPECT_EQ(received, static_cast<std::size_t>(kEvents) * 4090);  // every byte of every event
    EXPECT_TRUE(stalled.wait_closed(10));
}

TEST_F(ServerTest, TheHeartbeatStopsWhileTheLoopIsStuckAndTheWatchdogSeesIt) {
    start();
    for (int i = 0; i < 300 && now_s() - server_->heartbeat_s() > 0.5; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    EXPECT_TRUE(service_alive(now_s(), now_s(), 10, server_->heartbeat_s(), 2.0));
    std::promise<void> unblock;
    auto blocked = unblock.get_future().share();
    server_->post_to_loop([blocked] { blocked.wait(); });
    std::this_thread::sleep_for(std::chrono::milliseconds(2500));
    const double stale = now_s() - server_->heartbeat_s();
    EXPECT_GE(stale, 2.0);
    EXPECT_FALSE(service_alive(now_s(), now_s(), 10, server_->heartbeat_s(), 2.0));
    RawHttp c(port_);
    ASSERT_TRUE(c.send(kGet));
    EXPECT_FALSE(c.response(0.3));  // the loop is stuck: no answer
    unblock.set_value();
    const auto r = c.response();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    for (int i = 0; i < 300 && now_s() - server_->heartbeat_s() > 1.5; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    EXPECT_TRUE(service_alive(now_s(), now_s(), 10, server_->heartbeat_s(), 2.0));
}

TEST(PercentDecode, PathsAndQueries) {
    EXPECT_EQ(http::percent_decode("/a%20b+c", false), "/a b+c");
    EXPECT_EQ(http::percent_decode("a%20b+c", true), "a b c");
    EXPECT_EQ(http::percent_decode("%41%6a", true), "Aj");
    EXPECT_FALSE(http::percent_decode("%", true));
    EXPECT_FALSE(http::percent_decode("%4", true));
    EXPECT_FALSE(http::percent_decode("%zz", true));
    EXPECT_FALSE(http::percent_decode("a%00b", false));  // no NUL into a serial or a lot name
}

// Headers on every answer (issue 29): nosniff on all, JSON and refusals too; an SVG contained by its own CSP and
// shown inline, a CSV an attachment, each with a file name made of the path's segments and nothing a shell or a
// header could misread.
TEST_F(ServerTest, EveryAnswerIsNosniffAndAnSvgOrCsvIsContainedAndNamed) {
    start();
    RawHttp c(port_);
    const auto get = [&](const std::string& path) {
        EXPECT_TRUE(c.send("GET " + path + " HTTP/1.1\r\nHost: t\r\n\r\n"));
        auto r = c.response();
        EXPECT_TRUE(r) << path;
        return r ? r->head : std::string();
    };
    for (const char* path : {"/ok", "/nothing-here", "/secret"})
        EXPECT_NE(get(path).find("X-Content-Type-Options: nosniff"), std::string::npos) << path;
    const auto svg = get("/api/v1/lots/L%2F1%22%3B%20x/plots/histogram.svg");
    EXPECT_NE(svg.find("X-Content-Type-Options: nosniff"), std::string::npos) << svg;
    EXPECT_NE(svg.find("Content-Security-Policy: default-src 'none'; style-src 'unsafe-inline'"), std::string::npos) << svg;
    EXPECT_NE(svg.find("Content-Disposition: inline; filename=\"lots-L_1___x-plots-histogram.svg\""), std::string::npos) << svg;
    const auto csv = get("/api/v1/devices/MA6/history.csv");
    EXPECT_NE(csv.find("Content-Disposition: attachment; filename=\"devices-MA6-history.csv\""), std::string::npos) << csv;
    EXPECT_EQ(csv.find("Content-Security-Policy"), std::string::npos) << csv;
    EXPECT_EQ(get("/ok").find("Content-Disposition"), std::string::npos);
}

// DNS rebinding (issue 29): a page of another site whose name resolves to the station names its own Host; it gets
// 421 and no record. Loopback's names, the bound address and the configured names pass, with or without a port;
// HTTP/1.1 without a Host is 400; HTTP/1.0 may omit it.
TEST_F(ServerTest, AHostNotTheStationsIsMisdirectedAndNoneIsABadRequest) {
    start();
    const auto status = [&](const std::string& head) { return status_of(head); };
    for (const char* host : {"127.0.0.1", "127.0.0.1:8470", "localhost", "LOCALHOST:1", "localhost.", "[::1]:8470", "::1", "t"})
        EXPECT_EQ(status(std::string("GET /ok HTTP/1.1\r\nHost: ") + host + "\r\n\r\n"), 200) << host;
    for (const char* host : {"evil.example", "evil.example:8470", "127.0.0.2", "[::2]:80", "localhost.evil.example", ""})
        EXPECT_EQ(status(std::string("GET /ok HTTP/1.1\r\nHost: ") + host + "\r\n\r\n"), 421) << host;
    EXPECT_EQ(status("GET /ok HTTP/1.1\r\n\r\n"), 400);
    EXPECT_EQ(status("GET /ok HTTP/1.0\r\n\r\n"), 200);
    EXPECT_EQ(admitted_.load(), 9) << "a misdirected request reaches no route";
}

// Strict framing (issue 29): a header continued on a line that begins with a space or a tab (obsolete line folding:
// Beast unfolds it silently, so a folded Transfer-Encoding was taken as chunked) is 400; a request's
// Transfer-Encoding is exactly chunked, once, never beside a Content-Length. The server goes on.
TEST_F(ServerTest, ObsoleteLineFoldingAndEveryTransferEncodingButChunkedAre400) {
    start();
    const auto status = [&](const std::string& head) { return status_of(head); };
    EXPECT_EQ(status("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding:\r\n chunked\r\n\r\n1\r\na\r\n0\r\n\r\n"), 400);
    EXPECT_EQ(status("GET /ok HTTP/1.1\r\nHost: t\r\nX-A: one\r\n\ttwo\r\n\r\n"), 400);
    EXPECT_EQ(status("GET /ok HTTP/1.1\r\n Host: t\r\n\r\n"), 400);
    EXPECT_EQ(status("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: identity\r\nContent-Length: 1\r\n\r\na"), 400);
    EXPECT_EQ(status("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: gzip, chunked\r\n\r\n1\r\na\r\n0\r\n\r\n"), 400);
    EXPECT_EQ(status("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: chunked\r\nContent-Length: 1\r\n\r\n1\r\na\r\n0\r\n\r\n"), 400);
    EXPECT_EQ(status("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: chunked\r\nTransfer-Encoding: chunked\r\n\r\n1\r\na\r\n0\r\n\r\n"), 400);
    EXPECT_EQ(handled_.load(), 0) << "none reached the handler";
    EXPECT_EQ(status("POST /echo HTTP/1.1\r\nHost: t\r\nTransfer-Encoding: Chunked\r\n\r\n1\r\na\r\n0\r\n\r\n"), 200);
    EXPECT_EQ(status("GET /ok HTTP/1.1\r\nHost: t\r\nX-A: a b\r\n\r\n"), 200) << "spaces inside a value are fine";
    EXPECT_EQ(handled_.load(), 1);
}
