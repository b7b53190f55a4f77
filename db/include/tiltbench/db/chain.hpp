// The hash chain's form (schema 11, db/migrations/011_chain.sql), once, for
// the station's SQLite (db/src/chain.cpp) and the lab's PostgreSQL copy of it
// (central/src/lab_chain.cpp): both hash the same values to the same links.
//
//   row_sha256  = SHA-256 of the row's canonical bytes (its first `columns`
//                 columns in schema order, each appended below, then "\n")
//   link_sha256 = SHA-256(prev_link "\n" tbl "\n" k1 "\n" k2 "\n" row_sha256)
//   the first link's prev_link = SHA-256("tiltbench chain " database_id)
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace tiltbench::db {

// What a walk of the chain found (Store::verify_chain, central::Lab::verify_chains).
struct ChainReport {
    std::int64_t links = 0, rows = 0, pending = 0;  // walked; rows checked; rows written but not chained yet
    std::string table, key;  // the first break: its table and row key ("7", "(3, 17)")
    std::int64_t seq = 0;    // its link (0: none)
    std::string problem;     // '' : intact
    bool intact() const { return problem.empty(); }
};

}  // namespace tiltbench::db

namespace tiltbench::db::chain {

void append_null(std::string& out);                  // "n"
void append_integer(std::string& out, std::int64_t v);  // "i" and its decimal
void append_real(std::string& out, double v);        // "r" and its shortest exact decimal (std::to_chars)
void append_text(std::string& out, std::string_view v, bool blob = false);  // "t" (or "b"), its length, ":", the bytes

std::string sha256_hex(std::string_view bytes);
// k2: "" when the table has one key column, else its value as text (an integer's decimal).
std::string link(const std::string& prev, const std::string& tbl, std::int64_t k1, const std::string& k2,
                 const std::string& row_sha256);
std::string genesis(const std::string& database_id);

}  // namespace tiltbench::db::chain
