// The event-driven HTTP/1.1 server (server.hpp): Boost.Beast parses and
// writes, Boost.Asio runs loop_threads loops, each on its own thread, and a
// connection's handlers all run on its loop, in order, without a strand.
// Nothing here knows a route: the application's Admit decides.
#include "server.hpp"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <netinet/in.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/bind_executor.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <cctype>
#include <chrono>
#include <deque>
#include <limits>
#include <map>
#include <mutex>
#include <thread>

namespace tiltbench::daemon::http {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace bhttp = beast::http;
using tcp = net::ip::tcp;
// A connection's socket and stream, typed on its loop's executor (not the
// type-erased any_io_executor: no executor copied through a wrapper a call).
using LoopExecutor = net::io_context::executor_type;
using Socket = net::basic_stream_socket<tcp, LoopExecutor>;
using Stream = beast::basic_stream<tcp, LoopExecutor, beast::unlimited_rate_policy>;

namespace {

double steady_s() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::chrono::steady_clock::duration seconds(double s) {
    return std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(s));
}

bool iequal(std::string_view a, std::string_view b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
        if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i]))) return false;
    return true;
}

using Pairs = std::vector<std::pair<std::string, std::string>>;

// "a=1&b=x%20y" -> pairs; false for a malformed escape.
bool parse_query(std::string_view q, Pairs& out) {
    while (!q.empty()) {
        const auto amp = q.find('&');
        const auto item = q.substr(0, amp);
        q = amp == std::string_view::npos ? std::string_view{} : q.substr(amp + 1);
        if (item.empty()) continue;
        const auto eq = item.find('=');
        auto k = percent_decode(item.substr(0, eq), true);
        auto v = percent_decode(eq == std::string_view::npos ? std::string_view{} : item.substr(eq + 1), true);
        if (!k || !v) return false;
        out.emplace_back(std::move(*k), std::move(*v));
    }
    return true;
}

Response plain_error(int status, const char* code, const char* detail) {
    Response r;
    r.status = status;
    r.body = std::string("{\"error\":\"") + code + "\",\"detail\":\"" + detail + "\"}";
    return r;
}

// A file name for an answer saved to disk, from the path as sent: its
// segments after /api/v1/, decoded, joined by '-', every character but
// letters, digits, '.', '_' and '-' made '_' ("/api/v1/lots/L%2F1/devices.csv"
// is "lots-L_1-devices.csv"): nothing a shell, a path or a header can misread.
std::string download_name(std::string_view raw_path) {
    constexpr std::string_view kApi = "/api/v1/";
    if (raw_path.rfind(kApi, 0) == 0) raw_path.remove_prefix(kApi.size());
    std::string out;
    std::size_t from = 0;
    while (from <= raw_path.size()) {
        const std::size_t slash = std::min(raw_path.find('/', from), raw_path.size());
        const auto segment = percent_decode(raw_path.substr(from, slash - from), false).value_or("_");
        if (!segment.empty()) {
            if (!out.empty()) out += '-';
            for (unsigned char c : segment) out += std::isalnum(c) || c == '.' || c == '_' || c == '-' ? static_cast<char>(c) : '_';
        }
        from = slash + 1;
    }
    if (out.empty() || out.front() == '.') out.insert(0, "tiltbench");
    return out.substr(0, 200);
}

// What every answer carries (issue 29): nosniff; an SVG its own CSP (no
// script, its inline styles only); SVG and CSV a Content-Disposition. What a
// handler set itself stays.
template <class Message>
void safe_headers(Message& m, const Response& r, std::string_view raw_path) {
    const auto has = [&](const char* k) {
        for (const auto& [name, v] : r.headers)
            if (iequal(name, k)) return true;
        return false;
    };
    m.set("X-Content-Type-Options", "nosniff");
    const bool svg = r.content_type.rfind("image/svg+xml", 0) == 0, csv = r.content_type.rfind("text/csv", 0) == 0;
    if (svg && !has("Content-Security-Policy")) m.set("Content-Security-Policy", "default-src 'none'; style-src 'unsafe-inline'");
    if ((svg || csv) && !has("Content-Disposition"))
        m.set("Content-Disposition", std::string(svg ? "inline" : "attachment") + "; filename=\"" + download_name(raw_path) + "\"");
}

}  // namespace

