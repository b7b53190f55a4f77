// The records' hash chain verified by the service (issue 31): at start and
// then daily, on a read-only connection of its own, in a thread of its own
// (a million points take a few seconds; nothing waits on it). /health shows
// the last result: when, intact or the first break, links and rows.
#pragma once

#include <chrono>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <thread>

#include "tiltbench/core/mutex.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon {

class ChainWatch {
public:
    struct Status {
        std::optional<db::ChainReport> last;  // none before the first walk ends
        std::string checked_utc, error;       // error: the walk could not run (the file, a schema before 11)
        double seconds = 0;
    };
    ChainWatch(std::string database_path, std::chrono::seconds every = std::chrono::hours(24));
    ~ChainWatch();
    ChainWatch(const ChainWatch&) = delete;
    ChainWatch& operator=(const ChainWatch&) = delete;
    // The last walk's Status as chain_status_json writes it, as text (what /health shows).
    std::string status_text() const;

private:
    void run();
    const std::string path_;
    const std::chrono::seconds every_;
    mutable core::Mutex mu_;
    core::Condition wake_;
    bool stop_ TB_GUARDED_BY(mu_) = false;
    std::string status_text_ TB_GUARDED_BY(mu_) = "null";
    std::thread thread_;  // last: started once the rest is made
};

// As /health shows it: null before the first walk ends.
nlohmann::json chain_status_json(const ChainWatch::Status& s);

}  // namespace tiltbench::daemon
