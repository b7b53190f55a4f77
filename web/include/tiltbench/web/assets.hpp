// The station web page: its HTML, script and style, compiled in (web/assets).
// The page is one document for every page path (/, /runs/{id}, /devices/{serial},
// /lots/{lot}, /parts/{part}); its script reads the path and draws the page
// from the REST API.
#pragma once

#include <cstddef>
#include <string_view>

namespace tiltbench::web {

struct Asset {
    std::string_view name;          // "app.js"
    std::string_view content_type;  // "text/javascript; charset=utf-8"
    std::string_view body;
};

// An asset by its name (as under /assets/), or null.
const Asset* find_asset(std::string_view name);
// The page document.
const Asset& page();

// What every page and asset is served with: scripts and styles from this
// origin only (no inline script), images from it and from the blob: URLs the
// page makes of fetched SVG, no framing.
inline constexpr std::string_view kContentSecurityPolicy =
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; connect-src 'self'; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

namespace detail {
extern const Asset kAssets[];
extern const std::size_t kAssetCount;
}  // namespace detail

}  // namespace tiltbench::web