std::optional<std::string> percent_decode(std::string_view text, bool query) {
    std::string out;
    out.reserve(text.size());
    const auto hex = [](char c) -> int {
        if (c >= '0' && c <= '9') return c - '0';
        if (c >= 'a' && c <= 'f') return c - 'a' + 10;
        if (c >= 'A' && c <= 'F') return c - 'A' + 10;
        return -1;
    };
    for (std::size_t i = 0; i < text.size(); ++i) {
        char c = text[i];
        if (c == '%') {
            if (i + 2 >= text.size()) return std::nullopt;
            const int h = hex(text[i + 1]), l = hex(text[i + 2]);
            if (h < 0 || l < 0) return std::nullopt;
            c = static_cast<char>(h * 16 + l);
            i += 2;
        } else if (c == '+' && query) {
            c = ' ';
        }
        if (c == '\0') return std::nullopt;
        out += c;
    }
    return out;
}

struct Server::Impl {
    Limits limits;
    Admit admit;
    // Before the loop: sessions, destroyed with the loop, give back their count here.
    std::mutex mu;
    std::map<std::string, int> per_address;
    int total = 0;
    std::atomic<double> pool_tick{steady_s()};

    // One event loop a thread, each its own io_context: a connection lives on
    // one loop, so its handlers run in order without a strand, and no loop
    // waits on another's lock. The first accepts and hands each connection
    // to the next loop in turn.
    struct Loop {
        net::io_context ioc{1};  // one thread runs it
        net::steady_timer tick_timer{ioc};
        std::atomic<double> tick{steady_s()};
    };
    std::vector<std::unique_ptr<Loop>> loops;
    std::size_t next_loop = 0;  // the acceptor's loop only
    net::thread_pool pool;
    tcp::acceptor acceptor;
    net::steady_timer accept_retry;

    // The Host names a request may give (lower case): Limits::allowed_hosts,
    // loopback's, and what bind() adds. Written before serve(), read after.
    std::vector<std::string> hosts;
    void allow_host(std::string h) {
        for (auto& c : h) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        if (std::find(hosts.begin(), hosts.end(), h) == hosts.end()) hosts.push_back(std::move(h));
    }
    // Host: "name", "name:port", "1.2.3.4:port", "[v6]:port"; a trailing dot
    // of a fully qualified name is the same name.
    bool host_allowed(std::string_view host) const {
        if (!host.empty() && host.front() == '[') {
            const auto close = host.find(']');
            if (close == std::string_view::npos) return false;
            host = host.substr(1, close - 1);
        } else if (const auto colon = host.find(':'); colon != std::string_view::npos && host.find(':', colon + 1) == std::string_view::npos) {
            host = host.substr(0, colon);
        }
        if (!host.empty() && host.back() == '.') host.remove_suffix(1);
        for (const auto& h : hosts)
            if (iequal(h, host)) return true;
        return false;
    }

    Impl(Limits l, Admit a)
        : limits(l),
          admit(std::move(a)),
          loops(make_loops(l.loop_threads)),
          pool(static_cast<std::size_t>(std::max(1, l.worker_threads))),
          acceptor(loops.front()->ioc),
          accept_retry(loops.front()->ioc) {
        for (const char* h : {"localhost", "127.0.0.1", "::1"}) allow_host(h);
        for (const auto& h : limits.allowed_hosts) allow_host(h);
    }

    // A place for one more connection from `address`, or false (then no count is taken).
    bool enter(const std::string& address) {
        std::lock_guard<std::mutex> lock(mu);
        auto& n = per_address[address];
        if (total >= limits.max_connections || n >= limits.max_per_address) {
            if (n == 0) per_address.erase(address);
            return false;
        }
        ++n;
        ++total;
        return true;
    }
    void leave(const std::string& address) {
        std::lock_guard<std::mutex> lock(mu);
        --total;
        if (--per_address[address] <= 0) per_address.erase(address);
    }

    static std::vector<std::unique_ptr<Loop>> make_loops(int n) {
        std::vector<std::unique_ptr<Loop>> out;
        for (int i = 0; i < std::max(1, n); ++i) out.push_back(std::make_unique<Loop>());
        return out;
    }

