// The replication outbox (schema 7, db/migrations/007_outbox.sql): turning
// replication on and off, the batches the replicator sends, the lag.
#include <charconv>

#include "statement.hpp"

namespace tiltbench::db {

const std::vector<ReplicatedTable>& replicated_tables() {
    static const std::vector<ReplicatedTable> tables = {
        {"stations", {"id"}, {}},
        {"fixtures", {"id"}, {"zero_offset_deg", "zero_offset_uncertainty_deg", "zero_offset_utc"}},
        {"lots", {"id"}, {}},
        {"devices", {"id"}, {"part_number", "notes"}},
        {"runs", {"id"}, {}},
        {"sweeps", {"id"}, {"status", "reason", "finished_utc"}},
        {"points", {"sweep_id", "seq"}, {}},
        {"fixture_offsets", {"id"}, {}},
        {"estimates", {"sweep_id", "estimator"}, {}},
        {"verdicts", {"sweep_id"}, {}},
        {"audit", {"id"}, {}},
        {"campaigns", {"id"}, {}},
        {"campaign_runs", {"campaign_id", "step"}, {}},
        {"campaign_ends", {"campaign_id"}, {}},
        {"determinations", {"id"}, {}},
        {"signatures", {"id"}, {}},
        {"certificates", {"id"}, {}},
        {"chain", {"seq"}, {}},  // last: a batch sends the rows before their links
    };
    return tables;
}

namespace {

// The statements of one table, made once from its spec (the Store caches
// prepared statements by the address of their text: these live as long as
// the process).
struct TableSql {
    std::string backfill;  // queue every row
    std::string rows;      // the rows the outbox names up to ?1
};

const std::vector<TableSql>& table_sql() {
    static const std::vector<TableSql> all = [] {
        std::vector<TableSql> v;
        for (const auto& t : replicated_tables()) {
            const bool two = t.key.size() == 2;
            const std::string k2 = two ? t.key[1] : "NULL";
            TableSql q;
            q.backfill = "INSERT INTO outbox(tbl, k1, k2) SELECT '" + t.name + "', " + t.key[0] + ", " + k2 + " FROM " + t.name +
                         " ORDER BY " + t.key[0] + (two ? ", " + t.key[1] : "");
            // One row per key however many entries name it, t.* in the schema's column order. The
            // outbox is read from its start (the oldest entries): scan it, look each row up by its key.
            q.rows = "SELECT t.* FROM (SELECT DISTINCT k1, k2 FROM outbox WHERE tbl = '" + t.name +
                     "' AND seq > ?2 AND seq <= ?1) o JOIN " + t.name + " t ON t." + t.key[0] + " = o.k1" +
                     (two ? " AND t." + t.key[1] + " = o.k2" : "");
            v.push_back(std::move(q));
        }
        return v;
    }();
    return all;
}

std::optional<std::string> value_text(sqlite3_stmt* st, int c) {
    switch (sqlite3_column_type(st, c)) {
    case SQLITE_NULL:
        return std::nullopt;
    case SQLITE_INTEGER:
        return std::to_string(sqlite3_column_int64(st, c));
    case SQLITE_FLOAT: {
        // The shortest text that reads back as the same double (exact, unlike SQLite's own %.15g).
        char b[32];
        const auto r = std::to_chars(b, b + sizeof b, sqlite3_column_double(st, c));
        return std::string(b, r.ptr);
    }
    default: {
        const auto* p = sqlite3_column_text(st, c);
        return std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(st, c)));
    }
    }
}

}  // namespace

std::string Store::replication_target() {
    std::string target;
    first("SELECT target FROM replication WHERE enabled = 1", "read the replication target",
          [&](const sql::Row& r) { target = r.text(0); });
    return target;
}

std::string Store::database_id() {
    std::string id;
    first("SELECT database_id FROM replication", "read the database id", [&](const sql::Row& r) { id = r.text(0); });
    return id;
}

