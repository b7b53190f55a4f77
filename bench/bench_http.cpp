// REST under load and abuse, with a sweep running, beside nginx in the same
// run. A database of 100,000 devices (one sweep each) and one device with 20
// sweeps; the real tiltbenchd on loopback running the paper profile on the
// simulated bench in real time.
//
//  1. Speed: wrk (2 threads, 16 connections) on /health, on one 20-sweep
//     device history asked again and again (the readers' answer cache holds
//     it until the next commit: one a point, with the sweep running), and on
//     the history of one of 1,000 20-sweep devices at random (the answer
//     cache holds all 1,000 between two point commits: each round prints
//     how many answers were kept and how many made, the SQL and the JSON
//     writer, with /metrics' counters); then nginx serving the same
//     bytes as static files, alternating, `rounds` times; medians and ratios.
//  2. Load and abuse, all at once: 200 event-stream clients (4 addresses),
//     64 idle sockets, 20 slowloris clients (a header byte a second,
//     reconnecting when cut); meanwhile /health on one keep-alive connection
//     every 10 ms (median, p99, max) and RSS sampled every 100 ms; then a
//     300 MB chunked body without a token (401 before it is read), a chunked
//     body over the limit with the token (413), 1,000 requests on one
//     keep-alive connection, and a POST abort of the sweep.
//
//   build/bench/bench_http [seconds=5] [rounds=3] [abuse_seconds=15]
#include <httplib.h>
#include <poll.h>
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <thread>

#include "daemon_process.hpp"
#include "raw_http.hpp"
#include "tiltbench/db/store.hpp"

using namespace tiltbench;
using testing_support::RawHttp;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

namespace {

constexpr int kDevices = 100000, kHistoryDevices = 1000;
const char* const kEstimators[] = {"sine_fit", "harmonic_fit", "analytical_fit", "differential", "reciprocal_differential"};

long rss_kb(int pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/status");
    std::string line;
    while (std::getline(in, line))
        if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
    return -1;
}

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}
double quantile(std::vector<double> v, double q) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

bool have(const char* tool) { return std::system((std::string("command -v ") + tool + " >/dev/null 2>&1").c_str()) == 0; }

// wrk's requests/s for a URL, or -1.
double wrk(const std::string& url, double seconds) {
    const std::string cmd = "wrk -t2 -c16 -d" + std::to_string(static_cast<int>(seconds)) + "s " + url + " 2>&1";  // url may start with -s script
    FILE* p = ::popen(cmd.c_str(), "r");
    if (!p) return -1;
    char line[512];
    double rate = -1;
    long non2xx = 0;
    while (std::fgets(line, sizeof line, p)) {
        std::sscanf(line, "Requests/sec: %lf", &rate);
        std::sscanf(line, "  Non-2xx or 3xx responses: %ld", &non2xx);
    }
    ::pclose(p);
    if (non2xx > 0) std::printf("  (wrk: %ld non-2xx answers from %s)\n", non2xx, url.c_str());
    return rate;
}

