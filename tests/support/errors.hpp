// Test helper: does any collected error message contain `text`?
#pragma once

#include <string>
#include <vector>

namespace tiltbench::testing_support {

inline bool has_error(const std::vector<std::string>& errors, const std::string& text) {
    for (const auto& e : errors)
        if (e.find(text) != std::string::npos) return true;
    return false;
}

}  // namespace tiltbench::testing_support
