// A publisher: a thread that hands the station's events (db/events.hpp) to
// one receiver (a webhook, the MQTT broker), in order, and moves its place
// (db::Store::set_publish_cursor) past an event only once the receiver
// acknowledged it: a 2xx, a PUBACK. Nothing is lost through an outage, a cut
// or a restart (the place is in the station's database; an event sent but
// not acknowledged when the station died is sent again, under its delivery
// id, for the receiver to know it); nothing is sent under two ids.
//
// A failure waits, from retry_min_s doubling up to retry_max_s, each wait
// drawn uniformly from its upper half (jitter: stations that lost one
// receiver together do not come back in step). An event the receiver
// answers and refuses for longer than dead_letter_after_s is set aside as a
// dead letter, so the ones after it go; a receiver that does not answer at
// all holds them back, in order, however long. `tiltbench publish retry
// NAME` sends the dead letters again (retry_dead_letters, then wake()).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "tiltbench/db/events.hpp"
#include "tiltbench/publish/message.hpp"

namespace tiltbench::publish {

// One message to send.
struct Delivery {
    std::int64_t seq = 0;
    db::EventKind kind = db::EventKind::determination;
    std::string delivery_id, body;
};

// What one attempt came to.
struct Attempt {
    bool acknowledged = false;  // the receiver took it
    bool answered = false;      // the receiver answered (and refused, unless acknowledged)
    std::string error;          // why not: "HTTP 500 Internal Server Error", "connection refused", ...
};

// The receiver's side: a webhook, the broker (webhook.hpp, mqtt.hpp).
class Transport {
public:
    virtual ~Transport() = default;
    virtual const char* kind() const = 0;      // "webhook", "mqtt"
    virtual std::string target() const = 0;    // where it sends ("https://mes.example/hook", "mqtt://broker:1883")
    virtual Attempt send(const Delivery& d) = 0;  // within the transport's own timeout
    virtual bool connected() const { return true; }
    virtual void stop() {}  // cut off a send under way (stop())
};

struct PublisherSettings {
    std::string name;           // the config's, unique on the station: its place's key
    std::string database_path;  // the station's SQLite file (its own connection)
    Site site;
    std::vector<db::EventKind> events;  // the kinds it takes; empty: every kind
    double idle_s = 0.25;               // how soon it looks for new events (wake() sooner)
    double retry_min_s = 1, retry_max_s = 300;
    double dead_letter_after_s = 86400;  // <= 0: never set aside
    // Its place written at most this often while it drains a backlog (each
    // write rides on the next sweep commit's fsync; bench_publish: at 0.05 s
    // the commits beside a drain at 100/s cost 5 %, at 1 s as much as the
    // bare traffic). A station killed in between sends those events again.
    double place_every_s = 1.0;
    // A backlog drains at most this fast (0: as fast as the receiver takes
    // it) while the station is idle, and at most max_events_per_s_in_run
    // while a run sweeps (in_run(true)): each send's traffic costs a sweep's
    // point commits beside it in proportion to the pace (bench_publish: a
    // bare client at 500/s on this machine costs them as much as the
    // publisher does), and a sweep's events are a few a minute.
    double max_events_per_s = 500;
    double max_events_per_s_in_run = 100;
    std::uint64_t jitter_seed = 0;       // 0: from the clock
    // Where it says what happened (a failure once, not every retry). level: 3 error, 4 warning, 6 info.
    std::function<void(int level, const std::string& message)> log;
};

struct PublisherStatus {
    std::string name, kind, target;
    bool running = false, connected = false;
    std::int64_t backlog = 0;             // events after its place, as of its last look
    std::optional<double> oldest_age_s;   // the oldest of them
    std::int64_t delivered = 0;           // acknowledged, all time (the database's count)
    std::int64_t failures = 0;            // failed attempts since the service started
    std::int64_t dead_letters = 0;
    std::string last_error;               // the latest failure ("" once one goes again)
    std::optional<double> last_error_unix_s, last_success_unix_s;
};

class Publisher {
public:
    Publisher(PublisherSettings settings, std::unique_ptr<Transport> transport);
    ~Publisher();  // stops
    Publisher(const Publisher&) = delete;
    Publisher& operator=(const Publisher&) = delete;

    const std::string& name() const;
    void start();
    void stop();  // within about a transport timeout at most; a send under way is cut off
    void wake();  // events were committed, or dead letters asked for again: look now (a wait to retry ends)
    void in_run(bool sweeping);  // a run sweeps now (its pace: max_events_per_s_in_run), or none does
    PublisherStatus status() const;

private:
    struct State;
    std::unique_ptr<State> s_;
};

}  // namespace tiltbench::publish
