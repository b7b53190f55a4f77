// Test helper: a whole file as text ("" if it cannot be read).
#pragma once

#include <fstream>
#include <sstream>
#include <string>

namespace tiltbench::testing_support {

inline std::string read_file(const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

}  // namespace tiltbench::testing_support
