// GET /metrics: the service in the Prometheus text exposition format
// (version 0.0.4): # HELP and # TYPE before each family, counters ending in
// _total, histograms as cumulative _bucket{le=...}, _sum and _count.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "tiltbench/core/mutex.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/drivers/io.hpp"
#include "tiltbench/publish/publisher.hpp"

namespace tiltbench::daemon {

// The requests answered, by route pattern and status: counted by the
// workers and the event loops, read by GET /metrics. Its lock is its own.
class RequestCounts {
public:
    using Counts = std::map<std::pair<std::string, int>, std::uint64_t>;
    void count(const std::string& route, int status) {
        core::Lock lock(mu_);
        ++counts_[{route, status}];
    }
    Counts snapshot() const {
        core::Lock lock(mu_);
        return counts_;
    }

private:
    mutable core::Mutex mu_;
    Counts counts_ TB_GUARDED_BY(mu_);
};

struct ServiceMetrics {
    std::string version, git_commit, station;
    State state = State::idle;
    EngineMetrics engine;
    std::map<std::pair<std::string, int>, std::uint64_t> http_requests;  // (route pattern, status)
    std::int64_t database_bytes = 0;  // the file and its WAL
    std::size_t event_clients = 0;
    double uptime_s = 0;
    // Each Modbus bus's request latency (a snapshot of the link's histogram), by its address.
    std::map<std::string, drv::LatencyHistogram::Counts> modbus_latency;
    // Replication to the lab database, when configured.
    struct Replication {
        bool connected = false;
        std::int64_t backlog_rows = 0, sent_rows = 0, failures = 0;
        double oldest_age_s = 0;  // 0 when nothing waits
    };
    std::optional<Replication> replication;
    std::vector<publish::PublisherStatus> publishers;  // config "publish"
    // The read routes' answer cache (reads::AnswerCache).
    std::uint64_t answers_found = 0, answers_got = 0, answers_made = 0;
    std::size_t answers_kept = 0, answers_kept_bytes = 0;
};

std::string prometheus_text(const ServiceMetrics& m);

}  // namespace tiltbench::daemon
