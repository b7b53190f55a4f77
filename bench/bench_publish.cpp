// Publishing at station scale, on this machine:
//
//  1. A station's SQLite with a backlog of determinations (eight devices a
//     run) made while its MES was unreachable, each with its event.
//  2. A sweep's point commit (eight devices' points in one transaction,
//     synchronous=FULL as the service commits, one every 20 ms), timed in
//     interleaved rounds of three parts, 50 commits each, the order turning
//     each round, until the backlog is gone:
//       - alone: no publisher;
//       - publishing: a webhook publisher drains the backlog at the service's
//         settings while a run sweeps (in_run: max_events_per_s_in_run) to a
//         receiver on loopback (cpp-httplib, checks nothing, answers 200; its
//         threads at nice +10, as the publisher's: the MES is another machine);
//       - the peer: a bare cpp-httplib client POSTing the same messages at the
//         same pace, no database: what the traffic and the receiver alone cost
//         the commits here.
//     Printed: each round's medians and ratios, min / median / max of the
//     ratios (the figure: the median publishing round at most 1.10), the
//     drain rate; then a bare client unpaced (the receiver's ceiling).
//
//   build/bench/bench_publish [determinations=2000] [place_every_s=1] [max_events_per_s_in_run=100]
#include <httplib.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "temp_dir.hpp"
#include "tiltbench/db/store.hpp"
#include "tiltbench/publish/message.hpp"
#include "tiltbench/publish/publisher.hpp"
#include "tiltbench/publish/webhook.hpp"

using namespace tiltbench;
using clk = std::chrono::steady_clock;

