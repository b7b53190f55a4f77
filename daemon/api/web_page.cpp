#include "web_page.hpp"

#include "tiltbench/web/assets.hpp"

namespace tiltbench::daemon::pages {

namespace {

http::Response reply(const web::Asset& a) {
    http::Response res;
    res.content_type = std::string(a.content_type);
    res.body = std::string(a.body);
    res.headers.emplace_back("Content-Security-Policy", std::string(web::kContentSecurityPolicy));
    res.headers.emplace_back("X-Content-Type-Options", "nosniff");
    res.headers.emplace_back("Referrer-Policy", "no-referrer");
    res.headers.emplace_back("Cache-Control", "no-cache");
    return res;
}

}  // namespace

http::Response document() { return reply(web::page()); }

http::Response asset(const std::string& name) {
    const auto* a = name == "index.html" ? nullptr : web::find_asset(name);
    if (!a) return http::error(404, "not_found", "no asset '" + name + "'");
    return reply(*a);
}

}  // namespace tiltbench::daemon::pages
