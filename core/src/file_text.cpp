// A whole file as text, with the reason it cannot be read (file_text.hpp).
#include "tiltbench/core/file_text.hpp"

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

namespace tiltbench::core {

namespace {
constexpr std::uintmax_t kMaxInputBytes = 256u << 20;
}

FileText read_text_file(const std::string& path) {
    FileText f;
    if (path == "-") {  // standard input
        std::ostringstream ss;
        ss << std::cin.rdbuf();
        f.text = ss.str();
        f.ok = true;
        return f;
    }
    std::error_code ec;
    if (std::filesystem::is_directory(path, ec)) {
        f.error = "cannot read " + path + ": it is a directory";
        return f;
    }
    const auto size = std::filesystem::file_size(path, ec);
    if (!ec && size > kMaxInputBytes) {
        f.error = "cannot read " + path + ": " + std::to_string(size) + " bytes is more than the " +
                  std::to_string(kMaxInputBytes >> 20) + " MiB limit";
        return f;
    }
    std::ifstream in(path, std::ios::binary);
    if (!in) {
        f.error = "cannot read " + path + ": " + std::strerror(errno);
        return f;
    }
    std::ostringstream ss;
    ss << in.rdbuf();
    if (in.bad()) {
        f.error = "cannot read " + path + ": read error";
        return f;
    }
    f.text = ss.str();
    f.ok = true;
    return f;
}

}  // namespace tiltbench::core
