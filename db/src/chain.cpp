// The tamper-evident trail (schema 11, db/migrations/011_chain.sql; its
// form in tiltbench/db/chain.hpp): the rows pending sealed into the hash
// chain, and its verification.
#include <sodium.h>

#include <charconv>
#include <stdexcept>

#include "statement.hpp"
#include "tiltbench/db/chain.hpp"

namespace tiltbench::db {

namespace chain {

void append_null(std::string& out) { out += "n\n"; }
void append_integer(std::string& out, std::int64_t v) { out += "i" + std::to_string(v) + "\n"; }
void append_real(std::string& out, double v) {
    char b[32];
    const auto r = std::to_chars(b, b + sizeof b, v);
    out += "r";
    out.append(b, r.ptr);
    out += "\n";
}
void append_text(std::string& out, std::string_view v, bool blob) {
    out += (blob ? "b" : "t") + std::to_string(v.size()) + ":";
    out.append(v);
    out += "\n";
}

std::string sha256_hex(std::string_view s) {
    static const int ready = sodium_init();
    if (ready < 0) throw StoreError("libsodium could not start (sodium_init)");
    unsigned char h[crypto_hash_sha256_BYTES];
    crypto_hash_sha256(h, reinterpret_cast<const unsigned char*>(s.data()), s.size());
    char out[2 * crypto_hash_sha256_BYTES + 1];
    sodium_bin2hex(out, sizeof out, h, sizeof h);
    return out;
}

std::string link(const std::string& prev, const std::string& tbl, std::int64_t k1, const std::string& k2, const std::string& row) {
    return sha256_hex(prev + "\n" + tbl + "\n" + std::to_string(k1) + "\n" + k2 + "\n" + row);
}

std::string genesis(const std::string& database_id) { return sha256_hex("tiltbench chain " + database_id); }

}  // namespace chain

namespace {

using chain::sha256_hex;

// A value of the statement's column c in canonical form (chain.hpp).
void canonical(std::string& out, sqlite3_stmt* st, int c) {
    switch (sqlite3_column_type(st, c)) {
        case SQLITE_NULL: chain::append_null(out); break;
        case SQLITE_INTEGER: chain::append_integer(out, sqlite3_column_int64(st, c)); break;
        case SQLITE_FLOAT: chain::append_real(out, sqlite3_column_double(st, c)); break;
        default: {
            const bool blob = sqlite3_column_type(st, c) == SQLITE_BLOB;
            const auto* p = blob ? sqlite3_column_blob(st, c) : static_cast<const void*>(sqlite3_column_text(st, c));
            chain::append_text(out, std::string_view(static_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(st, c))),
                               blob);
        }
    }
}

std::string row_sha256(sqlite3_stmt* st, int columns) {
    std::string bytes;
    for (int c = 0; c < columns; ++c) canonical(bytes, st, c);
    return sha256_hex(bytes);
}

// A key column's value as the chain keeps it (k2: NULL, an integer or a text).
struct KeyPart {
    int type = SQLITE_NULL;
    std::int64_t i = 0;
    std::string t;
    static KeyPart of(sqlite3_stmt* st, int c) {
        KeyPart k;
        k.type = sqlite3_column_type(st, c);
        if (k.type == SQLITE_INTEGER) k.i = sqlite3_column_int64(st, c);
        else if (k.type != SQLITE_NULL) k.t = reinterpret_cast<const char*>(sqlite3_column_text(st, c));
        return k;
    }
    std::string text() const { return type == SQLITE_NULL ? "" : type == SQLITE_INTEGER ? std::to_string(i) : t; }
    void bind(sqlite3_stmt* st, int at) const {
        if (type == SQLITE_NULL) sqlite3_bind_null(st, at);
        else if (type == SQLITE_INTEGER) sqlite3_bind_int64(st, at, i);
        else sqlite3_bind_text(st, at, t.data(), static_cast<int>(t.size()), SQLITE_TRANSIENT);
    }
    // SQLite's order of one column's values: NULL, numbers, text (BINARY).
    int compare(const KeyPart& o) const {
        const auto rank = [](int ty) { return ty == SQLITE_NULL ? 0 : ty == SQLITE_INTEGER || ty == SQLITE_FLOAT ? 1 : 2; };
        if (rank(type) != rank(o.type)) return rank(type) < rank(o.type) ? -1 : 1;
        if (rank(type) == 1) return i < o.i ? -1 : i > o.i ? 1 : 0;
        return t.compare(o.t) < 0 ? -1 : t.compare(o.t) > 0 ? 1 : 0;
    }
};

// The statements of one chained table, made once (cached by their text's address).
struct ChainSql {
    std::string name;
    std::string row;   // the row by its key (?1, ?2)
    std::string all;   // every row in key order
    bool two = false;
};

const std::vector<ChainSql>& chain_sql() {
    static const std::vector<ChainSql> all = [] {
        std::vector<ChainSql> v;
        for (const auto& t : replicated_tables()) {
            if (t.name == "chain") continue;
            ChainSql q;
            q.name = t.name;
            q.two = t.key.size() == 2;
            q.row = "SELECT * FROM " + t.name + " WHERE " + t.key[0] + " = ?1" + (q.two ? " AND " + t.key[1] + " = ?2" : "");
            q.all = "SELECT " + t.key[0] + ", " + (q.two ? t.key[1] : "NULL") + ", * FROM " + t.name + " ORDER BY " + t.key[0] +
                    (q.two ? ", " + t.key[1] : "");
            v.push_back(std::move(q));
        }
        return v;
    }();
    return all;
}

const ChainSql* chain_sql_of(const std::string& table) {
    for (const auto& q : chain_sql())
        if (q.name == table) return &q;
    return nullptr;
}

std::string link_of(const std::string& prev, const std::string& tbl, std::int64_t k1, const KeyPart& k2, const std::string& row) {
    return chain::link(prev, tbl, k1, k2.text(), row);
}

std::string key_text(std::int64_t k1, const KeyPart& k2) {
    return k2.type == SQLITE_NULL ? std::to_string(k1) : "(" + std::to_string(k1) + ", " + k2.text() + ")";
}

}  // namespace

