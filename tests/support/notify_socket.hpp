// Test helper: systemd's side of sd_notify, a datagram socket at a path
// (NOTIFY_SOCKET) that collects what the daemon sends.
#pragma once

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace tiltbench::testing_support {

class NotifySocket {
public:
    explicit NotifySocket(const std::string& path) {
        fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
        sockaddr_un a{};
        a.sun_family = AF_UNIX;
        std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path.c_str());
        if (fd_ < 0 || ::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) throw std::runtime_error("bind " + path);
    }
    ~NotifySocket() { ::close(fd_); }
    // Every message until one contains `what` (true), or the timeout (false).
    bool wait_for(const std::string& what, double timeout_s) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (std::chrono::steady_clock::now() < until) {
            pollfd p{fd_, POLLIN, 0};
            if (::poll(&p, 1, 100) <= 0) continue;
            char buf[4096];
            const auto n = ::recv(fd_, buf, sizeof buf, 0);
            if (n <= 0) continue;
            const std::string msg(buf, static_cast<std::size_t>(n));
            seen += msg + "|";
            if (msg.find(what) != std::string::npos) return true;
        }
        return false;
    }
    std::string seen;

private:
    int fd_ = -1;
};

}  // namespace tiltbench::testing_support