    void accept();
    // Once a second on every loop; the first also sends the pool its tick.
    void tick(Loop& loop) {
        loop.tick = steady_s();
        if (&loop == loops.front().get()) net::post(pool, [this] { pool_tick = steady_s(); });
        loop.tick_timer.expires_after(std::chrono::seconds(1));
        loop.tick_timer.async_wait([this, &loop](beast::error_code ec) {
            if (!ec) tick(loop);
        });
    }
};

namespace {

class Session;

// What the application holds of a stream client: the session may go (the
// client left, the server stopped) while the application still has this.
class SessionSink final : public Sink {
public:
    explicit SessionSink(std::weak_ptr<Session> s) : session_(std::move(s)) {}
    bool push(std::string text) override;
    bool alive() const override;

private:
    std::weak_ptr<Session> session_;
};

class Session final : public std::enable_shared_from_this<Session> {
public:
    Session(Server::Impl& srv, Socket socket, std::string address, std::string peer, bool counted)
        : srv_(srv),
          stream_(std::move(socket)),
          buffer_(srv.limits.max_header_bytes),
          address_(std::move(address)),
          peer_(std::move(peer)),
          counted_(counted),
          timer_(stream_.get_executor()) {}
    ~Session() {
        if (counted_) srv_.leave(address_);
    }

    void start() {
        if (!counted_) {
            auto r = plain_error(503, "too_many_connections",
                                 "too many connections from this address (or in all); close some and retry");
            return send(std::move(r), false);
        }
        stream_.expires_after(seconds(srv_.limits.header_timeout_s));
        read_head();
    }

    LoopExecutor executor() { return stream_.get_executor(); }

    bool open() {
        std::lock_guard<std::mutex> lock(qmu_);
        return !closed_;
    }

    // From any thread (SessionSink), never blocking.
    bool push(std::string text) {
        std::lock_guard<std::mutex> lock(qmu_);
        if (closed_) return false;
        if (queued_ + text.size() > srv_.limits.stream_queue_bytes) {
            closed_ = true;  // fallen too far behind: dropped, the others go on
            net::post(stream_.get_executor(), [self = shared_from_this()] { self->close(); });
            return false;
        }
        queued_ += text.size();
        queue_.push_back(std::move(text));
        if (!writing_) {
            writing_ = true;
            net::post(stream_.get_executor(), [self = shared_from_this()] { self->write_stream(); });
        }
        return true;
    }

private:
    Server::Impl& srv_;
    Stream stream_;
    beast::flat_buffer buffer_;
    std::string address_;
    std::string peer_;  // address:port, what a request's client is
    bool counted_;
    std::optional<bhttp::request_parser<bhttp::string_body>> parser_;
    bhttp::response<bhttp::span_body<const char>> res_;  // its body is body_'s or shared_body_'s
    std::string body_;
    std::shared_ptr<const std::string> shared_body_;
    Request rq_;
    Admission admission_;
    bool keep_alive_ = false;

    // Streaming state (the Sink side may be touched from other threads: qmu_).
    net::basic_waitable_timer<std::chrono::steady_clock, net::wait_traits<std::chrono::steady_clock>, LoopExecutor> timer_;
    std::mutex qmu_;
    std::deque<std::string> queue_;
    std::size_t queued_ = 0;
    bool writing_ = false, closed_ = false;
    std::string inflight_, heartbeat_;
    double write_started_s_ = 0, last_write_s_ = 0;
    std::optional<bhttp::response<bhttp::empty_body>> stream_head_;
    std::optional<bhttp::response_serializer<bhttp::empty_body>> stream_sr_;
    char discard_[512];

    // ---- one request -------------------------------------------------------------------

    void read_head() {
        parser_.emplace();
        parser_->header_limit(static_cast<std::uint32_t>(srv_.limits.max_header_bytes));
        // No limit on the head's Content-Length yet: the route and the token
        // are judged first (401 before 413), then the limit is set.
        parser_->body_limit(std::numeric_limits<std::uint64_t>::max());
        check_head();
    }

