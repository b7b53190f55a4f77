// Publishing at station scale, on this machine:
//
//  1. A station's SQLite with a backlog of 5,000 determinations (625 runs of
//     eight devices) made while its MES was unreachable: 5,000 events.
//  2. A sweep's point commit (eight devices' points in one transaction,
//     synchronous=FULL as the service commits, one every 20 ms), timed with
//     the backlog waiting and no publisher: the baseline.
//  3. A webhook publisher drains the backlog to a receiver on loopback
//     (cpp-httplib, checks nothing, answers 200; its threads at nice +10,
//     as the publisher's: the MES is another machine and takes none of the
//     station's CPU) while the same commits go on: the drain rate
//     (events/s) and the commit times beside it (the figure: median no more
//     than 10 % above the baseline).
//  4. The peer: the same 5,000 messages POSTed by a bare cpp-httplib client
//     in a loop, no database: the ceiling of the receiver on this machine.
//
//   build/bench/bench_publish [determinations=5000]
#include <httplib.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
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
    const int determinations = argc > 1 ? std::stoi(argv[1]) : 5000;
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

    // 2. Baseline commits.
    std::atomic<bool> never{false};
    const auto base = commit_times(s, station, lot, never, 500);
    std::printf("point commit, no publisher:    median %.3f ms, p90 %.3f ms (%zu commits)\n", 1e3 * quantile(base, 0.5),
                1e3 * quantile(base, 0.9), base.size());

    // 3. The drain beside the same commits.
    publish::PublisherSettings ps;
    ps.name = "mes";
    ps.database_path = path;
    ps.site = {"bench-a", "http://bench-a:8470"};
    ps.idle_s = 0.05;
    publish::WebhookSettings ws;
    ws.url = "http://127.0.0.1:" + std::to_string(port) + "/hook";
    ws.secret_file = (dir / "secret").string();
    publish::Publisher pub(ps, publish::make_webhook(ws));
    std::atomic<bool> drained{false};
    std::vector<double> during;
    const auto backlog_now = s.publish_backlog("mes").events;  // the baseline's runs made none
    std::thread committer([&] { during = commit_times(s, station, lot, drained, std::size_t(1) << 30); });
    t0 = clk::now();
    pub.start();
    db::Store reader = db::Store::open(path);
    while (reader.publish_cursor("mes").delivered < backlog_now) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    const double drain_s = since_s(t0);
    drained = true;
    committer.join();
    pub.stop();
    std::printf("drain: %lld events in %.2f s: %.0f events/s (receiver got %ld)\n", static_cast<long long>(backlog_now), drain_s,
                static_cast<double>(backlog_now) / drain_s, received.load());
    // The baseline again, the publisher stopped: how far the commit time drifts by itself (a bigger file, its WAL).
    const auto after = commit_times(s, station, lot, never, 300);
    const double base_median = quantile(base, 0.5) > 0 && quantile(after, 0.5) > 0 ? std::max(quantile(base, 0.5), quantile(after, 0.5)) : 0;
    std::printf("point commit, publisher stopped: median %.3f ms, p90 %.3f ms (%zu commits)\n", 1e3 * quantile(after, 0.5),
                1e3 * quantile(after, 0.9), after.size());
    std::printf("point commit, while publishing: median %.3f ms, p90 %.3f ms (%zu commits); median ratio %.3f to the baseline "
                "before, %.3f to the one after (the figure: the larger baseline's ratio, %.3f)\n",
                1e3 * quantile(during, 0.5), 1e3 * quantile(during, 0.9), during.size(), quantile(during, 0.5) / quantile(base, 0.5),
                quantile(during, 0.5) / quantile(after, 0.5), quantile(during, 0.5) / base_median);

    // 4. The peer: the same messages, composed beforehand, POSTed in a bare loop.
    std::vector<std::string> bodies;
    for (const auto& e : reader.events_after(0, backlog_now)) bodies.push_back(publish::compose(reader, e, ps.site));
    httplib::Client c("127.0.0.1", port);
    c.set_keep_alive(true);
    c.set_tcp_nodelay(true);  // as the publisher's client
    t0 = clk::now();
    for (const auto& b : bodies) c.Post("/hook", b, "application/json");
    const double peer_s = since_s(t0);
    std::printf("peer, a bare client POSTing the same %zu messages: %.2f s, %.0f/s; the publisher reaches %.2f of it\n", bodies.size(),
                peer_s, static_cast<double>(bodies.size()) / peer_s, peer_s / drain_s);
    receiver.stop();
    serving.join();
    return 0;
}
