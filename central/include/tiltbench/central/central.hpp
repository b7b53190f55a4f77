// The lab database on PostgreSQL: its schema (central/migrations/NNN_*.sql,
// versioned like the stations' SQLite ones), and what a station's
// replicator writes to it. See replicator.hpp for the thread that sends.
#pragma once

#include <cstdint>
#include <string>

#include "tiltbench/central/pg.hpp"

namespace tiltbench::db {
struct OutboxBatch;
}

namespace tiltbench::central {

inline constexpr int kLatestCentralSchema = 11;

// Brings the lab database's schema up to kLatestCentralSchema (each
// migration in its own transaction, under an advisory lock: stations that
// start together migrate it once); the version it is at. A database newer
// than this software is refused (PgError naming both versions).
int migrate(Connection& pg);
int schema_version(Connection& pg);  // 0: no tiltbench schema yet

// A station's name is its key in the lab database: the first database file
// to send under a name owns it. Another one (a second station left on the
// default name, a copied config) is refused with an error naming both,
// instead of its runs being taken for the first one's.
void claim_station(Connection& pg, const std::string& station, const std::string& database_id);

// One batch in one transaction: every row under (station, its key), a row
// already there kept (ON CONFLICT DO NOTHING), a changing one (a sweep's
// status) set to the station's. Sending a batch twice leaves the database
// as sending it once did. Throws PgError; nothing of the batch is kept then.
void apply(Connection& pg, const std::string& station, const db::OutboxBatch& batch);

}  // namespace tiltbench::central