    // The head as sent, before Beast parses it: Beast unfolds obsolete line
    // folding (a header continued on a line that begins with a space or a
    // tab) silently, so a Transfer-Encoding on a continuation line was taken
    // as chunked. RFC 9112 5.2 lets a server refuse it: refused here, on the
    // raw bytes, once the head's end is in (or the limit, or a bare LF line:
    // then Beast answers as before).
    void check_head() {
        const auto d = buffer_.data();
        const std::string_view view(static_cast<const char*>(d.data()), d.size());
        const auto end = view.find("\r\n\r\n");
        if (end == std::string_view::npos && view.find("\n\n") == std::string_view::npos &&
            view.size() < srv_.limits.max_header_bytes) {
            stream_.async_read_some(buffer_.prepare(4096), [self = shared_from_this()](beast::error_code ec, std::size_t n) {
                if (ec) return self->on_head(ec);
                self->buffer_.commit(n);
                self->check_head();
            });
            return;
        }
        if (end != std::string_view::npos && folded(view.substr(0, end + 2)))
            return send(plain_error(400, "bad_request", "obsolete line folding: a header line begins with a space or a tab"), false);
        parse_head();
    }
    static bool folded(std::string_view head) {
        while (head.starts_with("\r\n")) head.remove_prefix(2);  // empty lines before the request line
        for (auto i = head.find("\r\n"); i != std::string_view::npos && i + 2 < head.size(); i = head.find("\r\n", i + 2))
            if (head[i + 2] == ' ' || head[i + 2] == '\t') return true;
        return false;
    }

    void parse_head() {
        bhttp::async_read_header(stream_, buffer_, *parser_,
                                 [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_head(ec); });
    }

    // Between requests on a keep-alive connection: the first byte within the
    // idle timeout, then the rest of the head within the header timeout.
    void await_next() {
        if (buffer_.size() > 0) {
            stream_.expires_after(seconds(srv_.limits.header_timeout_s));
            return read_head();
        }
        stream_.expires_after(seconds(srv_.limits.idle_timeout_s));
        stream_.async_read_some(buffer_.prepare(1024), [self = shared_from_this()](beast::error_code ec, std::size_t n) {
            if (ec) return self->close();
            self->buffer_.commit(n);
            self->stream_.expires_after(seconds(self->srv_.limits.header_timeout_s));
            self->read_head();
        });
    }

    void on_head(beast::error_code ec) {
        if (ec == bhttp::error::header_limit)
            return send(plain_error(431, "too_large", "the request head is larger than the limit"), false);
        if (ec == bhttp::error::end_of_stream || ec == beast::error::timeout || ec == net::error::operation_aborted ||
            ec == net::error::connection_reset || ec == net::error::eof)
            return close();
        if (ec) return send(plain_error(400, "bad_request", "the request is not HTTP/1.1"), false);

        const auto& msg = parser_->get();
        keep_alive_ = msg.keep_alive();
        // DNS rebinding: a page of another site that resolves its name to us
        // names its own Host. HTTP/1.1 must name one (RFC 9112 3.2).
        const auto host = msg.find(bhttp::field::host);
        if (host == msg.end() && msg.version() >= 11)
            return send(plain_error(400, "bad_request", "an HTTP/1.1 request must name its Host"), false);
        if (auto no = bad_framing(msg)) return send(std::move(*no), false);
        if (host != msg.end() && !srv_.host_allowed(std::string_view(host->value().data(), host->value().size())))
            return send(plain_error(421, "misdirected_request",
                                    "the Host is not this station's: name it by an address it listens on, or add the "
                                    "name to api.allowed_hosts"),
                        false);
        rq_ = Request{};
        rq_.client = peer_;
        rq_.method = std::string(msg.method_string());
        const std::string_view target(msg.target().data(), msg.target().size());
        const auto qpos = target.find('?');
        // The path stays as sent: routes match segment by segment and decode
        // each capture after (http::path_matches), so "%2F" in a serial is
        // part of the serial, not a separator. Checked here that it decodes.
        const auto raw_path = target.substr(0, qpos);
        auto params = std::make_shared<Pairs>();
        if (!percent_decode(raw_path, false) ||
            (qpos != std::string_view::npos && !parse_query(target.substr(qpos + 1), *params)))
            return send(plain_error(400, "bad_request", "the request target has a malformed percent escape"), false);
        rq_.path = std::string(raw_path);
        auto headers = std::make_shared<Pairs>();
        for (const auto& f : msg) headers->emplace_back(std::string(f.name_string()), std::string(f.value()));
        rq_.header = [headers](const std::string& k) -> std::optional<std::string> {
            for (const auto& [n, v] : *headers)
                if (iequal(n, k)) return v;
            return std::nullopt;
        };
        rq_.param = [params](const std::string& k) -> std::optional<std::string> {
            for (const auto& [n, v] : *params)
                if (n == k) return v;
            return std::nullopt;
        };

        const bool body_follows = !parser_->is_done();
        admission_ = srv_.admit(rq_);
        if (admission_.answer) return send(std::move(*admission_.answer), keep_alive_ && !body_follows);
        const auto length = parser_->content_length();
        if (length && *length > srv_.limits.max_body_bytes)
            return send(plain_error(413, "too_large", "the request body is larger than the limit"), false);
        if (!body_follows) return run();
        parser_->body_limit(srv_.limits.max_body_bytes);
        const auto expect = rq_.header("Expect");
        if (expect && iequal(*expect, "100-continue")) {
            static const std::string kContinue = "HTTP/1.1 100 Continue\r\n\r\n";
            net::async_write(stream_, net::buffer(kContinue), [self = shared_from_this()](beast::error_code e, std::size_t) {
                if (e) return self->close();
                self->read_body();
            });
            return;
        }
        read_body();
    }

