// The web page's document and assets (web/) as HTTP answers, with the
// headers every page is served with: one place for the station's API and
// the lab's central service.
#pragma once

#include <string>

#include "http.hpp"

namespace tiltbench::daemon::pages {

http::Response document();                      // the one document of every page path
http::Response asset(const std::string& name);  // /assets/{name}; 404 naming it when there is none

}  // namespace tiltbench::daemon::pages
