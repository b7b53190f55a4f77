// Test helper: a plain TCP client for HTTP tests that a library client would
// hide: idle and trickling sockets, chunked bodies, a chosen source address
// (any 127.x.y.z is loopback), responses read one at a time.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <optional>
#include <stdexcept>
#include <string>

namespace tiltbench::testing_support {

class RawHttp {
public:
    explicit RawHttp(int port, const std::string& from = "127.0.0.1", int rcvbuf = 0) {
        fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
        if (fd_ < 0) throw std::runtime_error("socket: " + std::string(std::strerror(errno)));
        if (rcvbuf > 0) ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
        const int one = 1;
        ::setsockopt(fd_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        sockaddr_in src{};
        src.sin_family = AF_INET;
        ::inet_pton(AF_INET, from.c_str(), &src.sin_addr);
        if (::bind(fd_, reinterpret_cast<sockaddr*>(&src), sizeof src) != 0)
            throw std::runtime_error("bind " + from + ": " + std::strerror(errno));
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_port = htons(static_cast<std::uint16_t>(port));
        ::inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
        if (::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
            throw std::runtime_error("connect: " + std::string(std::strerror(errno)));
    }
    ~RawHttp() {
        if (fd_ >= 0) ::close(fd_);
    }
    RawHttp(const RawHttp&) = delete;
    RawHttp& operator=(const RawHttp&) = delete;

    // False once the peer has closed or reset (EPIPE, ECONNRESET).
    bool send(const std::string& s) {
        std::size_t done = 0;
        while (done < s.size()) {
            const auto n = ::send(fd_, s.data() + done, s.size() - done, MSG_NOSIGNAL);
            if (n <= 0) return false;
            done += static_cast<std::size_t>(n);
        }
        return true;
    }

    // Bytes that arrive within timeout_s (empty: none). Sets closed() on EOF or reset.
    std::string receive_some(double timeout_s) {
        pollfd p{fd_, POLLIN, 0};
        if (::poll(&p, 1, static_cast<int>(timeout_s * 1000)) <= 0) return {};
        char buf[65536];
        const auto n = ::recv(fd_, buf, sizeof buf, 0);
        if (n <= 0) {
            closed_ = true;
            return {};
        }
        return std::string(buf, static_cast<std::size_t>(n));
    }

    // Waits up to timeout_s for the peer to close; true when it did.
    bool wait_closed(double timeout_s) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (!closed_ && std::chrono::steady_clock::now() < until) {
            const double left = std::chrono::duration<double>(until - std::chrono::steady_clock::now()).count();
            pending_ += receive_some(std::max(0.01, left));
        }
        return closed_;
    }

    struct Reply {
        int status = 0;
        std::string head, body;
    };
    // One whole response (Content-Length bodies; a head alone for 1xx), or nullopt.
    std::optional<Reply> response(double timeout_s = 10) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        for (;;) {
            const auto end = pending_.find("\r\n\r\n");
            if (end != std::string::npos) {
                Reply r;
                r.head = pending_.substr(0, end + 4);
                r.status = std::atoi(r.head.c_str() + 9);
                std::size_t length = 0;
                if (const auto cl = lower(r.head).find("content-length:"); cl != std::string::npos)
                    length = static_cast<std::size_t>(std::atol(r.head.c_str() + cl + 15));
                if (pending_.size() >= end + 4 + length) {
                    r.body = pending_.substr(end + 4, length);
                    pending_.erase(0, end + 4 + length);
                    return r;
                }
            }
            if (closed_ || std::chrono::steady_clock::now() > until) return std::nullopt;
            pending_ += receive_some(0.05);
        }
    }
    // A chunked body, after a head the caller sent: up to `chunks` chunks of
    // `chunk_bytes`, looking `poll_s` for an answer before each, until an
    // answer's head arrives or the peer closes. Returns the chunks sent; the
    // answer is then response().
    int send_chunks_until_answer(std::size_t chunk_bytes, int chunks, double poll_s) {
        char size[24];
        std::snprintf(size, sizeof size, "%zx\r\n", chunk_bytes);
        const std::string chunk = size + std::string(chunk_bytes, 'x') + "\r\n";
        int sent = 0;
        for (; sent < chunks; ++sent) {
            pending_ += receive_some(poll_s);
            if (closed_ || pending_.find("\r\n\r\n") != std::string::npos || !send(chunk)) break;
        }
        return sent;
    }
    std::string& pending() { return pending_; }
    bool closed() const { return closed_; }

private:
    static std::string lower(std::string s) {
        for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        return s;
    }
    int fd_ = -1;
    bool closed_ = false;
    std::string pending_;
};

}  // namespace tiltbench::testing_support
