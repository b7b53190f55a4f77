// Test helper: the samples of a Prometheus text exposition, and promtool's
// verdict on it ("" when it passes).
#pragma once

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

namespace tiltbench::testing_support {

// name{labels} -> value of every sample line.
inline std::map<std::string, double> samples(const std::string& text) {
    std::map<std::string, double> out;
    std::istringstream in(text);
    std::string line;
    while (std::getline(in, line)) {
        if (line.empty() || line[0] == '#') continue;
        const auto sp = line.rfind(' ');
        out[line.substr(0, sp)] = std::stod(line.substr(sp + 1));
    }
    return out;
}

inline std::string promtool_check(const std::string& text, const std::filesystem::path& dir) {
    if (std::system("command -v promtool >/dev/null 2>&1") != 0) return "promtool is not installed (apt-get install prometheus)";
    const auto path = (dir / "metrics.txt").string();
    std::ofstream(path) << text;
    std::string out;
    if (FILE* p = popen(("promtool check metrics < '" + path + "' 2>&1").c_str(), "r")) {
        char buf[512];
        while (std::fgets(buf, sizeof buf, p)) out += buf;
        if (pclose(p) != 0 && out.empty()) out = "promtool failed";
    }
    return out;
}


}  // namespace tiltbench::testing_support
