// The publisher's thread (publisher.hpp): the station's events, in order, to one receiver.
#include "tiltbench/publish/publisher.hpp"

#include <tiltbench/core/worker.hpp>
#include <tiltbench/db/store.hpp>

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <ctime>
#include <mutex>
#include <random>
#include <thread>
#include <utility>

namespace tiltbench::publish {

namespace {

double unix_now() { return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count(); }

}  // namespace

struct Publisher::State {
    PublisherSettings settings;
    std::unique_ptr<Transport> transport;
    core::Worker worker;
    mutable std::mutex mu;  // guards status
    PublisherStatus status;
    std::mt19937_64 rng;
    std::string said;  // the last failure logged: a retry loop logs it once

    void say(int level, const std::string& m) const {
        if (settings.log) settings.log(level, "publish " + settings.name + ": " + m);
    }
    bool takes(db::EventKind k) const {
        return settings.events.empty() || std::find(settings.events.begin(), settings.events.end(), k) != settings.events.end();
    }
    // Waits up to `seconds` or until woken or stopped; false when stopped.
    bool rest(double seconds) {
        worker.rest(seconds);
        return !worker.stopping();
    }
    // The wait before the next attempt: uniform in the upper half of `retry_s`.
    double jittered(double retry_s) { return std::uniform_real_distribution<double>(retry_s / 2, retry_s)(rng); }
    void note_backlog(db::Store& store) {
        const auto b = store.publish_backlog(settings.name);
        const auto cursor = store.publish_cursor(settings.name);
        const auto dead = store.dead_letter_count(settings.name);
        const auto oldest = b.oldest_utc ? db::unix_of(*b.oldest_utc) : std::nullopt;
        std::lock_guard<std::mutex> lock(mu);
        status.backlog = b.events;
        status.oldest_age_s = oldest ? std::optional<double>(std::max(0.0, unix_now() - *oldest)) : std::nullopt;
        status.delivered = cursor.delivered;
        status.dead_letters = dead;
        status.connected = transport->connected();
    }
    void failed(const std::string& why) {
        {
            std::lock_guard<std::mutex> lock(mu);
            ++status.failures;
            status.last_error = why;
            status.last_error_unix_s = unix_now();
            status.connected = transport->connected();
        }
        if (why != said) say(3, why + " (trying again; the events wait on the station)");
        said = why;
    }
    void succeeded() {
        {
            std::lock_guard<std::mutex> lock(mu);
            status.last_error.clear();
            status.last_success_unix_s = unix_now();
            status.connected = transport->connected();
        }
        if (!said.empty()) say(6, "delivering again to " + transport->target());
        said.clear();
    }
    std::vector<std::string> messages(db::Store& store, const std::vector<db::EventRow>& events) {
        std::vector<std::string> out;
        store.snapshot("compose the messages of " + std::to_string(events.size()) + " event(s)", [&] {
            for (const auto& e : events) out.push_back(compose(store, e, settings.site));
        });
        return out;
    }
    double next_send_s = 0;  // the pace (max_events_per_s, or _in_run while a run sweeps): not before this
    std::atomic<bool> sweeping{false};
    Attempt attempt(const db::EventRow& e, const std::string& body) {
        const double pace = sweeping.load() ? settings.max_events_per_s_in_run : settings.max_events_per_s;
        if (pace > 0) {
            const double now = unix_now();
            if (next_send_s > now) rest(next_send_s - now);
            next_send_s = std::max(now, next_send_s) + 1.0 / pace;
        }
        Delivery d;
        d.seq = e.seq;
        d.kind = e.kind;
        d.delivery_id = e.delivery_id;
        d.body = body;
        return transport->send(d);
    }
    // The place acknowledged and not yet written: written at most every
    // place_every_s while a backlog drains (a commit per event would hold a
    // sweep's point commits up), and always before a wait, a dead letter, the
    // next batch and a stop. A station killed in between sends those again.
    std::int64_t place_seq = 0, place_delivered = 0;
    double place_written_s = 0;
    void advance(db::Store& store, std::int64_t seq, std::int64_t delivered, bool now) {
        place_seq = std::max(place_seq, seq);
        place_delivered += delivered;
        if (!place_seq || (!now && unix_now() - place_written_s < settings.place_every_s)) return;
        store.set_publish_cursor(settings.name, place_seq, place_delivered);
        place_seq = place_delivered = 0;
        place_written_s = unix_now();
    }
    bool deliver(db::Store& store, const db::EventRow& e, const std::string& body, double& retry_s);
    void retry_dead_letters(db::Store& store);
    void run();
};

// Event `e` until the receiver takes it, it is set aside, or the publisher
// stops (false). Its place moves past it in the database either way.
bool Publisher::State::deliver(db::Store& store, const db::EventRow& e, const std::string& body, double& retry_s) {
    int attempts = 0;
    double refused_since = -1;  // since when the receiver has answered and refused it (-1: it has not)
    while (!worker.stopping()) {
        const Attempt a = attempt(e, body);
        ++attempts;
        if (a.acknowledged) {
            advance(store, e.seq, 1, false);
            succeeded();
            retry_s = settings.retry_min_s;
            return true;
        }
        failed("event " + std::to_string(e.seq) + " (" + db::to_string(e.kind) + ") to " + transport->target() + ": " + a.error);
        if (a.answered) {
            if (refused_since < 0) refused_since = unix_now();
            if (settings.dead_letter_after_s > 0 && unix_now() - refused_since >= settings.dead_letter_after_s) {
                advance(store, 0, 0, true);
                store.park_dead_letter(settings.name, e, attempts, a.error);
                say(4, "event " + std::to_string(e.seq) + " set aside as a dead letter after " + std::to_string(attempts) +
                           " refusals (tiltbench publish retry " + settings.name + " sends it again): " + a.error);
                return true;
            }
        } else {
            refused_since = -1;
        }
        advance(store, 0, 0, true);
        if (!rest(jittered(retry_s))) return false;
        retry_s = std::min(settings.retry_max_s, retry_s * 2);
        note_backlog(store);
    }
    return false;
}

// The dead letters asked for again: one attempt each, in order.
void Publisher::State::retry_dead_letters(db::Store& store) {
    const auto dead = store.dead_letters(settings.name, true);
    std::vector<db::EventRow> events;
    for (const auto& dl : dead) events.push_back(dl.event);
    const auto bodies = messages(store, events);
    for (std::size_t i = 0; i < dead.size(); ++i) {
        const auto& dl = dead[i];
        if (worker.stopping()) return;
        const Attempt a = attempt(dl.event, bodies[i]);
        if (a.acknowledged) {
            store.dead_letter_delivered(settings.name, dl.event.seq);
            succeeded();
            say(6, "dead letter " + std::to_string(dl.event.seq) + " delivered");
        } else {
            store.dead_letter_failed(settings.name, dl.event.seq, 1, a.error);
            failed("dead letter " + std::to_string(dl.event.seq) + " to " + transport->target() + ": " + a.error);
        }
    }
}

void Publisher::State::run() {
    // Below the sweep in the scheduler's eyes: a backlog drains with the CPU a sweep leaves (nice +10, this thread only).
    setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), 10);
    std::optional<db::Store> store;
    double retry_s = settings.retry_min_s;
    while (!worker.stopping()) {
        try {
            if (!store) {
                db::OpenOptions o;
                o.check = false;             // the service checked the file when it opened it
                o.mark_interrupted = false;  // the service's running sweeps are its own
                o.fsync_each_commit = false;  // its place and kept messages: a loss only sends events again
                store.emplace(db::Store::open(settings.database_path, o));
            }
            note_backlog(*store);
            retry_dead_letters(*store);
            const auto cursor = store->publish_cursor(settings.name).delivered_seq;
            const auto events = store->events_after(cursor, 200);
            if (events.empty()) {
                rest(settings.idle_s);
                continue;
            }
            std::vector<db::EventRow> taken;
            for (const auto& e : events)
                if (takes(e.kind)) taken.push_back(e);
            const auto bodies = messages(*store, taken);
            std::int64_t skipped_to = 0;  // events of kinds it does not take: passed over in one write
            std::size_t next = 0;
            for (const auto& e : events) {
                if (!takes(e.kind)) {
                    skipped_to = e.seq;
                    continue;
                }
                if (skipped_to) advance(*store, std::exchange(skipped_to, 0), 0, false);
                if (!deliver(*store, e, bodies[next++], retry_s)) break;
            }
            advance(*store, skipped_to, 0, true);
        } catch (const std::exception& e) {  // the station's database (StoreError), or a message it could not compose
            if (worker.stopping()) break;
            store.reset();
            place_seq = place_delivered = 0;  // not written: those events go again
            failed(std::string("the station's database: ") + e.what());
            rest(jittered(retry_s));
            retry_s = std::min(settings.retry_max_s, retry_s * 2);
        }
    }
    std::lock_guard<std::mutex> lock(mu);
    status.running = false;
}

Publisher::Publisher(PublisherSettings settings, std::unique_ptr<Transport> transport) : s_(std::make_unique<State>()) {
    s_->settings = std::move(settings);
    s_->transport = std::move(transport);
    s_->rng.seed(s_->settings.jitter_seed ? s_->settings.jitter_seed
                                          : static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count()));
    s_->status.name = s_->settings.name;
    s_->status.kind = s_->transport->kind();
    s_->status.target = s_->transport->target();
}

Publisher::~Publisher() { stop(); }

const std::string& Publisher::name() const { return s_->settings.name; }

void Publisher::start() {
    {
        std::lock_guard<std::mutex> lock(s_->mu);
        s_->status.running = true;
    }
    s_->worker.start([this] { s_->run(); });
}

void Publisher::stop() {
    s_->worker.ask_stop();
    s_->transport->stop();  // a send under way is cut off
    s_->worker.join();
}

void Publisher::wake() { s_->worker.wake(); }

void Publisher::in_run(bool sweeping) { s_->sweeping = sweeping; }

PublisherStatus Publisher::status() const {
    std::lock_guard<std::mutex> lock(s_->mu);
    return s_->status;
}

}  // namespace tiltbench::publish
