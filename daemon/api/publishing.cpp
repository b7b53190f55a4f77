// The station's publishers as the service runs them (publishing.hpp).
#include "tiltbench/daemon/publishing.hpp"

#include <tiltbench/publish/mqtt.hpp>
#include <tiltbench/publish/webhook.hpp>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <deque>

#include <nlohmann/json.hpp>

#include "tiltbench/core/mutex.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon {

bool is_fault(const Progress& p) {
    return p.state == State::failed || (p.state == State::paused && p.reason != kPausedByOperator);
}

const char* station_state_word(const Progress& p) {
    if (is_fault(p)) return "fault";
    switch (p.state) {
        case State::paused: return "paused";
        case State::preflight:
        case State::moving:
        case State::settling:
        case State::sampling:
        case State::analysing:
        case State::aborting: return "running";
        default: return "idle";
    }
}

// The fault events: written on a connection of their own when a fault
// begins (a run failed, or paused by a fault, or its reason changed), from
// the engine's thread. The status reads (backlogs, dead letters, retry) have
// another, so the engine never waits on a request's read.
// A fault event the database refuses (a full disk: the fault may be the
// full disk) is kept in memory and written, with the time it happened, by
// the next progress or the service's tick once the database takes it.
struct Publishing::Faults {
    struct Kept {
        std::int64_t run_id;
        std::string detail_json, occurred_utc;
    };
    static constexpr std::size_t kMaxKept = 1000;
    core::Mutex mu;
    db::Store store TB_GUARDED_BY(mu);
    std::string said TB_GUARDED_BY(mu);  // run and reason of the fault last seen ("" : none now)
    std::deque<Kept> kept TB_GUARDED_BY(mu);  // in order; the first refused holds the rest
    bool refusing TB_GUARDED_BY(mu) = false;
    core::Mutex reads_mu;
    db::Store reads TB_GUARDED_BY(reads_mu);
    std::function<void(int, const std::string&)> log;
    Faults(db::Store s, db::Store r) : store(std::move(s)), reads(std::move(r)) {}
    std::size_t write_kept() TB_REQUIRES(mu);  // how many were written
};

namespace {

std::vector<db::EventKind> kinds(const std::vector<std::string>& words) {
    std::vector<db::EventKind> out;
    for (const auto& w : words)
        if (const auto k = db::event_kind(w)) out.push_back(*k);
    return out;
}

std::string default_base_url(int port) {
    char host[256] = {};
    if (gethostname(host, sizeof host - 1) != 0 || !host[0]) std::snprintf(host, sizeof host, "localhost");
    return "http://" + std::string(host) + ":" + std::to_string(port);
}

}  // namespace

std::unique_ptr<Publishing> Publishing::start(const config::Station& station, int api_port,
                                              std::function<void(int, const std::string&)> log) {
    const auto& cfg = station.publish;
    if (cfg.webhooks.empty() && !cfg.mqtt) return nullptr;
    std::unique_ptr<Publishing> p(new Publishing());
    p->database_path_ = station.database_path;
    db::OpenOptions o;
    o.check = false;
    o.mark_interrupted = false;
    p->faults_ = std::make_unique<Faults>(db::Store::open(station.database_path, o), db::Store::open(station.database_path, o));
    p->faults_->log = log;
    const auto settings = [&](const std::string& name, const std::vector<std::string>& events) {
        publish::PublisherSettings s;
        s.name = name;
        s.database_path = station.database_path;
        s.site = {station.name, cfg.base_url.empty() ? default_base_url(api_port) : cfg.base_url};
        s.events = kinds(events);
        s.retry_min_s = cfg.retry_min_s;
        s.retry_max_s = cfg.retry_max_s;
        s.dead_letter_after_s = cfg.dead_letter_after_s;
        s.log = log;
        return s;
    };
    for (const auto& w : cfg.webhooks) {
        publish::WebhookSettings ws{w.url, w.secret_file, w.ca_file, w.timeout_s, "tiltbench"};
        p->publishers_.push_back(std::make_unique<publish::Publisher>(settings(w.name, w.events), publish::make_webhook(ws)));
    }
    if (const auto& m = cfg.mqtt) {
        publish::MqttSettings ms;
        ms.host = m->host;
        ms.port = m->port;
        ms.topic_prefix = m->topic_prefix;
        ms.station = station.name;
        ms.client_id = m->client_id;
        ms.username = m->username;
        ms.password_file = m->password_file;
        ms.tls = m->tls.enabled;
        ms.ca_file = m->tls.ca_file;
        ms.cert_file = m->tls.cert_file;
        ms.key_file = m->tls.key_file;
        ms.timeout_s = m->timeout_s;
        ms.keepalive_s = m->keepalive_s;
        auto t = publish::make_mqtt(ms);
        p->mqtt_ = t.get();
        p->mqtt_->station_state("idle");
        p->publishers_.push_back(std::make_unique<publish::Publisher>(settings(m->name, m->events), std::move(t)));
    }
    for (auto& pub : p->publishers_) pub->start();
    return p;
}

Publishing::~Publishing() {
    for (auto& p : publishers_) p->stop();
    if (const auto left = write_kept(); left && faults_->log)
        faults_->log(3, "publish: the database never took " + std::to_string(left) + " fault event(s) (see above): they are lost with this stop");
}

