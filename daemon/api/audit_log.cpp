#include "audit_log.hpp"

#include <spdlog/spdlog.h>

namespace tiltbench::daemon {

void AuditLog::add(db::AuditEntry a) {
    if (a.time_utc.empty()) a.time_utc = db::utc_now();  // when it happened, however late it is written
    std::lock_guard<std::mutex> lock(mu_);
    if (kept_.size() >= kMaxKept) {
        spdlog::error("the audit log keeps {} entries the database refused: '{}' from {} ({}) at {} is not recorded",
                      kept_.size(), a.action, a.client, a.status, a.time_utc);
        return;
    }
    kept_.push_back(std::move(a));
    write_kept_locked();
}

std::size_t AuditLog::write_kept() {
    std::lock_guard<std::mutex> lock(mu_);
    write_kept_locked();
    return kept_.size();
}

std::size_t AuditLog::kept() const {
    std::lock_guard<std::mutex> lock(mu_);
    return kept_.size();
}

// In order: the first refused stops the rest (they wait behind it). An entry
// the store refuses as data (not a storage fault) is logged and dropped: it
// would be refused forever.
void AuditLog::write_kept_locked() {
    while (!kept_.empty()) {
        const auto& a = kept_.front();
        try {
            store_.add_audit(a);
        } catch (const db::StoreError& e) {
            if (!e.is_storage_fault()) {
                spdlog::error("the audit log did not take '{}' from {} ({}): {}", a.action, a.client, a.status, e.what());
                kept_.pop_front();
                continue;
            }
            if (!refusing_)
                spdlog::error("the audit log cannot be written ({}): {} entr{} kept in memory, written once the database "
                              "takes them",
                              e.what(), kept_.size(), kept_.size() == 1 ? "y" : "ies");
            refusing_ = true;
            return;
        }
        kept_.pop_front();
        if (refusing_ && kept_.empty()) spdlog::info("the audit log is written again: every entry kept is recorded");
        if (kept_.empty()) refusing_ = false;
    }
}

}  // namespace tiltbench::daemon
