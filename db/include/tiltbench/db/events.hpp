// The events the station hands to the factory (schema 13,
// db/migrations/013_events.sql): what happened, in commit order, each with
// its one delivery id; each publisher's place in them and its dead letters.
// The Store keeps them; publish/ composes and sends the messages.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace tiltbench::db {

enum class EventKind { determination, signature, lot_release, certificate, run_end, fault };
inline constexpr EventKind kEventKinds[] = {EventKind::determination, EventKind::signature, EventKind::lot_release,
                                            EventKind::certificate,   EventKind::run_end,   EventKind::fault};
const char* to_string(EventKind k);
std::optional<EventKind> event_kind(std::string_view word);

struct EventRow {
    std::int64_t seq = 0;
    std::string delivery_id;
    EventKind kind = EventKind::determination;
    std::int64_t subject_id = 0;  // determination, signature (signature, lot_release), certificate, run (run_end, fault)
    std::string detail_json;      // a fault's {"state", "reason"}; a run's end {"sweeps": [{id, status, reason, finished_utc, points}]}
    std::int64_t signatures_upto = 0, certificates_upto = 0, determinations_upto = 0;  // the newest at its commit
    std::string occurred_utc;
};

// Events after a publisher's place: how many and since when.
struct EventBacklog {
    std::int64_t events = 0;
    std::optional<std::string> oldest_utc;
};

struct PublishCursor {
    std::int64_t delivered_seq = 0;  // 0: a publisher new to the station
    std::int64_t delivered = 0;      // events its receiver acknowledged, all time
    std::string updated_utc;
};

struct DeadLetter {
    std::string publisher;
    EventRow event;
    int attempts = 0;
    std::string last_error, parked_utc;
    bool retry = false;  // asked to be sent again
};

}  // namespace tiltbench::db
