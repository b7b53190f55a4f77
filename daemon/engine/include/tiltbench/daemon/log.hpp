// Structured log fields. Under journald each record carries, besides its
// text, the fields of the log::Scope its thread is in: RUN_ID, DEVICE and
// STATE (`journalctl -u tiltbenchd RUN_ID=12`, `journalctl DEVICE=inclinometer`).
// Elsewhere (a terminal, a file) the records are text as before.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace tiltbench::daemon::log {

struct Fields {
    std::int64_t run_id = 0;  // 0: none
    std::string device;       // "" : none
    std::string state;        // "" : none
};

// The fields of the records this thread logs while the scope lives; a scope
// inside another adds to it (an empty field keeps the outer one).
class Scope {
public:
    explicit Scope(const Fields& f);
    ~Scope();
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;

private:
    Fields saved_;
};

const Fields& current();

// The syslog priority (0 emerg … 7 debug) of an spdlog level (spdlog::level::level_enum as int).
int syslog_priority(int spdlog_level);

// The journal fields of one record ("MESSAGE=...", "PRIORITY=4", ...,
// "RUN_ID=12"): what the journal sink sends, one string per field.
std::vector<std::string> journal_fields(int syslog_priority, std::string_view message, const Fields& f,
                                        std::string_view identifier);

// Make spdlog's default logger send to the journal (sd_journal_sendv) with
// the scope's fields; `identifier` is SYSLOG_IDENTIFIER.
void to_journal(const std::string& identifier);

}  // namespace tiltbench::daemon::log