std::string Store::chain_genesis() { return chain::genesis(database_id()); }

void Store::seal_chain() {
    if (!chained_ || sealing_) return;
    sealing_ = true;
    struct Reset {
        bool& f;
        ~Reset() { f = false; }
    } reset{sealing_};
    std::string prev;
    first("SELECT link_sha256 FROM chain ORDER BY seq DESC LIMIT 1", "read the chain's last link",
          [&](const sql::Row& c) { prev = c.text(0); });
    if (prev.empty()) prev = chain_genesis();
    std::int64_t last = 0;
    auto* pending = prepare("SELECT seq, tbl, k1, k2 FROM chain_pending ORDER BY seq");
    sql::Reset rp{pending};
    for (int rc; (rc = sqlite3_step(pending)) != SQLITE_DONE;) {
        if (rc != SQLITE_ROW) fail("read the rows to chain", rc);
        last = sqlite3_column_int64(pending, 0);
        const std::string tbl = reinterpret_cast<const char*>(sqlite3_column_text(pending, 1));
        const std::int64_t k1 = sqlite3_column_int64(pending, 2);
        const auto k2 = KeyPart::of(pending, 3);
        const auto* q = chain_sql_of(tbl);
        if (!q) continue;
        auto* row = prepare(q->row.c_str());
        sql::Reset rr{row};
        sqlite3_bind_int64(row, 1, k1);
        if (q->two) k2.bind(row, 2);
        const int got = sqlite3_step(row);
        if (got == SQLITE_DONE) continue;  // gone in the same transaction: nothing to chain
        if (got != SQLITE_ROW) fail("read " + tbl + " row " + key_text(k1, k2) + " to chain it", got);
        const int columns = sqlite3_column_count(row);
        const auto row_hash = row_sha256(row, columns);
        const auto link = link_of(prev, tbl, k1, k2, row_hash);
        auto* ins = prepare("INSERT INTO chain(tbl, k1, k2, columns, row_sha256, link_sha256) VALUES (?1, ?2, ?3, ?4, ?5, ?6)");
        sql::Reset ri{ins};
        sql::bind(ins, 1, tbl);
        sqlite3_bind_int64(ins, 2, k1);
        k2.bind(ins, 3);
        sqlite3_bind_int(ins, 4, columns);
        sql::bind(ins, 5, row_hash);
        sql::bind(ins, 6, link);
        if (const int rc2 = sqlite3_step(ins); rc2 != SQLITE_DONE) fail("chain " + tbl + " row " + key_text(k1, k2), rc2);
        prev = link;
    }
    if (last) execute("DELETE FROM chain_pending WHERE seq <= ?1", "clear the rows chained", last);
}

void Store::seal_after_autocommit() {
    if (!chained_ || sealing_ || in_transaction()) return;
    bool any = false;
    first("SELECT 1 FROM chain_pending LIMIT 1", "look for rows to chain", [&](const sql::Row&) { any = true; });
    if (any) transaction("chain the rows written", [] {});  // the commit seals them
}

