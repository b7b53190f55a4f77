#include "tiltbench/estimators/stackup.hpp"

#include <cmath>

#include "tiltbench/estimators/model.hpp"

namespace tiltbench::est {

Stackup stackup(const std::vector<StackupLayer>& layers) {
    Stackup out;
    double sum_sq = 0.0;
    std::size_t largest = 0, smallest = 0;
    for (std::size_t i = 0; i < layers.size(); ++i) {
        const auto& l = layers[i];
        const double dt = l.thickness_max_um - l.thickness_min_um;
        const double tilt = std::atan(dt / l.length_um) * kDegPerRad;
        out.rows.push_back({l.name, dt, tilt});
        out.worst_case_deg += tilt;
        sum_sq += tilt * tilt;
        if (tilt > out.rows[largest].tilt_deg) largest = i;
        if (tilt < out.rows[smallest].tilt_deg) smallest = i;
    }
    out.rss_deg = std::sqrt(sum_sq);
    if (!out.rows.empty()) {
        out.largest_layer = out.rows[largest].name;
        out.smallest_layer = out.rows[smallest].name;
        out.largest_reversed_deg = out.worst_case_deg - 2.0 * out.rows[largest].tilt_deg;
        out.smallest_reversed_deg = out.worst_case_deg - 2.0 * out.rows[smallest].tilt_deg;
        out.most_likely_deg = 0.5 * (out.largest_reversed_deg + out.smallest_reversed_deg);
    }
    return out;
}

}  // namespace tiltbench::est
