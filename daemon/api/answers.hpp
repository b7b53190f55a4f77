// What the station's handlers throw, as the HTTP answer it means: an
// engine's refusal (busy 409, not found 404, bad request 400, storage 503),
// a record not there (404), the store's faults (503) and refusals (400).
#pragma once

#include <exception>

#include "http.hpp"

namespace tiltbench::daemon {

class EngineError;

http::Response engine_error(const EngineError& e);
http::Response answer_for(const std::exception_ptr& ep);

}  // namespace tiltbench::daemon
