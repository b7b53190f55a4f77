// The publisher's thread (publisher.hpp): the station's events, in order, to one receiver.
#include "tiltbench/publish/publisher.hpp"

#include <tiltbench/db/store.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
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
    std::thread thread;
    std::atomic<bool> stop{false};
    mutable std::mutex mu;
    std::condition_variable cv;
    bool woken = false;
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
        std::unique_lock<std::mutex> lock(mu);
        cv.wait_for(lock, std::chrono::duration<double>(seconds), [&] { return woken || stop.load(); });
        woken = false;
        return !stop.load();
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
    Attempt attempt(db::Store& store, const db::EventRow& e) {
        Delivery d;
        d.seq = e.seq;
        d.kind = e.kind;
        d.delivery_id = e.delivery_id;
        d.body = store.event_message(e.seq, [&] { return compose(store, e, settings.site); });
        return transport->send(d);
    }
    bool deliver(db::Store& store, const db::EventRow& e, double& retry_s);
    void retry_dead_letters(db::Store& store);
    void run();
};

// Event `e` until the receiver takes it, it is set aside, or the publisher
// stops (false). Its place moves past it in the database either way.
bool Publisher::State::deliver(db::Store& store, const db::EventRow& e, double& retry_s) {
    int attempts = 0;
    double refused_since = -1;  // since when the receiver has answered and refused it (-1: it has not)
    while (!stop.load()) {
        const Attempt a = attempt(store, e);
        ++attempts;
        if (a.acknowledged) {
            store.set_publish_cursor(settings.name, e.seq, 1);
            succeeded();
            retry_s = settings.retry_min_s;
            return true;
        }
        failed("event " + std::to_string(e.seq) + " (" + db::to_string(e.kind) + ") to " + transport->target() + ": " + a.error);
        if (a.answered) {
            if (refused_since < 0) refused_since = unix_now();
            if (settings.dead_letter_after_s > 0 && unix_now() - refused_since >= settings.dead_letter_after_s) {
                store.park_dead_letter(settings.name, e, attempts, a.error);
                say(4, "event " + std::to_string(e.seq) + " set aside as a dead letter after " + std::to_string(attempts) +
                           " refusals (tiltbench publish retry " + settings.name + " sends it again): " + a.error);
                return true;
            }
        } else {
            refused_since = -1;
        }
        if (!rest(jittered(retry_s))) return false;
        retry_s = std::min(settings.retry_max_s, retry_s * 2);
        note_backlog(store);
    }
    return false;
}

// The dead letters asked for again: one attempt each, in order.
void Publisher::State::retry_dead_letters(db::Store& store) {
    for (const auto& dl : store.dead_letters(settings.name, true)) {
        if (stop.load()) return;
        const Attempt a = attempt(store, dl.event);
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
    std::optional<db::Store> store;
    double retry_s = settings.retry_min_s;
    while (!stop.load()) {
        try {
            if (!store) {
                db::OpenOptions o;
                o.check = false;             // the service checked the file when it opened it
                o.mark_interrupted = false;  // the service's running sweeps are its own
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
            std::int64_t skipped_to = 0;  // events of kinds it does not take: passed over in one write
            for (const auto& e : events) {
                if (!takes(e.kind)) {
                    skipped_to = e.seq;
                    continue;
                }
                if (skipped_to) store->set_publish_cursor(settings.name, std::exchange(skipped_to, 0), 0);
                if (!deliver(*store, e, retry_s)) break;
            }
            if (skipped_to) store->set_publish_cursor(settings.name, skipped_to, 0);
        } catch (const std::exception& e) {  // the station's database (StoreError), or a message it could not compose
            if (stop.load()) break;
            store.reset();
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
    if (s_->thread.joinable()) return;
    s_->stop = false;
    {
        std::lock_guard<std::mutex> lock(s_->mu);
        s_->status.running = true;
    }
    s_->thread = std::thread([this] { s_->run(); });
}

void Publisher::stop() {
    s_->stop = true;
    s_->cv.notify_all();
    s_->transport->stop();
    if (s_->thread.joinable()) s_->thread.join();
}

void Publisher::wake() {
    {
        std::lock_guard<std::mutex> lock(s_->mu);
        s_->woken = true;
    }
    s_->cv.notify_all();
}

PublisherStatus Publisher::status() const {
    std::lock_guard<std::mutex> lock(s_->mu);
    return s_->status;
}

}  // namespace tiltbench::publish
