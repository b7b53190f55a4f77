// The event stream (events.hpp).
#include "events.hpp"

#include <algorithm>
#include <nlohmann/json.hpp>

#include "tiltbench/daemon/analysis.hpp"  // json_text

namespace tiltbench::daemon {

void Events::emit(const std::string& type, const nlohmann::json& data) {
    core::Lock lock(mu_);
    const auto n = next_++;
    backlog_.emplace_back(n, "id: " + std::to_string(n) + "\nevent: " + type + "\ndata: " + json_text(data) + "\n\n");
    while (backlog_.size() > kBacklog) backlog_.pop_front();
    const auto& text = backlog_.back().second;
    sinks_.erase(std::remove_if(sinks_.begin(), sinks_.end(), [&](const auto& s) { return !s->push(text); }), sinks_.end());
}

std::uint64_t Events::last_id() const {
    core::Lock lock(mu_);
    return next_ - 1;
}

std::size_t Events::clients() const {
    core::Lock lock(mu_);
    return static_cast<std::size_t>(std::count_if(sinks_.begin(), sinks_.end(), [](const auto& s) { return s->alive(); }));
}

// A place stream() took: its sink takes it over, or it is given back when
// the answer goes unopened.
struct Events::Place {
    Events& events;
    bool taken = false;  // under events.mu_: true once the sink has the place (it holds one of opening_ till then)
    explicit Place(Events& e) : events(e) {}
    Place(const Place&) = delete;
    Place& operator=(const Place&) = delete;
    ~Place() {
        core::Lock lock(events.mu_);
        if (!taken) --events.opening_;
    }
};

http::Response Events::stream(std::optional<std::uint64_t> after) {
    std::uint64_t from;
    std::shared_ptr<Place> place;
    {
        core::Lock lock(mu_);
        sinks_.erase(std::remove_if(sinks_.begin(), sinks_.end(), [](const auto& s) { return !s->alive(); }), sinks_.end());
        if (sinks_.size() + opening_ >= static_cast<std::size_t>(max_clients_))
            return http::error(503, "too_many_clients",
                               "the event stream has " + std::to_string(sinks_.size() + opening_) +
                                   " clients, the most it takes (api.max_event_clients); close one and retry");
        from = after ? std::min<std::uint64_t>(*after + 1, next_) : next_;
        place = std::make_shared<Place>(*this);  // given back, if need be, outside this lock (as the answer goes)
        ++opening_;
    }
    http::Response res;
    res.content_type = "text/event-stream";
    res.headers.emplace_back("Cache-Control", "no-cache");
    res.heartbeat = ": keep-alive\n\n";
    // The backlog after `from`, then every new event: under one lock, so none falls between.
    res.open = [this, from, place](std::shared_ptr<http::Sink> sink) {
        core::Lock lock(mu_);
        if (!place->taken) --opening_;
        place->taken = true;  // the sink has the place (or, gone already, gives it up)
        for (const auto& [n, text] : backlog_)
            if (n >= from && !sink->push(text)) return;
        sinks_.push_back(std::move(sink));
    };
    return res;
}

}  // namespace tiltbench::daemon