    // How a body is framed, strictly (RFC 9112 6.1, 6.3): a Transfer-Encoding
    // in a request must be exactly "chunked", once, and never beside a
    // Content-Length (what smuggling plays on).
    template <class Message>
    static std::optional<Response> bad_framing(const Message& msg) {
        const auto te = msg.count(bhttp::field::transfer_encoding);
        if (te == 0) return std::nullopt;
        if (te > 1) return plain_error(400, "bad_request", "Transfer-Encoding is given twice");
        std::string_view v(msg[bhttp::field::transfer_encoding].data(), msg[bhttp::field::transfer_encoding].size());
        while (!v.empty() && (v.front() == ' ' || v.front() == '\t')) v.remove_prefix(1);
        while (!v.empty() && (v.back() == ' ' || v.back() == '\t')) v.remove_suffix(1);
        if (!iequal(v, "chunked")) return plain_error(400, "bad_request", "a request's Transfer-Encoding must be chunked");
        if (msg.count(bhttp::field::content_length) > 0)
            return plain_error(400, "bad_request", "a request gives both Transfer-Encoding and Content-Length");
        return std::nullopt;
    }

    void read_body() {
        stream_.expires_after(seconds(srv_.limits.header_timeout_s));
        bhttp::async_read(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
            if (ec == bhttp::error::body_limit)
                return self->send(plain_error(413, "too_large", "the request body is larger than the limit"), false);
            if (ec == beast::error::timeout || ec == bhttp::error::end_of_stream || ec == net::error::eof ||
                ec == net::error::connection_reset)
                return self->close();
            if (ec) return self->send(plain_error(400, "bad_request", "the request body is malformed"), false);
            self->rq_.body = std::move(self->parser_->get().body());
            self->run();
        });
    }

    static Response call(const Admission& a, const Request& rq) {
        try {
            return a.run(rq);
        } catch (...) {
            return plain_error(500, "internal", "a handler failed");
        }
    }

    void run() {
        stream_.expires_never();
        if (!admission_.may_block) return send(call(admission_, rq_), keep_alive_);
        net::post(srv_.pool, [self = shared_from_this()] {
            auto r = call(self->admission_, self->rq_);
            net::post(self->stream_.get_executor(),
                      [self, r = std::move(r)]() mutable { self->send(std::move(r), self->keep_alive_); });
        });
    }

