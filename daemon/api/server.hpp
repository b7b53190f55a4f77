// The HTTP/1.1 server under the REST API: event-driven (Boost.Beast on
// Boost.Asio, in server.cpp only), so a connection that is idle, slow or
// streaming costs a few kilobytes, not a thread. Its rules:
//  - a new connection's head must arrive within header_timeout_s, the next
//    request on a keep-alive connection within idle_timeout_s; else it is closed;
//  - at most max_connections in all and max_per_address from one address
//    (beyond: 503 and closed);
//  - a head is admitted (route, token) before any body is read: a refusal is
//    answered at once; a body over max_body_bytes is a 413 before more than
//    the limit is read, whether sized by Content-Length or chunked;
//  - handlers that may block run on a worker pool, never on a loop (there
//    are loop_threads; a connection's handlers all run on its own, in order);
//  - a stream client that stops reading is dropped once stream_queue_bytes
//    wait for it, or a write takes longer than write_timeout_s.
#pragma once

#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "http.hpp"

namespace tiltbench::daemon::http {

struct Limits {
    std::size_t max_body_bytes = 64 * 1024;
    std::size_t max_header_bytes = 16 * 1024;
    double header_timeout_s = 10, idle_timeout_s = 30, write_timeout_s = 10;
    int max_connections = 512, max_per_address = 64;
    std::size_t stream_queue_bytes = 1 << 20;
    int worker_threads = 4;
    // Event loops, each its own thread and io_context; connections are handed
    // to them in turn. bench_http, 2 cores shared with wrk: two against one
    // gave a kept 32 kB history 0.98x nginx (0.79x), /metrics 0.70x (0.56x),
    // /health alike; one loop left a core partly idle (README, Performance).
    int loop_threads = 2;
    // The Host a request may name (its port aside): localhost, 127.0.0.1,
    // ::1, the address bound (every local interface's when it is 0.0.0.0 or
    // ::) and these. Another is 421 (DNS rebinding); none on HTTP/1.1, 400.
    std::vector<std::string> allowed_hosts;
};

class Server {
public:
    using Admit = std::function<Admission(Request&)>;
    Server(Limits limits, Admit admit);
    ~Server();
    Server(const Server&) = delete;
    Server& operator=(const Server&) = delete;

    // Bind and listen (port 0: any free port); returns the port, or -1 with `error` set.
    int bind(const std::string& address, int port, std::string& error);
    void serve();  // runs the first loop on this thread, the others on their own, until stop()
    void stop();

    // Steady-clock seconds when every loop and the worker pool last all ran a
    // tick (one a second): a stuck loop or a pool whose every worker hangs
    // stops it moving, and the service watchdog sees that.
    double heartbeat_s() const;
    // Runs `f` on the first event loop (for tests of the watchdog).
    void post_to_loop(std::function<void()> f);
    std::size_t connections() const;

    struct Impl;  // server.cpp: the loops, the pool, the connections

private:
    std::unique_ptr<Impl> impl_;
};

// Percent-decoding of a path ('+' kept) or a query value ('+' is a space);
// nullopt for a malformed escape or a NUL byte.
std::optional<std::string> percent_decode(std::string_view text, bool query);

}  // namespace tiltbench::daemon::http
