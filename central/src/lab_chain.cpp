// The stations' hash chains as the lab database holds them (Lab::verify_chains):
// the same walk as the station's own (db/src/chain.cpp), over PostgreSQL's
// copy, in pages (a lab holds millions of points), with the values read
// back to the canonical form of tiltbench/db/chain.hpp.
#include <charconv>
#include <cstdlib>
#include <functional>
#include <limits>

#include "tiltbench/central/lab.hpp"
#include "tiltbench/db/chain.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::central {

namespace {

constexpr std::size_t kPage = 5000;
using Values = std::vector<std::optional<std::string>>;

std::int64_t i64_of(const std::optional<std::string>& s) {
    std::int64_t x = 0;
    if (s) std::from_chars(s->data(), s->data() + s->size(), x);
    return x;
}

// A query read page by page, each page after the last one's key (keyset):
// `sql` takes `fixed` then the key's parameters; `key_of` makes those of a row.
class Pager {
public:
    Pager(Connection& pg, std::string what, std::string sql, Params fixed, Params first_key, std::function<Params(const Values&)> key_of)
        : pg_(pg), what_(std::move(what)), sql_(std::move(sql)), fixed_(std::move(fixed)), key_(std::move(first_key)),
          key_of_(std::move(key_of)) {}
    // The next row (a copy), or none at the end.
    std::optional<Values> next() {
        if (at_ == rows_.size()) {
            if (done_) return std::nullopt;
            Params p = fixed_;
            p.insert(p.end(), key_.begin(), key_.end());
            rows_ = pg_.prepared(what_, sql_, p).rows;
            at_ = 0;
            done_ = rows_.size() < kPage;
            if (rows_.empty()) return std::nullopt;
            key_ = key_of_(rows_.back());
        }
        return rows_[at_++];
    }

private:
    Connection& pg_;
    std::string what_, sql_;
    Params fixed_, key_;
    std::function<Params(const Values&)> key_of_;
    std::vector<Values> rows_;
    std::size_t at_ = 0;
    bool done_ = false;
};

struct Column {
    std::string name, type;
};

// The station's columns of a table in the station's order: the lab table's
// without its own (station first, lab_id), as the replication test checks.
std::vector<Column> station_columns(Connection& pg, const std::string& table) {
    std::vector<Column> out;
    for (const auto& r : pg.prepared("read the columns of " + table,
                                     "SELECT column_name, data_type FROM information_schema.columns WHERE table_name = $1 "
                                     "AND column_name NOT IN ('station', 'lab_id') ORDER BY ordinal_position",
                                     {table})
                             .rows)
        out.push_back({r.at(0).value_or(""), r.at(1).value_or("")});
    return out;
}

void canonical(std::string& out, const std::string& type, const std::optional<std::string>& v) {
    if (!v) db::chain::append_null(out);
    else if (type == "bigint" || type == "integer") db::chain::append_integer(out, i64_of(v));
    else if (type == "double precision") db::chain::append_real(out, std::strtod(v->c_str(), nullptr));
    else db::chain::append_text(out, *v);
}

int compare_key(std::int64_t a1, const std::string& a2, std::int64_t b1, const std::string& b2) {
    if (a1 != b1) return a1 < b1 ? -1 : 1;
    const int c = a2.compare(b2);  // byte order, as COLLATE "C"
    return c < 0 ? -1 : c > 0 ? 1 : 0;
}

std::string key_text(std::int64_t k1, const std::string& k2, bool two) {
    return two ? "(" + std::to_string(k1) + ", " + k2 + ")" : std::to_string(k1);
}

const std::string kMinKey = std::to_string(std::numeric_limits<std::int64_t>::min());

}  // namespace

std::vector<Lab::StationChain> Lab::verify_chains() {
    std::vector<StationChain> out;
    const auto stations = pg_.query("list the stations' databases", "SELECT station, database_id FROM station_databases ORDER BY station");
    for (const auto& s : stations.rows) {
        StationChain c;
        c.station = s.at(0).value_or("");
        c.report = verify_chain(c.station, s.at(1).value_or(""));
        out.push_back(std::move(c));
    }
    return out;
}

