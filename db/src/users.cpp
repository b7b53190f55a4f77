// People (schema 9, users.hpp): the users and their tokens' hashes.
#include "statement.hpp"
#include "tiltbench/db/text.hpp"

namespace tiltbench::db {

const char* to_string(Role r) {
    switch (r) {
        case Role::operator_: return "operator";
        case Role::engineer: return "engineer";
        case Role::admin: return "admin";
    }
    return "operator";
}

std::optional<Role> role_from(std::string_view w) {
    for (const Role r : {Role::operator_, Role::engineer, Role::admin})
        if (w == to_string(r)) return r;
    return std::nullopt;
}

const char* to_string(SignatureMeaning m) {
    switch (m) {
        case SignatureMeaning::reviewed: return "reviewed";
        case SignatureMeaning::approved: return "approved";
        case SignatureMeaning::rejected: return "rejected";
    }
    return "reviewed";
}

std::optional<SignatureMeaning> signature_meaning(std::string_view w) {
    for (const auto m : {SignatureMeaning::reviewed, SignatureMeaning::approved, SignatureMeaning::rejected})
        if (w == to_string(m)) return m;
    return std::nullopt;
}

const char* to_string(TokenKind k) {
    switch (k) {
        case TokenKind::api: return "api";
        case TokenKind::session: return "session";
        case TokenKind::pin_session: return "pin_session";
    }
    return "api";
}

namespace {

TokenKind token_kind(const std::string& w) {
    if (w == "session") return TokenKind::session;
    if (w == "pin_session") return TokenKind::pin_session;
    return TokenKind::api;
}

#define TB_USER_FIELDS                                                                                    \
    "u.id, u.name, u.role, u.password_hash, COALESCE(u.pin_hash, ''), u.disabled, u.failed_logins, " \
    "u.locked_until_utc, u.created_utc, u.last_login_utc, u.full_name"

UserRow user_from(const sql::Row& c, int at = 0) {
    UserRow u;
    u.id = c.i64(at);
    u.name = c.text(at + 1);
    u.role = role_from(c.text(at + 2)).value_or(Role::operator_);
    u.password_hash = c.text(at + 3);
    u.pin_hash = c.text(at + 4);
    u.disabled = c.flag(at + 5);
    u.failed_logins = c.i32(at + 6);
    u.locked_until_utc = c.text(at + 7);
    u.created_utc = c.text(at + 8);
    u.last_login_utc = c.text(at + 9);
    u.full_name = c.text(at + 10);
    return u;
}

}  // namespace

std::int64_t Store::add_user(const UserRow& u) {
    if (u.name.empty()) throw StoreError("user name is empty");
    if (u.name.size() > kMaxTextBytes)
        throw StoreError("user name is " + std::to_string(u.name.size()) + " bytes long; at most " + std::to_string(kMaxTextBytes));
    if (const auto problem = text_problem(u.name, TextKind::name)) throw StoreError("user name " + *problem);
    if (u.password_hash.empty()) throw StoreError("user " + u.name + " has no password hash");
    if (this->user(u.name)) throw StoreError("user " + u.name + " exists already");
    if (const auto problem = u.full_name.empty() ? std::nullopt : text_problem(u.full_name, TextKind::text))
        throw StoreError("full name " + *problem);
    if (u.full_name.size() > kMaxTextBytes) throw StoreError("full name is longer than " + std::to_string(kMaxTextBytes) + " bytes");
    execute("INSERT INTO users(name, role, password_hash, pin_hash, created_utc, full_name) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            "add user " + u.name, u.name, to_string(u.role), u.password_hash,
            u.pin_hash.empty() ? std::optional<std::string>() : std::optional<std::string>(u.pin_hash),
            u.created_utc.empty() ? utc_now() : u.created_utc, u.full_name);
    return sqlite3_last_insert_rowid(db_);
}

std::optional<UserRow> Store::user(const std::string& name) {
    std::optional<UserRow> out;
    first("SELECT " TB_USER_FIELDS " FROM users u WHERE u.name = ?1", "read user " + name, [&](const sql::Row& c) { out = user_from(c); }, name);
    return out;
}

std::vector<UserRow> Store::users() {
    std::vector<UserRow> out;
    each("SELECT " TB_USER_FIELDS " FROM users u ORDER BY u.name", "read the users", [&](const sql::Row& c) { out.push_back(user_from(c)); });
    return out;
}

void Store::set_user_password(std::int64_t id, const std::string& hash) {
    if (hash.empty()) throw StoreError("a password hash is empty");
    execute("UPDATE users SET password_hash = ?2, failed_logins = 0, locked_until_utc = '' WHERE id = ?1",
            "set the password of user " + std::to_string(id), id, hash);
}

void Store::set_user_pin(std::int64_t id, const std::string& hash) {
    execute("UPDATE users SET pin_hash = ?2 WHERE id = ?1", "set the PIN of user " + std::to_string(id), id,
            hash.empty() ? std::optional<std::string>() : std::optional<std::string>(hash));
}

void Store::set_user_secrets(std::int64_t id, const std::optional<std::string>& password_hash,
                             const std::optional<std::string>& pin_hash) {
    transaction("set the secrets of user " + std::to_string(id), [&] {
        if (password_hash) set_user_password(id, *password_hash);
        if (pin_hash) set_user_pin(id, *pin_hash);
    });
}

void Store::set_user_disabled(std::int64_t id, bool disabled) {
    execute("UPDATE users SET disabled = ?2, failed_logins = 0, locked_until_utc = '' WHERE id = ?1",
            std::string(disabled ? "disable" : "enable") + " user " + std::to_string(id), id, disabled);
}

int Store::user_login_failed(std::int64_t id, int lock_after, const std::string& lock_until_utc) {
    int count = 0;
    transaction("count a failed sign-in of user " + std::to_string(id), [&] {
        first("SELECT failed_logins FROM users WHERE id = ?1", "read the failed sign-ins of user " + std::to_string(id),
              [&](const sql::Row& c) { count = c.i32(0) + 1; }, id);
        if (count >= lock_after) {
            execute("UPDATE users SET failed_logins = 0, locked_until_utc = ?2 WHERE id = ?1",
                    "lock user " + std::to_string(id), id, lock_until_utc);
        } else {
            execute("UPDATE users SET failed_logins = ?2 WHERE id = ?1", "count a failed sign-in of user " + std::to_string(id),
                    id, count);
        }
    });
    return count;
}

void Store::user_logged_in(std::int64_t id) {
    execute("UPDATE users SET failed_logins = 0, locked_until_utc = '', last_login_utc = ?2 WHERE id = ?1",
            "record the sign-in of user " + std::to_string(id), id, utc_now());
}

std::int64_t Store::add_token(const TokenRow& t) {
    if (t.token_sha256.size() != 64) throw StoreError("a token's SHA-256 is not 64 hex digits");
    if (t.label.size() > kMaxTextBytes) throw StoreError("token label is longer than " + std::to_string(kMaxTextBytes) + " bytes");
    if (const auto problem = t.label.empty() ? std::nullopt : text_problem(t.label, TextKind::text))
        throw StoreError("token label " + *problem);
    execute("INSERT INTO user_tokens(user_id, kind, token_sha256, label, created_utc, expires_utc) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            "add a token of user " + std::to_string(t.user_id), t.user_id, to_string(t.kind), t.token_sha256, t.label,
            t.created_utc.empty() ? utc_now() : t.created_utc, t.expires_utc);
    return sqlite3_last_insert_rowid(db_);
}

std::optional<std::pair<UserRow, TokenRow>> Store::token_user(const std::string& sha256, const std::string& now_utc) {
    std::optional<std::pair<UserRow, TokenRow>> out;
    first("SELECT " TB_USER_FIELDS ", t.id, t.kind, t.label, t.created_utc, t.expires_utc FROM user_tokens t "
          "JOIN users u ON u.id = t.user_id "
          "WHERE t.token_sha256 = ?1 AND t.revoked = 0 AND (t.expires_utc = '' OR t.expires_utc > ?2)",
          "look a token up",
          [&](const sql::Row& c) {
              TokenRow t;
              t.id = c.i64(11);
              t.user_id = c.i64(0);
              t.kind = token_kind(c.text(12));
              t.token_sha256 = sha256;
              t.label = c.text(13);
              t.created_utc = c.text(14);
              t.expires_utc = c.text(15);
              out.emplace(user_from(c), std::move(t));
          },
          sha256, now_utc);
    return out;
}

void Store::revoke_token(std::int64_t id) {
    execute("UPDATE user_tokens SET revoked = 1 WHERE id = ?1", "revoke token " + std::to_string(id), id);
}

std::vector<TokenRow> Store::tokens_of(std::int64_t user_id) {
    std::vector<TokenRow> out;
    each("SELECT id, user_id, kind, token_sha256, label, created_utc, expires_utc, revoked FROM user_tokens "
         "WHERE user_id = ?1 ORDER BY id DESC",
         "read the tokens of user " + std::to_string(user_id),
         [&](const sql::Row& c) {
             out.push_back({c.i64(0), c.i64(1), token_kind(c.text(2)), c.text(3), c.text(4), c.text(5), c.text(6), c.flag(7)});
         },
         user_id);
    return out;
}

void Store::set_user_full_name(std::int64_t id, const std::string& full_name) {
    if (const auto problem = full_name.empty() ? std::nullopt : text_problem(full_name, TextKind::text))
        throw StoreError("full name " + *problem);
    execute("UPDATE users SET full_name = ?2 WHERE id = ?1", "set the full name of user " + std::to_string(id), id, full_name);
}

std::int64_t Store::add_signature(const SignatureRow& g) {
    if (g.record_kind != "determination" && g.record_kind != "lot")
        throw StoreError("a signature's record kind '" + g.record_kind.substr(0, 40) + "' is not determination or lot");
    if (g.record_sha256.size() != 64) throw StoreError("a signature's record SHA-256 is not 64 hex digits");
    if (g.comment.size() > 4 * kMaxTextBytes) throw StoreError("a signature's comment is longer than " + std::to_string(4 * kMaxTextBytes) + " bytes");
    if (const auto problem = g.comment.empty() ? std::nullopt : text_problem(g.comment, TextKind::text))
        throw StoreError("the signature's comment " + *problem);
    execute("INSERT INTO signatures(record_kind, record_key, user_name, printed_name, role, meaning, comment, signed_utc, record_sha256) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            "sign " + g.record_kind + " " + g.record_key, g.record_kind, g.record_key, g.user_name, g.printed_name, g.role,
            to_string(g.meaning), g.comment, g.signed_utc.empty() ? utc_now() : g.signed_utc, g.record_sha256);
    return sqlite3_last_insert_rowid(db_);
}

std::vector<SignatureRow> Store::signatures(const std::string& kind, const std::string& key) {
    std::vector<SignatureRow> out;
    each("SELECT id, record_kind, record_key, user_name, printed_name, role, meaning, comment, signed_utc, record_sha256 "
         "FROM signatures WHERE record_kind = ?1 AND record_key = ?2 ORDER BY id",
         "read the signatures of " + kind + " " + key,
         [&](const sql::Row& c) {
             out.push_back({c.i64(0), c.text(1), c.text(2), c.text(3), c.text(4), c.text(5),
                            signature_meaning(c.text(6)).value_or(SignatureMeaning::reviewed), c.text(7), c.text(8), c.text(9), ""});
         },
         kind, key);
    return out;
}

}  // namespace tiltbench::db
