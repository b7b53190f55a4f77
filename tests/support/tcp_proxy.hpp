// Test helper: a TCP proxy on 127.0.0.1 in front of a server, whose line
// can be cut as a network is cut: while cut, no byte goes either way and a
// new connection is accepted and then left silent (as a SYN into a dead
// link, nothing answers); restored, the held connections are closed (as
// TCP gives up on them at last) and new ones are forwarded again.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

namespace tiltbench::testing_support {

class TcpProxy {
public:
    explicit TcpProxy(int target_port) : target_(target_port) {
        listen_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
        const int one = 1;
        ::setsockopt(listen_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        socklen_t n = sizeof a;
        if (::bind(listen_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(listen_, 16) != 0 ||
            ::getsockname(listen_, reinterpret_cast<sockaddr*>(&a), &n) != 0)
            throw std::runtime_error("TcpProxy: cannot listen");
        port_ = ntohs(a.sin_port);
        thread_ = std::thread([this] { loop(); });
    }
    ~TcpProxy() {
        stop_ = true;
        thread_.join();
        for (auto& p : pairs_) close_pair(p);
        for (auto& p : orphans_) close_pair(p);
        ::close(listen_);
    }
    TcpProxy(const TcpProxy&) = delete;
    TcpProxy& operator=(const TcpProxy&) = delete;
    int port() const { return port_; }
    void cut() { cut_ = true; }
    // `close_held` false: the connections held through the cut stay open on
    // the server's side for as long as the proxy lives (as when the server
    // never learns that the client went), only new ones are forwarded.
    void restore(bool close_held = true) {
        std::lock_guard<std::mutex> lock(mu_);
        for (auto& p : pairs_) {
            if (close_held) close_pair(p);
            else orphans_.push_back(p);
        }
        pairs_.clear();
        cut_ = false;
    }
    int connections() const {  // accepted in all
        return accepted_.load();
    }

private:
    struct Pair {
        int client = -1, server = -1;
    };
    static void close_pair(Pair& p) {
        if (p.client >= 0) ::close(p.client);
        if (p.server >= 0) ::close(p.server);
        p.client = p.server = -1;
    }
    int dial() const {
        const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        a.sin_port = htons(static_cast<std::uint16_t>(target_));
        if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
            ::close(fd);
            return -1;
        }
        return fd;
    }
    void loop() {
        char buf[65536];
        while (!stop_) {
            std::lock_guard<std::mutex> lock(mu_);
            std::vector<pollfd> fds{{listen_, POLLIN, 0}};
            const bool cut = cut_;
            for (auto& p : pairs_) {
                if (cut) break;  // the line is dead: nothing moves, nothing closes
                fds.push_back({p.client, POLLIN, 0});
                fds.push_back({p.server, static_cast<short>(p.server >= 0 ? POLLIN : 0), 0});
            }
            if (::poll(fds.data(), fds.size(), 20) <= 0) continue;
            if (fds[0].revents & POLLIN) {
                Pair p;
                p.client = ::accept4(listen_, nullptr, nullptr, SOCK_CLOEXEC);
                ++accepted_;
                if (!cut) p.server = dial();
                if (p.client >= 0 && (cut || p.server >= 0)) pairs_.push_back(p);
                else close_pair(p);
            }
            if (cut) continue;
            const std::size_t polled = (fds.size() - 1) / 2;  // a pair accepted just now waits for the next round
            for (std::size_t i = 0; i < polled; ++i) {
                auto& p = pairs_[i];
                const auto& c = fds[1 + 2 * i];
                const auto& s = fds[2 + 2 * i];
                bool gone = p.server < 0;
                if (!gone && (c.revents & (POLLIN | POLLHUP | POLLERR))) gone = !forward(p.client, p.server, buf, sizeof buf);
                if (!gone && (s.revents & (POLLIN | POLLHUP | POLLERR))) gone = !forward(p.server, p.client, buf, sizeof buf);
                if (gone) close_pair(p);
            }
            std::erase_if(pairs_, [](const Pair& p) { return p.client < 0; });
        }
    }
    static bool forward(int from, int to, char* buf, std::size_t size) {
        const ssize_t n = ::read(from, buf, size);
        if (n <= 0) return false;
        for (ssize_t done = 0; done < n;) {
            const ssize_t w = ::write(to, buf + done, static_cast<std::size_t>(n - done));
            if (w <= 0) return false;
            done += w;
        }
        return true;
    }
    int target_, listen_ = -1, port_ = 0;
    std::atomic<bool> stop_{false}, cut_{false};
    std::atomic<int> accepted_{0};
    std::mutex mu_;
    std::vector<Pair> pairs_, orphans_;
    std::thread thread_;
};

}  // namespace tiltbench::testing_support