namespace {

double since_s(clk::time_point t0) { return std::chrono::duration<double>(clk::now() - t0).count(); }

double quantile(std::vector<double> v, double q) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

struct Run8 {
    std::int64_t run = 0;
    std::vector<std::int64_t> sweeps, devices;
};

Run8 begin_run(db::Store& s, std::int64_t station, std::int64_t lot, int k) {
    db::RunInfo info;
    info.station_id = station;
    info.lot_id = lot;
    info.part_number = "MA-100";
    info.operator_name = "bench";
    info.profile = "paper";
    info.software_version = "bench";
    info.config_json = std::string(2000, 'c');
    Run8 r;
    r.run = s.begin_run(info);
    for (int d = 0; d < 8; ++d) {
        r.devices.push_back(s.ensure_device("D" + std::to_string(k) + "-" + std::to_string(d), "MA-100"));
        r.sweeps.push_back(s.begin_sweep({r.run, r.devices.back(), "ch" + std::to_string(d), 0, std::nullopt, ""}));
    }
    return r;
}

void commit_point(db::Store& s, const Run8& r, int seq) {
    std::vector<db::PointRow> pts;
    for (const auto sw : r.sweeps) pts.push_back({sw, seq, -110.0 + seq, -110.0 + seq + 0.00123, 0.0011, 2.512345678, 0.000321, 16, ""});
    s.add_points(pts);
}

std::vector<double> commit_times(db::Store& s, std::int64_t station, std::int64_t lot, const std::atomic<bool>& stop, std::size_t at_most) {
    std::vector<double> t;
    Run8 r = begin_run(s, station, lot, 999999);
    int seq = 0;
    while (!stop && t.size() < at_most) {
        if (seq == 200) {
            r = begin_run(s, station, lot, 999998 - static_cast<int>(t.size()));
            seq = 0;
        }
        const auto t0 = clk::now();
        commit_point(s, r, seq++);
        t.push_back(since_s(t0));
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return t;
}

}  // namespace

int main(int argc, char** argv) {
    const int determinations = argc > 1 ? std::stoi(argv[1]) : 2000;
    testing_support::TempDir dir("tiltbench-bench-publish");
    const auto path = (dir / "station.db").string();
    std::ofstream(dir / "secret") << "bench-secret\n";

    // 1. The backlog: determinations, each with its event.
    auto t0 = clk::now();
    std::int64_t station = 0, lot = 0;
    {
        db::OpenOptions o;
        o.durable = false;  // the load only
        auto s = db::Store::open(path, o);
        station = s.ensure_station("bench-a");
        lot = s.ensure_lot("L-1", "MA-100");
        for (int k = 0; k * 8 < determinations; ++k) {
            const auto r = begin_run(s, station, lot, k);
            for (int p = 0; p < 3; ++p) commit_point(s, r, p);
            for (int d = 0; d < 8; ++d) {
                db::Determination det;
                det.device_id = r.devices[static_cast<std::size_t>(d)];
                det.lot_id = lot;
                det.part_number = "MA-100";
                det.state = db::DeterminationState::pass;
                det.value_deg = 0.1 * d;
                det.u_deg = 0.05;
                det.expanded_u_deg = 0.1;
                det.k = 2;
                det.limit_deg = 1.0;
                det.estimator = "sine_fit";
                det.sweep_ids = {r.sweeps[static_cast<std::size_t>(d)]};
                det.sweep_id = r.sweeps[static_cast<std::size_t>(d)];
                det.run_id = r.run;
                s.add_determination(det);
            }
        }
    }
    auto s = db::Store::open(path);  // synchronous=FULL, as the service
    const auto backlog = s.publish_backlog("mes").events;
    std::printf("backlog: %lld events made in %.1f s\n", static_cast<long long>(backlog), since_s(t0));

    // The receiver: answers 200 to every POST.
    httplib::Server receiver;
    std::atomic<long> received{0};
    receiver.Post("/hook", [&](const httplib::Request&, httplib::Response& res) {
        ++received;
        res.set_content("{}", "application/json");
    });
    receiver.set_tcp_nodelay(true);
    const int port = receiver.bind_to_any_port("127.0.0.1");
    // The MES is another machine: here its threads (made by this one, which they take their nice value from)
    // run below the station's, as the publisher's own thread does, so they do not take the sweep's CPU.
    std::thread serving([&] {
        setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), 10);
        receiver.listen_after_bind();
    });

    // 2 and 3, interleaved: rounds of `kHalf` commits with no publisher and
    // `kHalf` with one draining the backlog (a publisher made for the half
    // and stopped after it, at the service's settings), in alternating order,
    // so the disk's own drift and the file's growth fall on both sides alike.
    publish::PublisherSettings ps;
    ps.name = "mes";
    ps.database_path = path;
    ps.site = {"bench-a", "http://bench-a:8470"};
    ps.idle_s = 0.05;
    if (argc > 2) ps.place_every_s = std::stod(argv[2]);
    if (argc > 3) ps.max_events_per_s_in_run = std::stod(argv[3]);
    std::printf("publisher: place written at most every %.3f s, paced at %.0f events/s while a run sweeps (as here: the commits "
                "are a sweep's), %.0f/s idle\n",
                ps.place_every_s, ps.max_events_per_s_in_run, ps.max_events_per_s);
    publish::WebhookSettings ws;
    ws.url = "http://127.0.0.1:" + std::to_string(port) + "/hook";
    ws.secret_file = (dir / "secret").string();
    constexpr std::size_t kPart = 50;  // about a second of commits, 20 ms apart
    db::Store reader = db::Store::open(path);
    std::vector<std::string> sample;  // the peer's messages, composed beforehand
    for (const auto& e : reader.events_after(0, 1000)) sample.push_back(publish::compose(reader, e, ps.site));
    std::vector<double> all_off, all_on, all_peer, ratios, peer_ratios;
    double on_s = 0;
    std::int64_t sent = 0;
    bool ran_dry = false;
    const std::atomic<bool> never{false};
    for (int round = 0; !ran_dry; ++round) {
        std::vector<double> off, on, peer;
        const auto alone = [&] { off = commit_times(s, station, lot, never, kPart); };
        const auto publishing = [&] {
            const auto before = reader.publish_cursor("mes").delivered;
            publish::Publisher pub(ps, publish::make_webhook(ws));
            pub.in_run(true);  // the commits beside it are a sweep's: the service tells its publishers so
            const auto t = clk::now();
            pub.start();
            on = commit_times(s, station, lot, never, kPart);
            pub.stop();
            on_s += since_s(t);
            sent += reader.publish_cursor("mes").delivered - before;
            ran_dry = reader.publish_backlog("mes").events == 0;  // this part may have drained without its full load
        };
        // The peer: a bare client at nice +10 POSTing the same messages at the same pace, no database:
        // what the receiver and the loopback cost the commits here (on a line, the MES's share is its own).
        const auto bare = [&] {
            std::atomic<bool> done{false};
            std::thread poster([&] {
                setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), 10);
                httplib::Client c("127.0.0.1", port);
                c.set_keep_alive(true);
                c.set_tcp_nodelay(true);
                auto next = clk::now();
                for (std::size_t i = 0; !done; ++i) {
                    c.Post("/hook", sample[i % sample.size()], "application/json");
                    next += std::chrono::duration_cast<clk::duration>(std::chrono::duration<double>(1.0 / ps.max_events_per_s_in_run));
                    std::this_thread::sleep_until(next);
                }
            });
            peer = commit_times(s, station, lot, never, kPart);
            done = true;
            poster.join();
        };
        const std::function<void()> parts[] = {alone, publishing, bare};
        for (int k = 0; k < 3; ++k) parts[(round + k) % 3]();  // the order turns each round
        if (ran_dry) break;  // its publishing part ended idle: not counted
        all_off.insert(all_off.end(), off.begin(), off.end());
        all_on.insert(all_on.end(), on.begin(), on.end());
        all_peer.insert(all_peer.end(), peer.begin(), peer.end());
        ratios.push_back(quantile(on, 0.5) / quantile(off, 0.5));
        peer_ratios.push_back(quantile(peer, 0.5) / quantile(off, 0.5));
        std::printf("round %2d: point commit median %.3f ms alone, %.3f ms beside the drain (%.3f), %.3f ms beside the bare client (%.3f)\n",
                    round + 1, 1e3 * quantile(off, 0.5), 1e3 * quantile(on, 0.5), ratios.back(), 1e3 * quantile(peer, 0.5),
                    peer_ratios.back());
    }
    const auto drain_rate = static_cast<double>(sent) / on_s;
    std::printf("drain: %lld events in %.2f s of publishing: %.0f events/s (receiver got %ld, the bare client's among them)\n",
                static_cast<long long>(sent), on_s, drain_rate, received.load());
    std::printf("point commit, no publisher:       median %.3f ms, p90 %.3f ms (%zu commits)\n", 1e3 * quantile(all_off, 0.5),
                1e3 * quantile(all_off, 0.9), all_off.size());
    std::printf("point commit, while publishing:   median %.3f ms, p90 %.3f ms (%zu commits)\n", 1e3 * quantile(all_on, 0.5),
                1e3 * quantile(all_on, 0.9), all_on.size());
    std::printf("point commit, beside bare client: median %.3f ms, p90 %.3f ms (%zu commits)\n", 1e3 * quantile(all_peer, 0.5),
                1e3 * quantile(all_peer, 0.9), all_peer.size());
    std::printf("ratio to alone, %zu interleaved rounds (min / median / max): publishing %.3f / %.3f / %.3f (the figure: the median "
                "round, at most 1.10); the bare client at the same pace %.3f / %.3f / %.3f\n",
                ratios.size(), quantile(ratios, 0), quantile(ratios, 0.5), quantile(ratios, 1), quantile(peer_ratios, 0),
                quantile(peer_ratios, 0.5), quantile(peer_ratios, 1));

    // 4. The peer: the same messages, composed beforehand, POSTed in a bare loop.
    std::vector<std::string> bodies;
    for (const auto& e : reader.events_after(0, sent)) bodies.push_back(publish::compose(reader, e, ps.site));
    httplib::Client c("127.0.0.1", port);
    c.set_keep_alive(true);
    c.set_tcp_nodelay(true);  // as the publisher's client
    t0 = clk::now();
    for (const auto& b : bodies) c.Post("/hook", b, "application/json");
    const double peer_s = since_s(t0);
    std::printf("peer, a bare client POSTing %zu of the same messages: %.2f s, %.0f/s; the publisher (paced at %.0f/s) reaches %.2f of it\n",
                bodies.size(), peer_s, static_cast<double>(bodies.size()) / peer_s, ps.max_events_per_s_in_run,
                drain_rate / (static_cast<double>(bodies.size()) / peer_s));
    receiver.stop();
    serving.join();
    return 0;
}
