#include "tiltbench/daemon/log.hpp"

#include <spdlog/sinks/base_sink.h>
#include <spdlog/spdlog.h>
#include <sys/uio.h>
#include <systemd/sd-journal.h>

#include <cstdio>
#include <mutex>

namespace tiltbench::daemon::log {
namespace {

thread_local Fields g_fields;

class JournalSink final : public spdlog::sinks::base_sink<std::mutex> {
public:
    explicit JournalSink(std::string identifier) : identifier_(std::move(identifier)) {}

protected:
    void sink_it_(const spdlog::details::log_msg& m) override {
        const auto fields = journal_fields(syslog_priority(static_cast<int>(m.level)), std::string_view(m.payload.data(), m.payload.size()),
                                           g_fields, identifier_);
        std::vector<iovec> iov;
        iov.reserve(fields.size());
        for (const auto& f : fields) iov.push_back({const_cast<char*>(f.data()), f.size()});
        // No journal to take it (journald stopped, a bare container): stderr, as journald's stream reads it.
        if (sd_journal_sendv(iov.data(), static_cast<int>(iov.size())) < 0)
            std::fprintf(stderr, "<%d>%.*s\n", syslog_priority(static_cast<int>(m.level)), static_cast<int>(m.payload.size()), m.payload.data());
    }
    void flush_() override {}

private:
    std::string identifier_;
};

}  // namespace

int syslog_priority(int spdlog_level) {
    switch (static_cast<spdlog::level::level_enum>(spdlog_level)) {
        case spdlog::level::trace:
        case spdlog::level::debug: return 7;
        case spdlog::level::warn: return 4;
        case spdlog::level::err: return 3;
        case spdlog::level::critical: return 2;
        default: return 6;  // info, off
    }
}

Scope::Scope(const Fields& f) : saved_(g_fields) {
    if (f.run_id) g_fields.run_id = f.run_id;
    if (!f.device.empty()) g_fields.device = f.device;
    if (!f.state.empty()) g_fields.state = f.state;
}

Scope::~Scope() { g_fields = saved_; }

const Fields& current() { return g_fields; }

std::vector<std::string> journal_fields(int syslog_priority, std::string_view message, const Fields& f,
                                        std::string_view identifier) {
    std::vector<std::string> out;
    out.push_back("MESSAGE=" + std::string(message));
    out.push_back("PRIORITY=" + std::to_string(syslog_priority));
    out.push_back("SYSLOG_IDENTIFIER=" + std::string(identifier));
    if (f.run_id) out.push_back("RUN_ID=" + std::to_string(f.run_id));
    if (!f.device.empty()) out.push_back("DEVICE=" + f.device);
    if (!f.state.empty()) out.push_back("STATE=" + f.state);
    return out;
}

void to_journal(const std::string& identifier) {
    auto logger = std::make_shared<spdlog::logger>(identifier, std::make_shared<JournalSink>(identifier));
    spdlog::set_default_logger(std::move(logger));
}

}  // namespace tiltbench::daemon::log