void make_database(const std::string& path) {
    const auto t0 = Clock::now();
    auto s = db::Store::open(path, {db::kLatestSchema, false, 5000, false});
    const auto st = s.ensure_station("sim-station");
    const auto lot = s.ensure_lot("BENCH", "MA-100");
    std::mt19937 rng(1);
    std::normal_distribution<double> e(0.4, 0.3);
    db::RunInfo info;
    info.station_id = st;
    info.lot_id = lot;
    info.part_number = "MA-100";
    info.operator_name = "bench";
    info.profile = "paper";
    info.software_version = "bench";
    auto one_sweep = [&](auto run, const std::string& serial, const char* channel) {
        const auto dev = s.ensure_device(serial, "MA-100");
        const auto sw = s.begin_sweep({run, dev, channel, 0, std::nullopt, ""});
        std::vector<db::EstimateRow> est;
        const double v = e(rng);
        for (const char* n : kEstimators) est.push_back({n, true, v, 0.2, "{}", 2.09, 0.1});
        s.complete_sweep(sw, est, db::Verdict{std::fabs(v) < 1, 1.0, "sine_fit", v});
    };
    for (int r = 0; r < kDevices / 10; ++r) {
        const auto run = s.begin_run(info);
        for (int k = 0; k < 10; ++k) one_sweep(run, "SN" + std::to_string(r * 10 + k), "A");
    }
    // 1,000 devices with 20 sweeps each: a run of 10 devices, 20 times per group of 10.
    for (int g = 0; g < kHistoryDevices / 10; ++g)
        for (int r = 0; r < 20; ++r) {
            const auto run = s.begin_run(info);
            for (int k = 0; k < 10; ++k) one_sweep(run, "H20-" + std::to_string(g * 10 + k), "A");
        }
    std::printf("database: %d devices with a sweep, %d with 20, in %.1f s\n", kDevices, kHistoryDevices,
                std::chrono::duration<double>(Clock::now() - t0).count());
}

// nginx on `port` serving `root` as static files, for as long as this lives.
struct Nginx {
    Nginx(const std::string& dir, int port) : conf(dir + "/nginx.conf") {
        std::ofstream(conf) << "worker_processes auto;\npid " << dir << "/nginx.pid;\nerror_log " << dir
                            << "/nginx.err;\nevents { worker_connections 1024; }\nhttp { access_log off; "
                               "keepalive_requests 1000000; default_type application/json;\n  server { listen 127.0.0.1:"
                            << port << "; root " << dir << "/www; } }\n";
        ok = std::system(("nginx -c " + conf).c_str()) == 0;
    }
    ~Nginx() {
        if (ok && std::system(("nginx -c " + conf + " -s stop").c_str()) != 0) std::fprintf(stderr, "bench_http: nginx -s stop failed\n");
    }
    std::string conf;
    bool ok = false;
};

std::string get_body(int port, const std::string& path) {
    httplib::Client c("127.0.0.1", port);
    auto r = c.Get(path.c_str());
    return r ? r->body : std::string();
}

// The answer cache's counters in the station's /metrics.
struct CacheCounts {
    double loop = 0, worker = 0, made = 0;
};
CacheCounts cache_counts(int port) {
    CacheCounts c;
    const auto text = get_body(port, "/metrics");
    const auto value = [&](const std::string& name) {
        const auto at = text.find("\n" + name + " ");
        return at == std::string::npos ? 0.0 : std::atof(text.c_str() + at + name.size() + 2);
    };
    c.loop = value("tiltbench_answer_cache_hits_total{on=\"loop\"}");
    c.worker = value("tiltbench_answer_cache_hits_total{on=\"worker\"}");
    c.made = value("tiltbench_answer_cache_made_total");
    return c;
}