    void send(Response r, bool keep) {
        if (r.open) return open_stream(std::move(r));
        res_ = {};
        res_.version(11);
        res_.result(static_cast<unsigned>(r.status));
        res_.set(bhttp::field::server, "tiltbench");
        res_.set(bhttp::field::content_type, r.content_type);
        safe_headers(res_, r, rq_.path);
        for (const auto& [k, v] : r.headers) res_.set(k, v);
        body_ = std::move(r.body);
        shared_body_ = std::move(r.shared_body);
        const std::string& body = shared_body_ ? *shared_body_ : body_;
        res_.body() = {body.data(), body.size()};
        if (r.written) keep = false;  // the service may go away right after: no next request on this one
        res_.keep_alive(keep);
        res_.prepare_payload();
        stream_.expires_after(seconds(srv_.limits.write_timeout_s));
        bhttp::async_write(stream_, res_, [self = shared_from_this(), keep, written = std::move(r.written)](beast::error_code ec, std::size_t) {
            self->shared_body_.reset();  // the cache's to forget
            if (written) {
                beast::error_code ignored;
                self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);  // the client has all of it
                written();
            }
            if (ec) return self->close();
            if (!keep) return self->linger();
            self->await_next();
        });
    }

    // After a refusal with a body still coming: stop sending, read and drop
    // what the client already sent for a moment (so it sees the answer
    // rather than a reset), then close.
    void linger() {
        beast::error_code ec;
        stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
        stream_.expires_after(std::chrono::milliseconds(500));
        drain(64 * 1024);
    }
    void drain(std::size_t left) {
        stream_.async_read_some(net::buffer(discard_), [self = shared_from_this(), left](beast::error_code ec, std::size_t n) {
            if (ec || n >= left) return self->close();
            self->drain(left - n);
        });
    }

    void close() {
        {
            std::lock_guard<std::mutex> lock(qmu_);
            closed_ = true;
        }
        timer_.cancel();
        beast::error_code ec;
        stream_.socket().shutdown(tcp::socket::shutdown_both, ec);
        stream_.socket().close(ec);
    }

    // ---- a stream ----------------------------------------------------------------------

    void open_stream(Response r) {
        stream_.expires_never();
        heartbeat_ = std::move(r.heartbeat);
        stream_head_.emplace(static_cast<bhttp::status>(r.status), 11);
        stream_head_->set(bhttp::field::server, "tiltbench");
        stream_head_->set(bhttp::field::content_type, r.content_type);
        safe_headers(*stream_head_, r, rq_.path);
        for (const auto& [k, v] : r.headers) stream_head_->set(k, v);
        stream_head_->chunked(true);
        stream_head_->keep_alive(false);
        stream_sr_.emplace(*stream_head_);
        {
            std::lock_guard<std::mutex> lock(qmu_);
            writing_ = true;  // the head first; pushes queue behind it
        }
        write_started_s_ = last_write_s_ = steady_s();
        bhttp::async_write_header(stream_.socket(), *stream_sr_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
            if (ec) return self->close();
            self->last_write_s_ = steady_s();
            self->write_stream();
        });
        watch_peer();
        beat();
        r.open(std::make_shared<SessionSink>(weak_from_this()));
    }

    // A stream client sends nothing more; a read that ends means it has gone.
    void watch_peer() {
        stream_.socket().async_read_some(net::buffer(discard_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
            if (ec) return self->close();
            self->watch_peer();
        });
    }

    // Once a second: a heartbeat when idle; closed when a write is stuck.
    void beat() {
        timer_.expires_after(std::chrono::seconds(1));
        timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
            if (ec) return;
            const double now = steady_s();
            bool stuck, idle;
            {
                std::lock_guard<std::mutex> lock(self->qmu_);
                if (self->closed_) return;
                stuck = self->writing_ && now - self->write_started_s_ > self->srv_.limits.write_timeout_s;
                idle = !self->writing_ && now - self->last_write_s_ >= 0.9;
            }
            if (stuck) return self->close();
            if (idle && !self->heartbeat_.empty()) self->push(self->heartbeat_);
            self->beat();
        });
    }

    void write_stream() {
        {
            std::lock_guard<std::mutex> lock(qmu_);
            if (closed_) return;
            if (queue_.empty()) {
                writing_ = false;
                return;
            }
            inflight_.clear();
            for (auto& t : queue_) inflight_ += t;
            queue_.clear();
            writing_ = true;
        }
        write_started_s_ = steady_s();
        net::async_write(stream_.socket(), bhttp::make_chunk(net::buffer(inflight_)),
                         [self = shared_from_this()](beast::error_code ec, std::size_t) {
                             if (ec) return self->close();
                             {
                                 std::lock_guard<std::mutex> lock(self->qmu_);
                                 self->queued_ -= self->inflight_.size();
                             }
                             self->last_write_s_ = steady_s();
                             self->write_stream();
                         });
    }
};

bool SessionSink::push(std::string text) {
    const auto s = session_.lock();
    return s && s->push(std::move(text));
}

bool SessionSink::alive() const {
    const auto s = session_.lock();
    return s && s->open();
}

}  // namespace

