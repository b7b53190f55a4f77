// The service's bearer token (api.hpp: load_or_create_token): read from its
// file, refused when others may read it, made when there is none.
#include <sys/stat.h>

#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>

#include "tiltbench/daemon/api.hpp"

namespace tiltbench::daemon {

std::string load_or_create_token(const std::string& path) {
    constexpr std::size_t kMinTokenChars = 16, kMaxTokenChars = 4096;
    struct stat st {};
    if (::stat(path.c_str(), &st) == 0) {
        if (!S_ISREG(st.st_mode))
            throw std::runtime_error("token file " + path + " is not a regular file (a directory, a device, ...): "
                                     "give the path of a file, or remove it and one is made");
        // Like ssh with its keys: a token others can read is no secret.
        if (st.st_mode & (S_IROTH | S_IWOTH | S_IWGRP)) {
            char mode[8];
            std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
            throw std::runtime_error("token file " + path + " has mode " + mode +
                                     ": others can read or change it; chmod 600 " + path + " (or 640 for a group)");
        }
        std::ifstream in(path);
        std::string t;
        if (!in || !std::getline(in, t)) throw std::runtime_error("token file " + path + " cannot be read or is empty");
        while (!t.empty() && std::isspace(static_cast<unsigned char>(t.back()))) t.pop_back();
        std::size_t lead = 0;
        while (lead < t.size() && std::isspace(static_cast<unsigned char>(t[lead]))) ++lead;
        t.erase(0, lead);
        for (std::size_t i = 0; i < t.size(); ++i) {
            const auto c = static_cast<unsigned char>(t[i]);
            if (c < 0x21 || c > 0x7E)
                throw std::runtime_error("token file " + path + ": character " + std::to_string(i + 1) +
                                         " of the token is not printable ASCII (a token is one word of 16 to 4096 "
                                         "visible characters)");
        }
        if (t.size() < kMinTokenChars || t.size() > kMaxTokenChars)
            throw std::runtime_error("token file " + path + " holds a token of " + std::to_string(t.size()) +
                                     " characters; it needs 16 to 4096 visible characters");
        return t;
    }
    std::random_device rd;
    static const char* hex = "0123456789abcdef";
    std::string t;
    for (int i = 0; i < 32; ++i) {
        const unsigned b = rd() & 0xFF;
        t += hex[b >> 4];
        t += hex[b & 0xF];
    }
    const mode_t old = ::umask(077);
    std::ofstream out(path);
    ::umask(old);
    if (!out) throw std::runtime_error("cannot create the token file " + path + ": " + std::strerror(errno));
    out << t << "\n";
    out.close();
    ::chmod(path.c_str(), 0600);
    return t;
}

}  // namespace tiltbench::daemon
