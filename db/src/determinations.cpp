// Determinations (schema 8, db/migrations/008_determinations.sql): writing
// one, and reading them back by id, device and run.
#include <sqlite3.h>

#include <cmath>
#include <sstream>

#include "statement.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::db {

namespace {

template <class E, std::size_t N>
const char* name_of(E v, const std::pair<E, const char*> (&names)[N]) {
    for (const auto& [e, n] : names)
        if (e == v) return n;
    return "?";
}
template <class E, std::size_t N>
std::optional<E> parse_name(std::string_view t, const std::pair<E, const char*> (&names)[N]) {
    for (const auto& [e, n] : names)
        if (t == n) return e;
    return std::nullopt;
}

const std::pair<DeterminationKind, const char*> kKinds[] = {
    {DeterminationKind::single, "single"}, {DeterminationKind::reversal, "reversal"}, {DeterminationKind::two_axis, "two_axis"}};
const std::pair<DeterminationState, const char*> kStates[] = {{DeterminationState::pass, "pass"},
                                                             {DeterminationState::fail, "fail"},
                                                             {DeterminationState::no_verdict, "no_verdict"},
                                                             {DeterminationState::pending, "pending"},
                                                             {DeterminationState::review, "review"}};
const std::pair<Quantity, const char*> kQuantities[] = {
    {Quantity::E, "E"}, {Quantity::E_y, "E_y"}, {Quantity::magnitude, "magnitude"}, {Quantity::max_component, "max_component"}};

std::string ids_text(const std::vector<std::int64_t>& ids) {
    std::string out;
    for (auto id : ids) out += (out.empty() ? "" : " ") + std::to_string(id);
    return out;
}


void check_number(const char* what, const std::optional<double>& v) {
    if (v && !std::isfinite(*v)) throw StoreError(std::string("determination ") + what + " is not a finite number");
}

}  // namespace

std::vector<std::int64_t> ids_of(const std::string& text) {
    std::vector<std::int64_t> out;
    std::istringstream in(text);
    for (long long v; in >> v;) out.push_back(v);
    return out;
}

const char* to_string(DeterminationKind k) { return name_of(k, kKinds); }
const char* to_string(DeterminationState s) { return name_of(s, kStates); }
const char* to_string(Quantity q) { return name_of(q, kQuantities); }
std::optional<DeterminationKind> determination_kind(std::string_view t) { return parse_name(t, kKinds); }
std::optional<DeterminationState> determination_state(std::string_view t) { return parse_name(t, kStates); }
std::optional<Quantity> quantity(std::string_view t) { return parse_name(t, kQuantities); }

std::int64_t Store::add_determination(const Determination& d) {
    std::int64_t id = 0;
    transaction("store the determination of device " + std::to_string(d.device_id), [&] { id = insert_determination(d); });
    return id;
}

// Inside a transaction.
std::int64_t Store::insert_determination(const Determination& d) {
    for (const auto& [what, v] : {std::pair{"value", d.value_deg}, {"u", d.u_deg}, {"U", d.expanded_u_deg}, {"k", d.k},
                                  {"limit", d.limit_deg}, {"false-accept probability", d.false_accept_probability}})
        check_number(what, v);
    if (d.sweep_ids.empty()) throw StoreError("a determination names the sweeps it used: none given");
    const std::string what = "store the determination of device " + std::to_string(d.device_id);
    std::optional<std::int64_t> before;
    first("SELECT MAX(id) FROM determinations WHERE lot_id = ?1 AND device_id = ?2", what,
          [&](const sql::Row& c) { before = c.opt_i64(0); }, d.lot_id, d.device_id);
    execute("INSERT INTO determinations(device_id, lot_id, part_number, kind, state, reason, quantity, value_deg, u_deg, "
            "expanded_u_deg, k, limit_deg, rule, false_accept_probability, estimator, sweep_ids, sweep_id, run_id, "
            "supersedes, detail_json, decided_utc) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21)",
            what, d.device_id, d.lot_id, d.part_number, std::string(to_string(d.kind)), std::string(to_string(d.state)),
            d.reason.substr(0, 4 * kMaxTextBytes), std::string(to_string(d.quantity)), d.value_deg, d.u_deg,
            d.expanded_u_deg, d.k, d.limit_deg, d.rule, d.false_accept_probability, d.estimator, ids_text(d.sweep_ids),
            d.sweep_id, d.run_id, before, d.detail_json, d.decided_utc.empty() ? utc_now() : d.decided_utc);
    return sqlite3_last_insert_rowid(db_);
}

Determination Store::determination(std::int64_t id) {
    static const std::string q = std::string(kDeterminationColumns) + "WHERE t.id = ?1";
    Determination d;
    if (!first(q.c_str(), "read determination " + std::to_string(id), [&](const sql::Row& c) { d = determination_row(c); }, id))
        throw NotFound("no determination " + std::to_string(id));
    return d;
}

