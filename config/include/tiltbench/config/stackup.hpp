// Stack-up files (config/examples/stackup-paper.json): the layers of an
// assembly whose non-parallelisms tilt the sensing axis.
//
//   {"layers": [{"name": "Socket", "length_um": 40132, "width_um": 22733,
//                "thickness_min_um": 5400, "thickness_max_um": 5600}, ...]}
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "tiltbench/estimators/stackup.hpp"

namespace tiltbench::config {

struct StackupFile {
    std::vector<est::StackupLayer> layers;
    std::vector<std::string> errors;  // every problem, each naming its JSON path
    bool ok() const { return errors.empty(); }
};

StackupFile parse_stackup(std::string_view json_text);

}  // namespace tiltbench::config
