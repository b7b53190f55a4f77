// Test helper: a TCP port on loopback that nothing listens on now (the
// kernel's pick, released again) for a server the test starts.
#pragma once

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <stdexcept>
#include <string>

namespace tiltbench::testing_support {

inline int free_loopback_port(const std::string& who) {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t n = sizeof a;
    const bool ok = fd >= 0 && ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
                    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n) == 0;
    if (fd >= 0) ::close(fd);
    if (!ok) throw std::runtime_error(who + ": no free port on loopback");
    return ntohs(a.sin_port);
}

}  // namespace tiltbench::testing_support
