#include "answers.hpp"

#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon {

using http::error;

http::Response engine_error(const EngineError& e) {
    switch (e.code()) {
        case EngineError::Code::busy: return error(409, "busy", e.what());
        case EngineError::Code::not_found: return error(404, "not_found", e.what());
        case EngineError::Code::not_paused: return error(409, "conflict", e.what());
        case EngineError::Code::bad_request: return error(400, "bad_request", e.what());
        case EngineError::Code::unavailable: return error(503, "storage_unavailable", e.what());
    }
    return error(500, "internal", e.what());
}

// What any handler may throw, as the answer it means.
http::Response answer_for(const std::exception_ptr& ep) {
    try {
        std::rethrow_exception(ep);
    } catch (const EngineError& e) {
        return engine_error(e);
    } catch (const db::NotFound& e) {
        return error(404, "not_found", e.what());
    } catch (const db::StoreError& e) {
        if (e.is_storage_fault()) return error(503, "storage_unavailable", e.what());
        return error(400, "bad_request", e.what());
    } catch (const std::exception& e) {
        return error(500, "internal", e.what());
    } catch (...) {
        return error(500, "internal", "internal error");
    }
}

}  // namespace tiltbench::daemon