void Publishing::progress(const Progress& p) {
    const std::string word = station_state_word(p);
    if (mqtt_) mqtt_->station_state(word);
    for (auto& pub : publishers_) pub->in_run(word == "running");
    std::size_t wrote = 0;
    {
        core::Lock lock(faults_->mu);
        const std::string key = is_fault(p) ? std::to_string(p.run_id) + " " + p.reason : "";
        if (key != faults_->said) {
            faults_->said = key;
            if (!key.empty()) {
                if (faults_->kept.size() < Faults::kMaxKept)
                    faults_->kept.push_back({p.run_id, nlohmann::json{{"state", to_string(p.state)}, {"reason", p.reason}}.dump(), db::utc_now()});
                else if (faults_->log)
                    faults_->log(3, "publish: " + std::to_string(Faults::kMaxKept) + " fault events wait for the database: the fault of run " +
                                        std::to_string(p.run_id) + " (" + p.reason + ") is not recorded");
            }
        }
        wrote = faults_->write_kept();
    }
    if (wrote || ended(p.state)) wake();
}

std::size_t Publishing::write_kept() {
    std::size_t wrote = 0, left = 0;
    {
        core::Lock lock(faults_->mu);
        wrote = faults_->write_kept();
        left = faults_->kept.size();
    }
    if (wrote) wake();
    return left;
}

// In order, each with the time it happened; the first refused holds the rest.
// One the store refuses as data (no storage fault) is logged and dropped: it
// would be refused forever.
std::size_t Publishing::Faults::write_kept() {
    std::size_t wrote = 0;
    while (!kept.empty()) {
        const auto& k = kept.front();
        const std::string what = "publish: the fault event of run " + std::to_string(k.run_id);
        try {
            store.add_fault_event(k.run_id, k.detail_json, k.occurred_utc);
            ++wrote;
            if (refusing && log) log(6, what + " (" + k.occurred_utc + ") is written now");
        } catch (const db::StoreError& e) {
            if (e.is_storage_fault()) {
                if (!refusing && log) log(3, what + " cannot be written yet (" + e.what() + "): kept, written once the database takes it");
                refusing = true;
                return wrote;
            }
            if (log) log(3, what + " is refused: " + e.what());
        }
        kept.pop_front();
    }
    refusing = false;
    return wrote;
}

void Publishing::wake() {
    for (auto& p : publishers_) p->wake();
}

std::vector<publish::PublisherStatus> Publishing::statuses() const {
    std::vector<publish::PublisherStatus> out;
    for (const auto& p : publishers_) out.push_back(p->status());
    // The backlog as of now, not of the publisher's last look (it may be waiting on a receiver that does not answer).
    core::Lock lock(faults_->reads_mu);
    const double now = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    for (auto& s : out) {
        try {
            const auto b = faults_->reads.publish_backlog(s.name);
            s.backlog = b.events;
            s.oldest_age_s = b.oldest_utc ? db::unix_of(*b.oldest_utc) : std::nullopt;
            if (s.oldest_age_s) s.oldest_age_s = std::max(0.0, now - *s.oldest_age_s);
            s.delivered = faults_->reads.publish_cursor(s.name).delivered;
            s.dead_letters = faults_->reads.dead_letter_count(s.name);
        } catch (const db::StoreError&) {  // the publisher's own look stands
        }
    }
    return out;
}

bool Publishing::has(const std::string& name) const {
    for (const auto& p : publishers_)
        if (p->name() == name) return true;
    return false;
}

namespace {

nlohmann::json utc_or_null(const std::optional<double>& unix_s) {
    return unix_s ? nlohmann::json(db::utc_at(*unix_s)) : nlohmann::json(nullptr);
}

}  // namespace

nlohmann::json Publishing::status_json() const {
    auto list = nlohmann::json::array();
    for (const auto& s : statuses())
        list.push_back({{"name", s.name},
                        {"kind", s.kind},
                        {"target", s.target},
                        {"running", s.running},
                        {"connected", s.connected},
                        {"backlog", s.backlog},
                        {"oldest_age_s", s.oldest_age_s ? nlohmann::json(*s.oldest_age_s) : nlohmann::json(nullptr)},
                        {"delivered", s.delivered},
                        {"failures", s.failures},
                        {"dead_letters", s.dead_letters},
                        {"last_error", s.last_error},
                        {"last_error_utc", utc_or_null(s.last_error_unix_s)},
                        {"last_success_utc", utc_or_null(s.last_success_unix_s)}});
    return list;
}

nlohmann::json Publishing::dead_letters_json(const std::string& name) {
    if (!has(name)) throw db::NotFound("no publisher is named " + name + " (config \"publish\")");
    auto list = nlohmann::json::array();
    core::Lock lock(faults_->reads_mu);
    for (const auto& d : faults_->reads.dead_letters(name))
        list.push_back({{"seq", d.event.seq},
                        {"delivery_id", d.event.delivery_id},
                        {"event", db::to_string(d.event.kind)},
                        {"subject_id", d.event.subject_id},
                        {"occurred_utc", d.event.occurred_utc},
                        {"attempts", d.attempts},
                        {"last_error", d.last_error},
                        {"parked_utc", d.parked_utc},
                        {"retry", d.retry}});
    return list;
}

std::int64_t Publishing::retry(const std::string& name) {
    if (!has(name)) throw db::NotFound("no publisher is named " + name + " (config \"publish\")");
    std::int64_t n = 0;
    {
        core::Lock lock(faults_->reads_mu);
        n = faults_->reads.retry_dead_letters(name);
    }
    for (auto& p : publishers_)
        if (p->name() == name) p->wake();
    return n;
}

}  // namespace tiltbench::daemon