void speed(const testing_support::DaemonProcess& d, const std::string& dir, double seconds, int rounds) {
    std::printf("\n== speed, with the sweep running: tiltbenchd vs nginx serving the same bytes (wrk -t2 -c16) ==\n");
    if (!have("wrk") || !have("nginx")) {
        std::printf("wrk or nginx missing (apt-get install wrk nginx-light): no comparison\n");
        return;
    }
    const std::string health = "/api/v1/health";
    const auto history = [](int k) { return "/api/v1/devices/H20-" + std::to_string(k) + "/history"; };
    // nginx serves each answer as a file, fetched from tiltbenchd first.
    fs::create_directories(dir + "/www/api/v1");
    std::ofstream(dir + "/www" + health) << get_body(d.port, health);
    std::ofstream(dir + "/www/metrics") << get_body(d.port, "/metrics");
    std::size_t bytes = 0;
    for (int k = 0; k < kHistoryDevices; ++k) {
        fs::create_directories(dir + "/www/api/v1/devices/H20-" + std::to_string(k));
        const auto body = get_body(d.port, history(k) + "?limit=20");
        bytes += body.size();
        std::ofstream(dir + "/www" + history(k)) << body;
    }
    std::printf("a 20-sweep history: %zu bytes on average\n", bytes / kHistoryDevices);
    // wrk picks a device at random for every request.
    std::ofstream(dir + "/random.lua") << "math.randomseed(7)\nrequest = function()\n  return wrk.format(\"GET\", "
                                          "\"/api/v1/devices/H20-\" .. math.random(0, "
                                       << kHistoryDevices - 1 << ") .. \"/history?limit=20\")\nend\n";
    constexpr int kNginxPort = 18471;
    Nginx ng(dir, kNginxPort);
    if (!ng.ok) {
        std::printf("nginx did not start: no comparison\n");
        return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const std::string ours = "http://127.0.0.1:" + std::to_string(d.port), theirs = "http://127.0.0.1:" + std::to_string(kNginxPort);
    const std::string random = " -s " + dir + "/random.lua ";
    struct Case {
        const char* name;
        std::string a, b;
    };
    const Case cases[] = {
        {"/health", ours + health, theirs + health},
        {"/metrics", ours + "/metrics", theirs + "/metrics"},
        {"one 20-sweep history, again and again", ours + history(0) + "?limit=20", theirs + history(0)},
        {"a 20-sweep history of 1000 devices at random", random + ours, random + theirs},
    };
    for (const auto& c : cases) {
        std::vector<double> a, b, ratio;
        for (int r = 0; r < rounds; ++r) {
            const auto before = cache_counts(d.port);
            a.push_back(wrk(c.a, seconds));
            const auto after = cache_counts(d.port);
            b.push_back(wrk(c.b, seconds));
            ratio.push_back(a.back() / b.back());
            std::printf("%s, round %d: tiltbenchd %.0f req/s, nginx %.0f req/s, ratio %.2f\n", c.name, r + 1, a.back(), b.back(),
                        ratio.back());
            // What the station's answers were: kept (on the loop, by a worker) or made (the SQL and the JSON writer).
            const double loop = after.loop - before.loop, worker = after.worker - before.worker, made = after.made - before.made;
            if (loop + worker + made > 0)
                std::printf("  its answer cache: %.0f%% given on the loop, %.0f%% by a worker, %.0f%% made (%.0f made/s)\n",
                            100 * loop / (loop + worker + made), 100 * worker / (loop + worker + made),
                            100 * made / (loop + worker + made), made / seconds);
        }
        std::printf("%s: median tiltbenchd %.0f req/s, nginx %.0f req/s; ratio of medians %.2f (rounds %.2f..%.2f)\n", c.name,
                    median(a), median(b), median(a) / median(b), *std::min_element(ratio.begin(), ratio.end()),
                    *std::max_element(ratio.begin(), ratio.end()));
    }
}

void abuse(testing_support::DaemonProcess& d, std::int64_t run, double seconds) {
    std::printf("\n== load and abuse, all at once, with the sweep running ==\n");
    std::atomic<bool> stop{false};
    std::atomic<long> peak_rss{rss_kb(d.pid())};
    std::thread sampler([&] {
        while (!stop) {
            peak_rss = std::max(peak_rss.load(), rss_kb(d.pid()));
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
    });

    // 200 event-stream clients, 50 from each of 4 addresses, read by one thread.
    std::vector<std::unique_ptr<RawHttp>> streams;
    for (int i = 0; i < 200; ++i) {
        streams.push_back(std::make_unique<RawHttp>(d.port, "127.0.1." + std::to_string(1 + i / 50)));
        streams.back()->send("GET /api/v1/events HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: text/event-stream\r\n\r\n");
    }
    std::atomic<long> stream_bytes{0}, streams_open{200}, streams_refused{0};
    std::thread reader([&] {
        std::vector<bool> seen_head(streams.size(), false);
        while (!stop) {
            long open = 0;
            for (std::size_t i = 0; i < streams.size(); ++i) {
                const auto s = streams[i]->receive_some(0);
                if (!seen_head[i] && !s.empty()) {
                    seen_head[i] = true;
                    if (s.rfind("HTTP/1.1 200", 0) != 0) ++streams_refused;
                }
                stream_bytes += static_cast<long>(s.size());
                if (!streams[i]->closed()) ++open;
            }
            streams_open = open;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
    });
    // 64 idle sockets: connected, never a byte.
    std::vector<std::unique_ptr<RawHttp>> idle;
    for (int i = 0; i < 64; ++i) idle.push_back(std::make_unique<RawHttp>(d.port, "127.0.2.1"));
    // 20 slowloris clients: a header byte a second each, a new connection when cut.
    std::atomic<long> loris_cut{0};
    std::thread loris([&] {
        const std::string head = "GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + std::string(4000, 'z') + "\r\n\r\n";
        std::vector<std::unique_ptr<RawHttp>> c;
        std::vector<std::size_t> sent(20, 0);
        for (int i = 0; i < 20; ++i) c.push_back(std::make_unique<RawHttp>(d.port, "127.0.3.1"));
        while (!stop) {
            for (int i = 0; i < 20; ++i) {
                c[i]->receive_some(0);
                if (c[i]->closed() || !c[i]->send(head.substr(sent[i] % head.size(), 1))) {
                    ++loris_cut;
                    c[i] = std::make_unique<RawHttp>(d.port, "127.0.3.1");
                    sent[i] = 0;
                } else {
                    ++sent[i];
                }
            }
            std::this_thread::sleep_for(std::chrono::seconds(1));
        }
    });
    std::this_thread::sleep_for(std::chrono::seconds(1));

    // /health every 10 ms on one keep-alive connection; a fresh connection every 100th.
    std::vector<double> lat, fresh;
    long failures = 0;
    {
        RawHttp c(d.port);
        const auto until = Clock::now() + std::chrono::duration<double>(seconds);
        for (int i = 0; Clock::now() < until; ++i) {
            const auto a = Clock::now();
            const bool ok = c.send("GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n") && c.response(5).has_value();
            const double ms = std::chrono::duration<double, std::milli>(Clock::now() - a).count();
            if (!ok) ++failures;
            lat.push_back(ms);
            if (i % 100 == 0) {
                const auto b = Clock::now();
                RawHttp f(d.port, "127.0.0.2");
                if (!f.send("GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n") || !f.response(5)) ++failures;
                fresh.push_back(std::chrono::duration<double, std::milli>(Clock::now() - b).count());
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
    }
    long idle_closed = 0;
    for (auto& s : idle) idle_closed += s->wait_closed(0.01) ? 1 : 0;
    std::printf("/health over %.0f s: %zu requests, median %.2f ms, p99 %.2f ms, max %.2f ms, %ld failed; "
                "on a fresh connection: median %.2f ms, p99 %.2f ms\n",
                seconds, lat.size(), median(lat), quantile(lat, 0.99), quantile(lat, 1.0), failures, median(fresh),
                quantile(fresh, 0.99));
    std::printf("event streams: %ld of 200 open, %ld refused, %.1f kB received; idle sockets closed by the header timeout: "
                "%ld of 64; slowloris connections cut: %ld\n",
                streams_open.load(), streams_refused.load(), stream_bytes / 1024.0, idle_closed, loris_cut.load());

    // 300 MB chunked, no token: the 401 comes before the body is read.
    {
        RawHttp c(d.port);
        c.send("POST /api/v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n");
        const auto a = Clock::now();
        const int sent = c.send_chunks_until_answer(1 << 20, 300, 0);  // 1 MB chunks
        const auto r = c.response(5);
        // (What the client got into the socket before the answer: the kernel's buffers, not the daemon, took it.)
        std::printf("300 MB chunked without a token: %d in %.1f ms, %d MB offered into the socket\n", r ? r->status : -1,
                    std::chrono::duration<double, std::milli>(Clock::now() - a).count(), sent);
    }
    // With the token, over the limit: 413.
    {
        RawHttp c(d.port);
        c.send("POST /api/v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer " + d.token + "\r\nTransfer-Encoding: chunked\r\n\r\n");
        const int sent = c.send_chunks_until_answer(1 << 16, 4800, 0);  // 64 kB chunks, up to 300 MB
        const auto r = c.response(5);
        std::printf("chunked over the 64 kB limit with the token: %d, %.1f MB offered into the socket\n", r ? r->status : -1,
                    sent * 64 / 1024.0);
    }
    // 1,000 requests on one keep-alive connection.
    {
        RawHttp c(d.port);
        int ok = 0;
        for (int i = 0; i < 1000; ++i)
            if (c.send("GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n") && c.response(5)) ++ok;
        std::printf("1000 requests on one keep-alive connection: %d answered, connection %s\n", ok,
                    c.closed() ? "closed" : "still open");
    }
    // The abort goes through while all of it is connected.
    {
        httplib::Client c("127.0.0.1", d.port);
        c.set_read_timeout(10, 0);
        const auto a = Clock::now();
        auto r = c.Post(("/api/v1/sweeps/" + std::to_string(run) + "/abort").c_str(), {{"Authorization", "Bearer " + d.token}},
                        "", "application/json");
        std::printf("POST abort: %d in %.1f ms\n", r ? r->status : -1, std::chrono::duration<double, std::milli>(Clock::now() - a).count());
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    stop = true;
    loris.join();
    reader.join();
    sampler.join();
    std::printf("RSS: peak %.1f MB through it all, %.1f MB after\n", peak_rss / 1024.0, rss_kb(d.pid()) / 1024.0);
}

}  // namespace

int main(int argc, char** argv) {
    const double seconds = argc > 1 ? std::atof(argv[1]) : 5.0;
    const int rounds = argc > 2 ? std::max(1, std::atoi(argv[2])) : 3;
    const double abuse_s = argc > 3 ? std::atof(argv[3]) : 15.0;
    ::signal(SIGPIPE, SIG_IGN);
    std::setvbuf(stdout, nullptr, _IOLBF, 0);  // each line as it comes, into a file too
    const std::string dir = "/tmp/tiltbench-bench-http";
    fs::remove_all(dir);
    fs::create_directories(dir);
    make_database(dir + "/t.db");
    testing_support::DaemonProcess d(TILTBENCHD, dir);
    std::this_thread::sleep_for(std::chrono::seconds(1));
    std::printf("tiltbenchd idle RSS: %.1f MB\n", rss_kb(d.pid()) / 1024.0);

    httplib::Client c("127.0.0.1", d.port);
    auto r = c.Post("/api/v1/sweeps", {{"Authorization", "Bearer " + d.token}},
                    R"({"devices":["MA6","MA7","MA8"],"lot":"L1","part_number":"MA-100","profile":"paper"})", "application/json");
    if (!r || r->status != 202) {
        std::printf("could not start a sweep\n");
        return 1;
    }
    const auto run = nlohmann::json::parse(r->body)["id"].get<std::int64_t>();
    speed(d, dir, seconds, rounds);
    abuse(d, run, abuse_s);
    const auto j = nlohmann::json::parse(c.Get(("/api/v1/sweeps/" + std::to_string(run)).c_str())->body);
    std::printf("sweep: state %s, point %d of %d, reason '%s'\n", j["state"].get<std::string>().c_str(),
                j["progress"]["point"].get<int>(), j["progress"]["points_total"].get<int>(),
                j["progress"]["reason"].get<std::string>().c_str());
    return 0;
}
