#include "metrics.hpp"

#include <cstdio>

namespace tiltbench::daemon {

namespace {

// A label value: backslash, double quote and newline escaped.
std::string label(const std::string& v) {
    std::string o;
    for (char c : v) {
        if (c == '\\' || c == '"') o += '\\';
        if (c == '\n') {
            o += "\\n";
            continue;
        }
        o += c;
    }
    return o;
}

void family(std::string& o, const char* name, const char* type, const char* help) {
    o += std::string("# HELP ") + name + " " + help + "\n# TYPE " + name + " " + type + "\n";
}

std::string number(double v) {
    char b[40];
    std::snprintf(b, sizeof b, "%.12g", v);
    return b;
}

}  // namespace

namespace {

// The publishers' families (config "publish"), one series per publisher.
void publisher_families(std::string& o, const std::vector<publish::PublisherStatus>& list) {
    if (list.empty()) return;
    const auto each = [&](const char* name, const char* type, const char* help, const auto& value) {
        family(o, name, type, help);
        for (const auto& p : list) o += std::string(name) + "{publisher=\"" + label(p.name) + "\",kind=\"" + p.kind + "\"} " + value(p) + "\n";
    };
    using S = publish::PublisherStatus;
    each("tiltbench_publish_connected", "gauge", "1 while the publisher's receiver answers (the broker is connected).",
         [](const S& p) { return std::string(p.connected ? "1" : "0"); });
    each("tiltbench_publish_backlog_events", "gauge", "Events committed here and not yet acknowledged by the receiver.",
         [](const S& p) { return std::to_string(p.backlog); });
    each("tiltbench_publish_oldest_age_seconds", "gauge", "Age of the oldest event waiting (0: none waits).",
         [](const S& p) { return number(p.oldest_age_s.value_or(0.0)); });
    each("tiltbench_publish_delivered_events_total", "counter", "Events the receiver acknowledged (kept in the database: all time).",
         [](const S& p) { return std::to_string(p.delivered); });
    each("tiltbench_publish_failures_total", "counter", "Attempts that failed (no answer, refused, cut), since the service started.",
         [](const S& p) { return std::to_string(p.failures); });
    each("tiltbench_publish_dead_letters", "gauge", "Events set aside after the receiver refused them past dead_letter_after_s.",
         [](const S& p) { return std::to_string(p.dead_letters); });
    each("tiltbench_publish_last_success_timestamp_seconds", "gauge", "Unix time of the last acknowledged event (0: none yet).",
         [](const S& p) { return number(p.last_success_unix_s.value_or(0.0)); });
}

}  // namespace

std::string prometheus_text(const ServiceMetrics& m) {
    std::string o;
    o.reserve(4096);
    family(o, "tiltbench_build_info", "gauge", "The running build: version and git commit (always 1).");
    o += "tiltbench_build_info{version=\"" + label(m.version) + "\",commit=\"" + label(m.git_commit) + "\",station=\"" +
         label(m.station) + "\"} 1\n";
    family(o, "tiltbench_uptime_seconds", "gauge", "Seconds since the service started.");
    o += "tiltbench_uptime_seconds " + number(m.uptime_s) + "\n";
    family(o, "tiltbench_engine_state", "gauge", "The sweep engine's state: 1 for the current one, 0 for the others.");
    for (const auto s : kStates)
        o += std::string("tiltbench_engine_state{state=\"") + to_string(s) + "\"} " + (s == m.state ? "1" : "0") + "\n";
    family(o, "tiltbench_runs_ended_total", "counter", "Runs that reached a final state since the service started, by that state.");
    for (const char* s : {"completed", "failed", "aborted", "interrupted"}) {
        const auto it = m.engine.runs_ended.find(s);
        o += std::string("tiltbench_runs_ended_total{state=\"") + s + "\"} " +
             std::to_string(it == m.engine.runs_ended.end() ? 0 : it->second) + "\n";
    }
    family(o, "tiltbench_points_taken_total", "counter", "Points taken since the service started: one per angle, whatever the number of devices.");
    o += "tiltbench_points_taken_total " + std::to_string(m.engine.points_taken) + "\n";
    family(o, "tiltbench_points_retaken_total", "counter",
           "Points taken again before the analysis, by reason (outlier: its studentised residual beyond the threshold; "
           "vibration: its angle readings scattered beyond the profile's vibration_limit_deg while it was sampled).");
    o += "tiltbench_points_retaken_total{reason=\"outlier\"} " + std::to_string(m.engine.points_retaken_outlier) + "\n";
    o += "tiltbench_points_retaken_total{reason=\"vibration\"} " + std::to_string(m.engine.points_retaken_vibration) + "\n";
    family(o, "tiltbench_faults_total", "counter",
           "Failed attempts of a point (each is retried, then the run pauses), by device and kind.");
    for (const auto& [key, n] : m.engine.faults)
        o += "tiltbench_faults_total{device=\"" + label(key.first) + "\",kind=\"" + label(key.second) + "\"} " + std::to_string(n) + "\n";
    family(o, "tiltbench_settle_seconds", "histogram", "Time from in position to settled at each point, on the engine's clock.");
    for (std::size_t b = 0; b < std::size(EngineMetrics::kSettleBucketsS); ++b)
        o += "tiltbench_settle_seconds_bucket{le=\"" + number(EngineMetrics::kSettleBucketsS[b]) + "\"} " +
             std::to_string(m.engine.settle_buckets[b]) + "\n";
    o += "tiltbench_settle_seconds_bucket{le=\"+Inf\"} " + std::to_string(m.engine.settle_count) + "\n";
    o += "tiltbench_settle_seconds_sum " + number(m.engine.settle_sum_s) + "\n";
    o += "tiltbench_settle_seconds_count " + std::to_string(m.engine.settle_count) + "\n";
    family(o, "tiltbench_modbus_request_seconds", "histogram",
           "Time of each Modbus transaction (send to answer or error), by bus, on the drivers' clock.");
    for (const auto& [bus, h] : m.modbus_latency) {
        const std::string l = "bus=\"" + label(bus) + "\"";
        for (std::size_t b = 0; b < drv::LatencyHistogram::kBuckets; ++b)
            o += "tiltbench_modbus_request_seconds_bucket{" + l + ",le=\"" + number(drv::LatencyHistogram::kBucketsS[b]) +
                 "\"} " + std::to_string(h.le[b]) + "\n";
        o += "tiltbench_modbus_request_seconds_bucket{" + l + ",le=\"+Inf\"} " + std::to_string(h.count) + "\n";
        o += "tiltbench_modbus_request_seconds_sum{" + l + "} " + number(h.sum_s) + "\n";
        o += "tiltbench_modbus_request_seconds_count{" + l + "} " + std::to_string(h.count) + "\n";
    }
    family(o, "tiltbench_modbus_request_failures_total", "counter", "Modbus transactions that failed (timeout, exception, link), by bus.");
    for (const auto& [bus, h] : m.modbus_latency)
        o += "tiltbench_modbus_request_failures_total{bus=\"" + label(bus) + "\"} " + std::to_string(h.failed) + "\n";
    family(o, "tiltbench_http_requests_total", "counter", "HTTP requests answered, by route (its pattern) and status.");
    for (const auto& [key, n] : m.http_requests)
        o += "tiltbench_http_requests_total{route=\"" + label(key.first) + "\",status=\"" + std::to_string(key.second) + "\"} " +
             std::to_string(n) + "\n";
    family(o, "tiltbench_event_clients", "gauge", "Clients of /api/v1/events now.");
    o += "tiltbench_event_clients " + std::to_string(m.event_clients) + "\n";
    family(o, "tiltbench_database_bytes", "gauge", "Size of the SQLite database file and its write-ahead log.");
    o += "tiltbench_database_bytes " + std::to_string(m.database_bytes) + "\n";
    family(o, "tiltbench_answer_cache_hits_total", "counter",
           "Read answers given from the answer cache: on the event loop (loop) or by a worker (worker).");
    o += "tiltbench_answer_cache_hits_total{on=\"loop\"} " + std::to_string(m.answers_found) + "\n";
    o += "tiltbench_answer_cache_hits_total{on=\"worker\"} " + std::to_string(m.answers_got) + "\n";
    family(o, "tiltbench_answer_cache_made_total", "counter", "Read answers made from the database for the answer cache.");
    o += "tiltbench_answer_cache_made_total " + std::to_string(m.answers_made) + "\n";
    family(o, "tiltbench_answer_cache_answers", "gauge", "Answers the cache keeps now (until the next commit).");
    o += "tiltbench_answer_cache_answers " + std::to_string(m.answers_kept) + "\n";
    family(o, "tiltbench_answer_cache_bytes", "gauge", "Bytes of the answers the cache keeps now (keys and texts).");
    o += "tiltbench_answer_cache_bytes " + std::to_string(m.answers_kept_bytes) + "\n";
    if (const auto& r = m.replication) {
        family(o, "tiltbench_replication_connected", "gauge", "1 while the replicator has a connection to the lab database.");
        o += "tiltbench_replication_connected " + std::string(r->connected ? "1" : "0") + "\n";
        family(o, "tiltbench_replication_backlog_rows", "gauge", "Outbox entries committed here and not yet in the lab database.");
        o += "tiltbench_replication_backlog_rows " + std::to_string(r->backlog_rows) + "\n";
        family(o, "tiltbench_replication_oldest_age_seconds", "gauge", "Age of the oldest entry not yet sent (0: none waits).");
        o += "tiltbench_replication_oldest_age_seconds " + number(r->oldest_age_s) + "\n";
        family(o, "tiltbench_replication_sent_rows_total", "counter", "Outbox entries (a row committed or changed here) sent to the lab database and committed there.");
        o += "tiltbench_replication_sent_rows_total " + std::to_string(r->sent_rows) + "\n";
        family(o, "tiltbench_replication_failures_total", "counter", "Batches that failed (lab database down, network, refused).");
        o += "tiltbench_replication_failures_total " + std::to_string(r->failures) + "\n";
    }
    publisher_families(o, m.publishers);
    return o;
}

}  // namespace tiltbench::daemon