std::int64_t Store::set_replication(const std::string& target) {
    std::int64_t queued = 0;
    transaction("turn replication " + std::string(target.empty() ? "off" : "on"), [&] {
        const std::string now = replication_target();  // "" when off
        const bool on = !now.empty();
        if (target.empty()) {
            if (!on) return;
            execute("DELETE FROM outbox", "empty the outbox");
            execute("UPDATE replication SET enabled = 0, target = ''", "turn replication off");
            return;
        }
        if (on && now == target) return;
        execute("DELETE FROM outbox", "empty the outbox");
        for (const auto& q : table_sql()) queued += execute(q.backfill.c_str(), "queue the rows committed before replication");
        execute("UPDATE replication SET enabled = 1, target = ?1", "turn replication on", target);
    });
    return queued;
}

OutboxBatch Store::outbox_batch(std::int64_t max_entries, std::int64_t after_seq) {
    OutboxBatch b;
    read_transaction("read the outbox", [&] {
        // The batch's end, its size and the tables it names, in one pass: only
        // those tables are read (each read scans the batch's entries again).
        std::string named;
        first("SELECT MAX(seq), COUNT(*), ' ' || GROUP_CONCAT(DISTINCT tbl) || ',' FROM "
              "(SELECT seq, tbl FROM outbox WHERE seq > ?2 ORDER BY seq LIMIT ?1)",
              "read the outbox",
              [&](const sql::Row& r) {
                  b.last_seq = r.i64(0);
                  b.entries = r.i64(1);
                  named = r.text(2);
              },
              max_entries, after_seq);
        if (b.entries == 0) return;
        for (auto& c : named)
            if (c == ',') c = ' ';
        const auto& specs = replicated_tables();
        for (std::size_t i = 0; i < specs.size(); ++i) {
            if (named.find(" " + specs[i].name + " ") == std::string::npos) continue;
            auto* st = prepare(table_sql()[i].rows.c_str());
            sql::Reset reset{st};
            sqlite3_bind_int64(st, 1, b.last_seq);
            sqlite3_bind_int64(st, 2, after_seq);
            OutboxBatch::Table t;
            t.spec = &specs[i];
            const int n = sqlite3_column_count(st);
            for (int c = 0; c < n; ++c) {
                t.columns.emplace_back(sqlite3_column_name(st, c));
                const char* decl = sqlite3_column_decltype(st, c);
                const std::string type = decl ? decl : "";
                t.types.push_back(type == "INTEGER" ? OutboxBatch::ColumnType::integer
                                  : type == "REAL"  ? OutboxBatch::ColumnType::real
                                                    : OutboxBatch::ColumnType::text);
            }
            for (int rc; (rc = sqlite3_step(st)) != SQLITE_DONE;) {
                if (rc != SQLITE_ROW) fail("read the " + specs[i].name + " rows the outbox names", rc);
                auto& row = t.rows.emplace_back();
                row.reserve(static_cast<std::size_t>(n));
                for (int c = 0; c < n; ++c) row.push_back(value_text(st, c));
            }
            if (!t.rows.empty()) b.tables.push_back(std::move(t));
        }
    });
    return b;
}

void Store::outbox_sent(std::int64_t last_seq) {
    execute("DELETE FROM outbox WHERE seq <= ?1", "delete the sent outbox entries", last_seq);
}

OutboxLag Store::outbox_lag() {
    OutboxLag lag;
    // Entries are only ever deleted from the oldest on, so their seqs are
    // contiguous and the count is the span: two lookups at the ends of the
    // table, not a scan (MIN and MAX in one SELECT scan it: SQLite's min/max
    // optimisation takes a query of one of them alone; a backlog of 2 M
    // entries read so twice a batch held the drain to a tenth).
    first("SELECT COALESCE((SELECT MAX(seq) FROM outbox) - (SELECT MIN(seq) FROM outbox) + 1, 0), "
          "(SELECT queued_s FROM outbox ORDER BY seq LIMIT 1)",
          "read the replication lag", [&](const sql::Row& r) {
              lag.rows = r.i64(0);
              lag.oldest_queued_s = r.opt_real(1);
          });
    return lag;
}

}  // namespace tiltbench::db