void Server::Impl::accept() {
    const auto on_accept = [this](beast::error_code ec, Socket socket) {
        if (ec == net::error::operation_aborted || !acceptor.is_open()) return;
        if (ec) {  // out of descriptors, most likely: wait a moment rather than spin
            accept_retry.expires_after(std::chrono::milliseconds(100));
            accept_retry.async_wait([this](beast::error_code e) {
                if (!e) accept();
            });
            return;
        }
        socket.set_option(tcp::no_delay(true), ec);  // else small answers wait out the peer's delayed ACK
        const auto peer = socket.remote_endpoint(ec);
        std::string address = ec ? std::string("?") : peer.address().to_string();
        std::string client = ec ? address
                                : (peer.address().is_v6() ? "[" + address + "]" : address) + ":" + std::to_string(peer.port());
        const bool counted = enter(address);
        auto session = std::make_shared<Session>(*this, std::move(socket), std::move(address), std::move(client), counted);
        net::post(session->executor(), [session] { session->start(); });  // on its own loop from the first
        accept();
    };
    auto& loop = *loops[next_loop++ % loops.size()];
    acceptor.async_accept(loop.ioc, on_accept);
}

Server::Server(Limits limits, Admit admit) : impl_(std::make_unique<Impl>(limits, std::move(admit))) {}

Server::~Server() {
    stop();
    impl_->pool.join();
}

int Server::bind(const std::string& address, int port, std::string& error) {
    beast::error_code ec;
    const auto addr = net::ip::make_address(address, ec);
    const auto fail = [&](const std::string& what) {
        error = "cannot listen on " + address + ":" + std::to_string(port) + " (" + what + ")";
        return -1;
    };
    if (ec) return fail("not an IP address");
    const tcp::endpoint ep(addr, static_cast<unsigned short>(port));
    auto& a = impl_->acceptor;
    a.open(ep.protocol(), ec);
    if (ec) return fail(ec.message());
    a.set_option(net::socket_base::reuse_address(true), ec);
    a.bind(ep, ec);
    if (ec) return fail(ec == net::error::address_in_use ? "in use" : ec.message() + ": not an address of this machine?");
    a.listen(net::socket_base::max_listen_connections, ec);
    if (ec) return fail(ec.message());
    impl_->allow_host(addr.to_string());
    if (addr.is_unspecified()) {  // every interface: each one's address, and the machine's name
        ifaddrs* list = nullptr;
        if (getifaddrs(&list) == 0) {
            for (const ifaddrs* i = list; i; i = i->ifa_next) {
                if (!i->ifa_addr || (i->ifa_addr->sa_family != AF_INET && i->ifa_addr->sa_family != AF_INET6)) continue;
                char text[INET6_ADDRSTRLEN] = {};
                const void* raw = i->ifa_addr->sa_family == AF_INET
                                      ? static_cast<const void*>(&reinterpret_cast<const sockaddr_in*>(i->ifa_addr)->sin_addr)
                                      : static_cast<const void*>(&reinterpret_cast<const sockaddr_in6*>(i->ifa_addr)->sin6_addr);
                if (inet_ntop(i->ifa_addr->sa_family, raw, text, sizeof text)) impl_->allow_host(text);
            }
            freeifaddrs(list);
        }
        char name[256] = {};
        if (gethostname(name, sizeof name - 1) == 0 && name[0]) impl_->allow_host(name);
    }
    return a.local_endpoint().port();
}

void Server::serve() {
    auto& s = *impl_;
    s.accept();
    for (auto& loop : s.loops) s.tick(*loop);
    std::vector<std::jthread> more;
    for (std::size_t i = 1; i < s.loops.size(); ++i) more.emplace_back([&loop = *s.loops[i]] { loop.ioc.run(); });
    s.loops.front()->ioc.run();
}

void Server::stop() {
    for (auto& loop : impl_->loops) loop->ioc.stop();
}

double Server::heartbeat_s() const {
    double oldest = impl_->pool_tick.load();
    for (const auto& loop : impl_->loops) oldest = std::min(oldest, loop->tick.load());
    return oldest;
}

void Server::post_to_loop(std::function<void()> f) { net::post(impl_->loops.front()->ioc, std::move(f)); }

std::size_t Server::connections() const {
    std::lock_guard<std::mutex> lock(impl_->mu);
    return static_cast<std::size_t>(impl_->total);
}

}  // namespace tiltbench::daemon::http
