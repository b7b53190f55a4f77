// The message of an event (docs/schema/tiltbench-event.schema.json, version
// kSchemaVersion): one JSON object, the same for every receiver, a function
// of the records as they were at the event's commit (db/events.hpp: its
// watermarks and detail), so a retry, a restart or a second publisher sends
// the same bytes under the same delivery id.
//
//   {"schema": "tiltbench-event", "schema_version": 1, "event": "determination",
//    "delivery_id": "9f…", "seq": 42, "station": "bench-a",
//    "occurred_utc": "2026-12-24T10:00:00.000Z", "data": {…}}
//
// `data` is the event's kind's: a determination (serial, lot, part, kind,
// state, value, u, U, k, rule, its signatures, run and sweeps, the
// certificate's number and URL), a signature, a lot's release, an issued
// certificate, a run's end, a fault.
#pragma once

#include <string>

#include "tiltbench/db/events.hpp"

namespace tiltbench::db {
class Store;
}

namespace tiltbench::publish {

inline constexpr int kSchemaVersion = 1;

// Where the messages say they come from.
struct Site {
    std::string station;   // the station's name
    std::string base_url;  // how a receiver reaches the station's REST API ("http://bench-a:8470"), no trailing /
};

// The event's message as JSON text. Reads the records (in one snapshot);
// a signature or certificate newer than the event is not in it.
std::string compose(db::Store& store, const db::EventRow& event, const Site& site);

}  // namespace tiltbench::publish
