#include "tiltbench/config/stackup.hpp"

#include <cmath>

#include "tiltbench/core/json_reader.hpp"

namespace tiltbench::config {

StackupFile parse_stackup(std::string_view text) {
    StackupFile out;
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception& e) {  // parse_error, and out_of_range for a number too large
        out.errors.push_back(std::string("not valid JSON: ") + e.what());
        return out;
    }
    json::ObjectReader top(j, "", out.errors);
    const nlohmann::json* layers = top.array("layers", true);
    top.reject_unknown();
    if (!layers) return out;
    if (layers->empty()) top.error("layers", "must have at least one layer");
    for (std::size_t i = 0; i < layers->size(); ++i) {
        const std::string path = "layers[" + std::to_string(i) + "]";
        json::ObjectReader r((*layers)[i], path, out.errors);
        est::StackupLayer l;
        l.name = r.string("name", true);
        r.string("shape", false);
        l.length_um = r.number("length_um", true);
        const double width_um = r.number("width_um", false, 1.0);
        l.thickness_min_um = r.number("thickness_min_um", true);
        l.thickness_max_um = r.number("thickness_max_um", true);
        r.reject_unknown();
        if (!r.valid()) continue;
        if (!(l.length_um > 0.0)) r.error(r.path("length_um"), "must be > 0");
        if (!(width_um > 0.0)) r.error(r.path("width_um"), "must be > 0");
        if (l.thickness_min_um < 0.0) r.error(r.path("thickness_min_um"), "must be >= 0");
        if (l.thickness_max_um < l.thickness_min_um)
            r.error(r.path("thickness_max_um"), "must be >= thickness_min_um");
        out.layers.push_back(std::move(l));
    }
    if (!out.ok()) out.layers.clear();
    return out;
}

}  // namespace tiltbench::config
