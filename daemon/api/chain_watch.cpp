// The chain's daily walk (chain_watch.hpp).
#include "chain_watch.hpp"

#include "mappers.hpp"
#include "tiltbench/daemon/analysis.hpp"  // json_text

#include <spdlog/spdlog.h>

#include <nlohmann/json.hpp>

namespace tiltbench::daemon {

ChainWatch::ChainWatch(std::string path, std::chrono::seconds every)
    : path_(std::move(path)), every_(every), thread_([this] { run(); }) {}

ChainWatch::~ChainWatch() {
    {
        core::Lock lock(mu_);
        stop_ = true;
    }
    wake_.notify_all();
    thread_.join();
}

std::string ChainWatch::status_text() const {
    core::Lock lock(mu_);
    return status_text_;
}

void ChainWatch::run() {
    for (;;) {
        Status s;
        const auto t0 = std::chrono::steady_clock::now();
        try {
            db::OpenOptions o;
            o.read_only = true;
            o.check = false;
            auto store = db::Store::open(path_, o);
            if (store.schema_version() < 11) s.error = "schema " + std::to_string(store.schema_version()) + " has no chain";
            else s.last = store.verify_chain();
        } catch (const std::exception& e) {
            s.error = e.what();
        }
        s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        s.checked_utc = db::utc_now();
        if (s.last && !s.last->intact())
            spdlog::error("the records' hash chain is broken at table {}, row {}: {}", s.last->table, s.last->key, s.last->problem);
        else if (!s.error.empty())
            spdlog::warn("the records' hash chain could not be verified: {}", s.error);
        auto text = json_text(chain_status_json(s));
        core::Lock lock(mu_);
        status_text_ = std::move(text);
        if (wake_.wait_for(mu_, every_, [this]() TB_REQUIRES(mu_) { return stop_; })) return;
    }
}

nlohmann::json chain_status_json(const ChainWatch::Status& s) {
    using nlohmann::json;
    if (s.checked_utc.empty()) return nullptr;
    json out = {{"checked_utc", s.checked_utc}, {"seconds", s.seconds}, {"error", s.error.empty() ? json(nullptr) : json(s.error)}};
    out["intact"] = nullptr;
    if (s.last) out.update(mappers::chain_report(*s.last));
    return out;
}

}  // namespace tiltbench::daemon
