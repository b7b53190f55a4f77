#include <stdexcept>

#include "tiltbench/web/assets.hpp"

namespace tiltbench::web {

const Asset* find_asset(std::string_view name) {
    for (std::size_t i = 0; i < detail::kAssetCount; ++i)
        if (detail::kAssets[i].name == name) return &detail::kAssets[i];
    return nullptr;
}

const Asset& page() {
    static const Asset* const index = find_asset("index.html");
    if (!index) throw std::logic_error("web/assets/index.html was not compiled in");
    return *index;
}

}  // namespace tiltbench::web
