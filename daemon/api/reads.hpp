// The read routes, once for both services: each handler answers from
// db::Records (the station's store or the lab database) and asks the
// service (reads::Service) only what is the service's own: its engine's
// word on a live run, its parts' limits, who issues its certificates.
// routes.cpp pairs them with their paths.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "http.hpp"
#include "tiltbench/db/records.hpp"
#include "tiltbench/db/run_state.hpp"

namespace tiltbench::db {
class Store;
}

namespace tiltbench::daemon::reads {

// The run a station's engine holds, as the engine says it now.
struct LiveRun {
    std::int64_t run_id = 0;
    std::string state;        // the engine's word: moving, paused, aborting, completed, ...
    nlohmann::json progress;  // mappers::progress
};

// What a service adds to the records it answers from.
class Service {
public:
    virtual ~Service() = default;
    virtual const std::string& version() const = 0;
    virtual std::string issued_by() const = 0;  // who issues its certificates
    // The run its engine holds now (the lab: none).
    virtual std::optional<LiveRun> live_run() const { return std::nullopt; }
    // A stored state's word when no engine holds the run (a station: a
    // 'running' run it is not running is interrupted).
    virtual std::string stored_state_word(db::RunState s) const { return db::to_string(s); }
    // A part's spec limit. The lab: the one its lots' verdicts used, as
    // `trend` has it (each station's config is its own).
    virtual std::optional<double> part_limit(const std::string& part, const std::vector<db::LotTrend>& trend) const;
    // Whether a part's certificates wait for an approved signature ("approval": "required"; the lab: not its to say).
    virtual bool approval_required(const std::string& /*part*/) const { return false; }
    // Issues the determination's certificate now, for `user` asking by `rq`: a station numbers and
    // stores it (and audits its issue); the lab issues none (a station's reaches it by replication).
    virtual std::optional<db::CertificateRow> issue_certificate(std::int64_t /*determination_id*/, const http::Request& /*rq*/,
                                                                const std::string& /*user*/) const {
        return std::nullopt;
    }

protected:
    Service() = default;
    Service(const Service&) = default;
    Service& operator=(const Service&) = default;
};

// A run's state as both services show it, the one rule: the engine's word
// while it holds the run, else its stored state (db::run_state_of) as the
// service words it.
std::string shown_state(const Service& service, std::int64_t run_id, db::RunState stored,
                        const std::optional<LiveRun>& live);

// The answers a station's read routes wrote (text, by key), one cache for
// every reader and the event loops, kept until anything is committed to the
// file: PRAGMA data_version on its own connection (`probe`, used only under
// its lock) moves on every commit of another connection. An answer is kept
// only when no commit came between the version read before it was made and
// the one after, so a kept answer is always the one a query would give now.
// Within its byte budget (keys and texts), the least recently used answer
// goes first; one larger than the whole budget is not kept. `find` is what
// an event loop asks before it hands a request to a worker.
class AnswerCache {
public:
    static constexpr std::size_t kMaxBytes = std::size_t{64} << 20;
    explicit AnswerCache(db::Store& probe, std::size_t max_bytes = kMaxBytes) : probe_(&probe), max_bytes_(max_bytes) {}
    AnswerCache(const AnswerCache&) = delete;
    AnswerCache& operator=(const AnswerCache&) = delete;
    // The kept answer, or none (none either when the version cannot be read).
    std::shared_ptr<const std::string> find(const std::string& key);
    // The kept answer, else make()'s, kept.
    std::shared_ptr<const std::string> get(const std::string& key, const std::function<std::string()>& make);
    std::size_t bytes() const;
    std::size_t answers() const;
    // Since it was made: answers given from it by find (an event loop) and
    // by get (a worker), and answers get made.
    struct Counts {
        std::uint64_t found = 0, got = 0, made = 0;
        std::size_t answers = 0, bytes = 0;
    };
    Counts counts() const;

private:
    struct Answer {
        std::string key;
        std::shared_ptr<const std::string> text;
    };
    // Under mu_: the version now, everything forgotten when it moved; -1 when it cannot be read.
    std::int64_t version_now();
    void keep(const std::string& key, std::shared_ptr<const std::string> text);
    void forget_oldest();
    mutable std::mutex mu_;
    db::Store* probe_;
    std::size_t max_bytes_;
    std::int64_t version_ = -1;
    std::list<Answer> recent_;  // the most recently used first
    std::unordered_map<std::string, std::list<Answer>::iterator> index_;
    std::size_t bytes_ = 0;
    Counts counts_;
};

// One request's reading.
struct Reads {
    db::Records& records;
    const Service& service;
    AnswerCache* cache = nullptr;  // the station's one; the lab's service keeps none
    std::string user{};            // who asks (a user's name, "token-file", '' none): who issues a certificate
    std::shared_ptr<const std::string> cached(const std::string& key, const std::function<std::string()>& make) const {
        return cache ? cache->get(key, make) : std::make_shared<const std::string>(make());
    }
};

using Handler = http::Response (*)(Reads&, const http::Request&);
// The key a request's answer is kept under, known from the request alone
// (none: it keeps none, or the request is bad and its handler says why), so
// the connection's event loop gives a kept answer itself (AnswerCache::find, kept_reply)
// without handing the request to a worker.
using Key = std::optional<std::string> (*)(const http::Request&);
std::optional<std::string> device_history_key(const http::Request&);
// A kept answer as its route's handler replies with it.
http::Response kept_reply(std::shared_ptr<const std::string> text);

http::Response runs(Reads&, const http::Request&);
http::Response run(Reads&, const http::Request&);
http::Response run_config(Reads&, const http::Request&);
http::Response points_csv(Reads&, const http::Request&);
http::Response sweep_fit(Reads&, const http::Request&);
http::Response points_csv_metadata(Reads&, const http::Request&);
http::Response sweep_plot(Reads&, const http::Request&);
http::Response certificate(Reads&, const http::Request&);
http::Response certificate_record(Reads&, const http::Request&);
http::Response certificate_document(Reads&, const http::Request&);
http::Response devices(Reads&, const http::Request&);
http::Response device_history(Reads&, const http::Request&);
http::Response device_history_csv(Reads&, const http::Request&);
http::Response device_history_csv_metadata(Reads&, const http::Request&);
http::Response device_history_plot(Reads&, const http::Request&);
http::Response device_determinations(Reads&, const http::Request&);
http::Response determinations(Reads&, const http::Request&);
http::Response determination(Reads&, const http::Request&);
http::Response device_vector(Reads&, const http::Request&);
http::Response lots(Reads&, const http::Request&);
http::Response lot(Reads&, const http::Request&);
http::Response lot_devices_csv(Reads&, const http::Request&);
http::Response lot_devices_csv_metadata(Reads&, const http::Request&);
http::Response lot_devices_json(Reads&, const http::Request&);
http::Response lot_histogram(Reads&, const http::Request&);
http::Response part_lots(Reads&, const http::Request&);
http::Response part_trend_plot(Reads&, const http::Request&);
http::Response audit(Reads&, const http::Request&);

// A path id from the route's first capture, or the 400 that says what it must be.
std::optional<http::Response> bad_id(const http::Request& rq, std::int64_t& id, const char* what);

}  // namespace tiltbench::daemon::reads
