// The station's event stream (GET /api/v1/events): every event numbered
// into a backlog and pushed to each client's sink; a client that comes
// back with the id it saw last (Last-Event-ID, ?after=N) gets the backlog
// after it, then the new ones, with nothing falling between. Its lock is
// its own.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "http.hpp"
#include "tiltbench/core/mutex.hpp"

namespace tiltbench::daemon {

class Events {
public:
    static constexpr std::size_t kBacklog = 4096;  // a whole paper-profile run (~5 events a point) replays

    explicit Events(int max_clients) : max_clients_(max_clients) {}

    // Numbered into the backlog and pushed to every client; a client whose
    // sink refuses (gone, or too far behind) is let go.
    void emit(const std::string& type, const nlohmann::json& data);
    std::uint64_t last_id() const;  // 0: none yet
    std::size_t clients() const;    // alive ones
    // The stream for a client that saw `after` last (none: from the next
    // event); 503 at max_clients. Its place is taken here, where it is
    // counted, and kept until its sink comes (or the answer is dropped
    // unopened): the server may open it on another loop than the next
    // client's count.
    http::Response stream(std::optional<std::uint64_t> after);

private:
    struct Place;
    const int max_clients_;
    mutable core::Mutex mu_;
    std::deque<std::pair<std::uint64_t, std::string>> backlog_ TB_GUARDED_BY(mu_);
    std::uint64_t next_ TB_GUARDED_BY(mu_) = 1;
    std::vector<std::shared_ptr<http::Sink>> sinks_ TB_GUARDED_BY(mu_);
    std::size_t opening_ TB_GUARDED_BY(mu_) = 0;  // places taken by stream(), their sinks not yet come
};

}  // namespace tiltbench::daemon