ChainReport Store::verify_chain() {
    ChainReport out;
    read_transaction("verify the chain", [&] {
        // 1. The links, in the order written.
        std::string prev = chain_genesis();
        each("SELECT seq, tbl, k1, k2, row_sha256, link_sha256 FROM chain ORDER BY seq", "walk the chain",
             [&](const sql::Row& c) {
                 ++out.links;
                 if (!out.intact()) return;
                 auto* st = c.stmt();
                 const auto k2 = KeyPart::of(st, 3);
                 const auto want = link_of(prev, c.text(1), c.i64(2), k2, c.text(4));
                 if (want != c.text(5)) {
                     out.table = c.text(1);
                     out.key = key_text(c.i64(2), k2);
                     out.seq = c.i64(0);
                     out.problem = "link " + std::to_string(c.i64(0)) + " does not follow from the one before it (the chain itself was changed)";
                 }
                 prev = c.text(5);
             });
        first("SELECT COUNT(*) FROM chain_pending", "count the rows not chained yet", [&](const sql::Row& c) { out.pending = c.i64(0); });
        if (!out.intact()) return;
        // 2. Each row against its latest link, table by table, both in key order.
        for (const auto& q : chain_sql()) {
            verify_table(q.name, q.all, out);
            if (!out.intact()) return;
        }
    });
    return out;
}

void Store::verify_table(const std::string& table, const std::string& all_sql, ChainReport& out) {
    auto* links = prepare("SELECT k1, k2, columns, row_sha256, seq FROM chain WHERE tbl = ?1 ORDER BY k1, k2, seq");
    sql::Reset rl{links};
    sql::bind(links, 1, table);
    auto* rows = prepare(all_sql.c_str());
    sql::Reset rr{rows};
    auto* pend = prepare("SELECT 1 FROM chain_pending WHERE tbl = ?1 AND k1 = ?2 AND k2 IS ?3");
    const auto step = [&](sqlite3_stmt* st, const char* what) {
        const int rc = sqlite3_step(st);
        if (rc != SQLITE_ROW && rc != SQLITE_DONE) fail(std::string("verify the chain: read ") + what + " of " + table, rc);
        return rc == SQLITE_ROW;
    };
    // The latest link of the next key (links come key by key, oldest first).
    bool have_link = step(links, "the links");
    struct Latest {
        std::int64_t k1 = 0;
        KeyPart k2;
        int columns = 0;
        std::string sha;
        std::int64_t seq = 0;
    };
    const auto next_link = [&]() -> std::optional<Latest> {
        if (!have_link) return std::nullopt;
        Latest l;
        for (;;) {
            l = {sqlite3_column_int64(links, 0), KeyPart::of(links, 1), sqlite3_column_int(links, 2),
                 reinterpret_cast<const char*>(sqlite3_column_text(links, 3)), sqlite3_column_int64(links, 4)};
            have_link = step(links, "the links");
            if (!have_link || sqlite3_column_int64(links, 0) != l.k1 || KeyPart::of(links, 1).compare(l.k2) != 0) return l;
        }
    };
    const auto found = [&](const std::string& key, std::int64_t seq, std::string problem) {
        out.table = table;
        out.key = key;
        out.seq = seq;
        out.problem = std::move(problem);
    };
    auto link = next_link();
    bool have_row = step(rows, "the rows");
    while (link || have_row) {
        int order = 0;  // <0: the link's key first (its row is gone); >0: the row's first (in no link)
        if (!link) order = 1;
        else if (!have_row) order = -1;
        else {
            const std::int64_t rk1 = sqlite3_column_int64(rows, 0);
            order = link->k1 != rk1 ? (link->k1 < rk1 ? -1 : 1) : link->k2.compare(KeyPart::of(rows, 1));
        }
        if (order < 0) {
            return found(key_text(link->k1, link->k2), link->seq, "the row is gone (deleted after it was chained, link " +
                                                                      std::to_string(link->seq) + ")");
        }
        const std::int64_t rk1 = sqlite3_column_int64(rows, 0);
        const auto rk2 = KeyPart::of(rows, 1);
        if (order > 0) {
            sql::Reset rp{pend};
            sql::bind(pend, 1, table);
            sqlite3_bind_int64(pend, 2, rk1);
            rk2.bind(pend, 3);
            if (sqlite3_step(pend) != SQLITE_ROW)
                return found(key_text(rk1, rk2), 0, "the row is in no link of the chain (written with the chain's triggers off)");
        } else {
            ++out.rows;
            // Its first `columns` columns, after the two key columns the query puts first.
            std::string bytes;
            for (int c = 0; c < link->columns; ++c) canonical(bytes, rows, 2 + c);
            if (sha256_hex(bytes) != link->sha)
                return found(key_text(rk1, rk2), link->seq, "its bytes no longer hash as chained at link " + std::to_string(link->seq) +
                                                                " (changed after it was written)");
            link = next_link();
        }
        have_row = step(rows, "the rows");
    }
}

}  // namespace tiltbench::db