db::ChainReport Lab::verify_chain(const std::string& station, const std::string& database_id) {
    db::ChainReport out;
    // 1. The links, in the order the station wrote them.
    std::string prev = db::chain::genesis(database_id);
    Pager links(pg_, "walk the chain of station " + station,
                "SELECT seq, tbl, k1, COALESCE(k2, ''), row_sha256, link_sha256 FROM chain WHERE station = $1 AND seq > $2::bigint "
                "ORDER BY seq LIMIT " + std::to_string(kPage),
                {station}, {"0"}, [](const Values& r) { return Params{r.at(0)}; });
    while (const auto r = links.next()) {
        ++out.links;
        const auto& row = *r;
        if (db::chain::link(prev, row[1].value_or(""), i64_of(row[2]), row[3].value_or(""), row[4].value_or("")) != row[5]) {
            out.table = row[1].value_or("");
            out.key = key_text(i64_of(row[2]), row[3].value_or(""), !row[3].value_or("").empty());
            out.seq = i64_of(row[0]);
            out.problem = "link " + std::to_string(out.seq) + " does not follow from the one before it (the chain itself was changed)";
            return out;
        }
        prev = row[5].value_or("");
    }
    // 2. Each row against its latest link, table by table.
    for (const auto& t : db::replicated_tables()) {
        if (t.name == "chain") continue;
        verify_table(station, t.name, t.key, out);
        if (!out.intact()) return out;
    }
    return out;
}

void Lab::verify_table(const std::string& station, const std::string& table, const std::vector<std::string>& key,
                       db::ChainReport& out) {
    const bool two = key.size() == 2;
    const auto columns = station_columns(pg_, table);
    std::string list;
    for (const auto& c : columns) list += ", \"" + c.name + "\"";
    const std::string k2 = two ? "COALESCE(\"" + key[1] + "\"::text, '')" : "''";
    Pager links(pg_, "read the links of " + table + " of station " + station,
                "SELECT k1, COALESCE(k2, ''), seq, columns, row_sha256 FROM chain WHERE station = $1 AND tbl = $2 AND "
                "(k1, COALESCE(k2, '') COLLATE \"C\", seq) > ($3::bigint, $4 COLLATE \"C\", $5::bigint) "
                "ORDER BY k1, COALESCE(k2, '') COLLATE \"C\", seq LIMIT " + std::to_string(kPage),
                {station, table}, {kMinKey, "", kMinKey}, [](const Values& r) { return Params{r.at(0), r.at(1), r.at(2)}; });
    Pager rows(pg_, "read " + table + " of station " + station,
               "SELECT \"" + key[0] + "\", " + k2 + list + " FROM " + table + " WHERE station = $1 AND (\"" + key[0] + "\", " + k2 +
                   " COLLATE \"C\") > ($2::bigint, $3 COLLATE \"C\") ORDER BY \"" + key[0] + "\", " + k2 + " COLLATE \"C\" LIMIT " +
                   std::to_string(kPage),
               {station}, {kMinKey, ""}, [](const Values& r) { return Params{r.at(0), r.at(1)}; });
    // The latest link of each key: links come key by key, oldest first.
    auto pending = links.next();
    const auto next_latest = [&]() -> std::optional<Values> {
        if (!pending) return std::nullopt;
        Values latest = *pending;
        for (;;) {
            pending = links.next();
            if (!pending || compare_key(i64_of((*pending)[0]), (*pending)[1].value_or(""), i64_of(latest[0]), latest[1].value_or("")) != 0)
                return latest;
            latest = *pending;
        }
    };
    const auto found = [&](const std::string& k, std::int64_t seq, std::string problem) {
        out.table = table;
        out.key = k;
        out.seq = seq;
        out.problem = std::move(problem);
    };
    auto link = next_latest();
    auto row = rows.next();
    while (link || row) {
        int order = !link ? 1 : !row ? -1
                                      : compare_key(i64_of((*link)[0]), (*link)[1].value_or(""), i64_of((*row)[0]), (*row)[1].value_or(""));
        if (order < 0)
            return found(key_text(i64_of((*link)[0]), (*link)[1].value_or(""), two), i64_of((*link)[2]),
                         "the row is gone from the lab database (link " + std::to_string(i64_of((*link)[2])) + ")");
        const auto k = key_text(i64_of((*row)[0]), (*row)[1].value_or(""), two);
        if (order > 0)  // not chained yet at the station when it was sent, or slipped in
            return found(k, 0, "the row is in no link of the station's chain in the lab database");
        ++out.rows;
        const auto n = static_cast<std::size_t>(i64_of((*link)[3]));
        std::string bytes;
        for (std::size_t c = 0; c < n && c < columns.size(); ++c) canonical(bytes, columns[c].type, (*row)[2 + c]);
        if (n > columns.size() || db::chain::sha256_hex(bytes) != (*link)[4])
            return found(k, i64_of((*link)[2]), "its bytes no longer hash as chained at link " + std::to_string(i64_of((*link)[2])) +
                                                   " (changed after it was written)");
        link = next_latest();
        row = rows.next();
    }
}

}  // namespace tiltbench::central