std::vector<Determination> Store::device_determinations(const std::string& serial, std::int64_t limit) {
    const auto device = device_id(serial);
    if (!device) throw NotFound("no device '" + serial + "'");
    static const std::string q = std::string(kDeterminationColumns) + "WHERE t.device_id = ?1 ORDER BY t.id DESC LIMIT ?2";
    std::vector<Determination> out;
    each(q.c_str(), "read the determinations of device '" + serial + "'",
         [&](const sql::Row& c) { out.push_back(determination_row(c)); }, *device, limit);
    return out;
}

std::vector<Determination> Store::lot_members_at(const std::string& lot, std::int64_t upto) {
    static const std::string q = std::string(kDeterminationColumns) +
                                 "WHERE t.id = (SELECT MAX(m.id) FROM determinations m WHERE m.lot_id = t.lot_id AND m.device_id = t.device_id "
                                 "AND m.id <= ?2) AND t.lot_id = (SELECT id FROM lots WHERE name = ?1) ORDER BY 4";
    std::vector<Determination> out;
    each(q.c_str(), "read the members of lot '" + lot + "'", [&](const sql::Row& c) { out.push_back(determination_row(c)); }, lot, upto);
    return out;
}

std::vector<Determination> Store::open_determinations(const std::vector<DeterminationState>& states, bool unsigned_only,
                                                      std::int64_t limit) {
    if (states.empty()) return {};
    // One text for every call: prepare() caches statements by the text's address (it must outlive the
    // Store), so the states are parameters, five at most (the rest repeat the first).
    static const std::string q = std::string(kDeterminationColumns) +
                                 "WHERE t.state IN (?2, ?3, ?4, ?5, ?6) "
                                 "AND NOT EXISTS (SELECT 1 FROM determinations x WHERE x.supersedes = t.id) "
                                 "AND (?7 = 0 OR NOT EXISTS (SELECT 1 FROM signatures g WHERE g.record_kind = 'determination' "
                                 "  AND g.record_key = CAST(t.id AS TEXT))) "
                                 "ORDER BY t.id DESC LIMIT ?1";
    std::string st[5];
    for (std::size_t i = 0; i < 5; ++i) st[i] = to_string(states[i < states.size() ? i : 0]);
    std::vector<Determination> out;
    each(q.c_str(), "read the open determinations", [&](const sql::Row& c) { out.push_back(determination_row(c)); }, limit, st[0],
         st[1], st[2], st[3], st[4], unsigned_only ? 1 : 0);
    return out;
}

std::vector<Determination> Store::run_determinations(std::int64_t run_id) {
    static const std::string q = std::string(kDeterminationColumns) + "WHERE t.run_id = ?1 ORDER BY t.id";
    std::vector<Determination> out;
    each(q.c_str(), "read the determinations of run " + std::to_string(run_id),
         [&](const sql::Row& c) { out.push_back(determination_row(c)); }, run_id);
    return out;
}

std::optional<Determination> Store::latest_determination(std::int64_t device_id, std::int64_t lot_id) {
    static const std::string q = std::string(kDeterminationColumns) + "WHERE t.device_id = ?1 AND t.lot_id = ?2 ORDER BY t.id DESC LIMIT 1";
    std::optional<Determination> out;
    first(q.c_str(), "read the latest determination of device " + std::to_string(device_id),
          [&](const sql::Row& c) { out = determination_row(c); }, device_id, lot_id);
    return out;
}

std::optional<Determination> Store::latest_decided(std::int64_t device_id, Quantity quantity) {
    static const std::string q = std::string(kDeterminationColumns) +
                                 "WHERE t.device_id = ?1 AND t.quantity = ?2 AND t.state IN ('pass', 'fail') "
                                 "AND t.value_deg IS NOT NULL ORDER BY t.id DESC LIMIT 1";
    std::optional<Determination> out;
    first(q.c_str(), "read the latest decided determination of device " + std::to_string(device_id),
          [&](const sql::Row& c) { out = determination_row(c); }, device_id, std::string(to_string(quantity)));
    return out;
}

std::optional<std::int64_t> Store::superseded_by(std::int64_t id) {
    std::optional<std::int64_t> out;
    first("SELECT t.id FROM determinations t JOIN determinations o ON o.id = ?1 "
          "WHERE t.device_id = o.device_id AND t.lot_id = o.lot_id AND t.id > o.id ORDER BY t.id LIMIT 1",
          "read what supersedes determination " + std::to_string(id), [&](const sql::Row& c) { out = c.i64(0); }, id);
    return out;
}

}  // namespace tiltbench::db
