// Stack-up of the assembly's non-parallelisms, the paper's Table 2.
//
// Each layer of length L whose thickness varies by Δt = t_max − t_min across
// it tilts what sits on it by atan(Δt / L). With the gradients of all layers
// in one direction the tilts add (worst case); independent, they add as the
// root sum of squares. The paper's "most likely" value is the mean of the
// worst case with the largest contributor reversed and with the smallest
// reversed: W − t_largest − t_smallest.
#pragma once

#include <string>
#include <vector>

namespace tiltbench::est {

struct StackupLayer {
    std::string name;
    double length_um = 0.0;
    double thickness_min_um = 0.0;
    double thickness_max_um = 0.0;
};

struct StackupRow {
    std::string name;
    double thickness_difference_um;
    double tilt_deg;
};

struct Stackup {
    std::vector<StackupRow> rows;
    double worst_case_deg = 0.0;
    double rss_deg = 0.0;
    double most_likely_deg = 0.0;
    double largest_reversed_deg = 0.0;   // worst case with the largest tilt reversed
    double smallest_reversed_deg = 0.0;  // ... with the smallest reversed
    std::string largest_layer;
    std::string smallest_layer;
};

// Layers must be non-empty, lengths positive, t_max >= t_min >= 0; the
// caller (config loading) validates and names the input.
Stackup stackup(const std::vector<StackupLayer>& layers);

}  // namespace tiltbench::est
