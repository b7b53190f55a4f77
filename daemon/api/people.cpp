// The station's people (people.hpp): credentials, privileges, the users'
// and sessions' routes.
#include "people.hpp"

#include <sodium.h>

#include <chrono>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "tiltbench/daemon/requests.hpp"

namespace tiltbench::daemon {

using nlohmann::json;
using http::error;
using http::json_reply;
using http::Privilege;

const char* to_string(Principal::Via v) {
    switch (v) {
        case Principal::Via::none: return "none";
        case Principal::Via::token_file: return "token_file";
        case Principal::Via::api_token: return "api_token";
        case Principal::Via::session: return "session";
        case Principal::Via::pin_session: return "pin_session";
    }
    return "none";
}

namespace {

void sodium_ready() {
    static const int rc = sodium_init();  // 0 the first time, 1 after: both fine
    if (rc < 0) throw std::runtime_error("libsodium could not start (sodium_init)");
}

// Argon2id, libsodium's "interactive" limits, as the self-describing string
// "$argon2id$v=19$m=65536,t=2,p=1$<salt>$<hash>".
std::string hash_secret(const std::string& secret) {
    sodium_ready();
    char out[crypto_pwhash_STRBYTES];
    if (crypto_pwhash_str(out, secret.data(), secret.size(), crypto_pwhash_OPSLIMIT_INTERACTIVE,
                          crypto_pwhash_MEMLIMIT_INTERACTIVE) != 0)
        throw std::runtime_error("Argon2id could not hash a password: it needs 64 MiB of memory");
    return out;
}

bool secret_matches(const std::string& hash, const std::string& secret) {
    sodium_ready();
    return crypto_pwhash_str_verify(hash.c_str(), secret.data(), secret.size()) == 0;
}

// What an unknown name is checked against, so that it takes as long as a known one.
const std::string& decoy_hash() {
    static const std::string h = hash_secret("no user has this password");
    return h;
}

std::string hex(const unsigned char* b, std::size_t n) {
    std::string out(2 * n + 1, '\0');
    sodium_bin2hex(out.data(), out.size(), b, n);
    out.pop_back();
    return out;
}

// 256 random bits: "tbu_" and 64 hex digits.
std::string new_token() {
    sodium_ready();
    unsigned char b[32];
    randombytes_buf(b, sizeof b);
    return "tbu_" + hex(b, sizeof b);
}

double unix_now_s() {
    return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

int rank(db::Role r) {
    switch (r) {
        case db::Role::operator_: return 1;
        case db::Role::engineer: return 2;
        case db::Role::admin: return 3;
    }
    return 0;
}

const char* roles_with(Privilege p) {
    switch (p) {
        case Privilege::operate: return "operator, engineer or admin";
        case Privilege::engineer: return "engineer or admin";
        default: return "admin";
    }
}

json user_json(const db::UserRow& u) {
    const bool locked = !u.locked_until_utc.empty() && u.locked_until_utc > db::utc_now();
    return {{"name", u.name},
            {"full_name", u.printed_name()},
            {"role", db::to_string(u.role)},
            {"pin", !u.pin_hash.empty()},
            {"disabled", u.disabled},
            {"locked_until_utc", locked ? json(u.locked_until_utc) : json(nullptr)},
            {"created_utc", u.created_utc},
            {"last_login_utc", u.last_login_utc.empty() ? json(nullptr) : json(u.last_login_utc)}};
}

json principal_json(const Principal& p) {
    if (p.via == Principal::Via::none) return {{"name", nullptr}, {"role", nullptr}, {"acting_role", nullptr}, {"via", "none"}};
    return {{"name", p.name}, {"role", db::to_string(p.role)}, {"acting_role", db::to_string(p.acting())}, {"via", to_string(p.via)}};
}

}  // namespace

std::string sha256_hex(const std::string& s) {
    sodium_ready();
    unsigned char h[crypto_hash_sha256_BYTES];
    crypto_hash_sha256(h, reinterpret_cast<const unsigned char*>(s.data()), s.size());
    return hex(h, sizeof h);
}

std::optional<http::Response> forbidden(const Principal& who, Privilege need, const std::string& route,
                                        const std::string& path_user) {
    if (need == Privilege::open || need == Privilege::read) return std::nullopt;
    const int have = rank(who.acting());
    if (need == Privilege::own) {
        if (have >= rank(db::Role::admin)) return std::nullopt;
        if (who.via != Principal::Via::pin_session && who.via != Principal::Via::none && who.name == path_user)
            return std::nullopt;
    } else {
        const int want = need == Privilege::operate ? 1 : need == Privilege::engineer ? 2 : 3;
        if (have >= want) return std::nullopt;
    }
    const std::string missing = need == Privilege::own ? "admin" : http::to_string(need);
    std::string detail = route + " needs the " + missing + " privilege (role " + roles_with(need == Privilege::own ? Privilege::admin : need) +
                         (need == Privilege::own ? ", or the user " + path_user + " themself" : std::string()) + "); " + who.name +
                         " acts as " + db::to_string(who.acting());
    if (who.via == Principal::Via::pin_session && rank(who.role) > rank(who.acting()))
        detail += " (signed in with a PIN, which gives an operator's privileges only: sign in with the password)";
    return json_reply(403, {{"error", "forbidden"}, {"detail", detail}, {"missing_privilege", missing}});
}

People::People(db::Store store, std::string token_file_token)
    : store_(std::move(store)), token_file_token_(std::move(token_file_token)) {}

std::variant<Principal, http::Response> People::identify(std::string_view authorization) {
    if (authorization.empty()) return Principal{};
    const auto token = http::bearer_token(authorization);
    if (!token) return error(401, "unauthorized", "Authorization must be \"Bearer <token>\"");
    if (http::bearer_matches(authorization, token_file_token_))
        return Principal{"token-file", db::Role::admin, Principal::Via::token_file, 0, 0};
    const auto sha = sha256_hex(*token);
    std::optional<std::pair<db::UserRow, db::TokenRow>> found;
    {
        core::Lock lock(mu_);
        found = store_.token_user(sha, db::utc_now());
    }
    if (!found) return error(401, "unauthorized", "the token is wrong, revoked or expired (sign in again, or ask for a new one)");
    const auto& [u, t] = *found;
    if (u.disabled) return error(401, "unauthorized", "user " + u.name + " is disabled (an admin enables them again)");
    const auto via = t.kind == db::TokenKind::api       ? Principal::Via::api_token
                     : t.kind == db::TokenKind::session ? Principal::Via::session
                                                        : Principal::Via::pin_session;
    return Principal{u.name, u.role, via, u.id, t.id};
}

http::Response People::list_users() {
    json list = json::array();
    {
        core::Lock lock(mu_);
        for (const auto& u : store_.users()) list.push_back(user_json(u));
    }
    return json_reply(200, {{"users", list}});
}

http::Response People::add_user(const http::Request& rq) {
    const auto parsed = requests::new_user_request(rq.body);
    if (!parsed.value) return error(400, parsed.code, parsed.error);
    db::UserRow u;
    u.name = parsed.value->name;
    u.role = parsed.value->role;
    u.full_name = parsed.value->full_name;
    u.password_hash = hash_secret(parsed.value->password);  // the slow part, outside the lock
    if (!parsed.value->pin.empty()) u.pin_hash = hash_secret(parsed.value->pin);
    core::Lock lock(mu_);
    if (store_.user(u.name)) return error(409, "conflict", "user " + u.name + " exists already (a user is never deleted: enable them, or choose another name)");
    store_.add_user(u);  // StoreError (the name): 400
    auto res = json_reply(201, user_json(*store_.user(u.name)));
    res.headers.emplace_back("Location", "/api/v1/users/" + u.name);
    return res;
}

http::Response People::set_password(const http::Request& rq) {
    const auto& name = rq.captures.at(0);
    const auto parsed = requests::secrets_request(rq.body);
    if (!parsed.value) return error(400, parsed.code, parsed.error);
    const auto& s = *parsed.value;
    const std::string password_hash = s.password ? hash_secret(*s.password) : "";
    const std::string pin_hash = s.pin && !s.pin->empty() ? hash_secret(*s.pin) : "";
    core::Lock lock(mu_);
    const auto u = store_.user(name);
    if (!u) return error(404, "not_found", "no user " + name);
    store_.set_user_secrets(u->id, s.password ? std::optional<std::string>(password_hash) : std::nullopt,
                            s.pin ? std::optional<std::string>(pin_hash) : std::nullopt);
    return json_reply(200, user_json(*store_.user(name)));
}

http::Response People::set_disabled(const http::Request& rq, bool disabled) {
    const auto& name = rq.captures.at(0);
    core::Lock lock(mu_);
    const auto u = store_.user(name);
    if (!u) return error(404, "not_found", "no user " + name);
    store_.set_user_disabled(u->id, disabled);
    return json_reply(200, user_json(*store_.user(name)));
}

http::Response People::add_token(const http::Request& rq) {
    const auto& name = rq.captures.at(0);
    const auto label = requests::token_request(rq.body);
    if (!label.value) return error(400, label.code, label.error);
    const auto token = new_token();
    core::Lock lock(mu_);
    const auto u = store_.user(name);
    if (!u) return error(404, "not_found", "no user " + name);
    if (u->disabled) return error(409, "conflict", "user " + name + " is disabled: enable them first");
    db::TokenRow t;
    t.user_id = u->id;
    t.kind = db::TokenKind::api;
    t.token_sha256 = sha256_hex(token);
    t.label = *label.value;
    const auto id = store_.add_token(t);
    return json_reply(201, {{"token", token}, {"id", id}, {"user", name}, {"label", t.label}, {"kind", "api"},
                            {"note", "shown once: the station keeps only its SHA-256"}});
}

std::variant<db::UserRow, http::Response> People::check_secret(const std::string& name, const std::string& secret, bool pin) {
    std::optional<db::UserRow> u;
    {
        core::Lock lock(mu_);
        u = store_.user(name);
    }
    const auto wrong = error(401, "unauthorized", std::string("the name or the ") + (pin ? "PIN" : "password") + " is wrong");
    if (!u) {
        secret_matches(decoy_hash(), secret);  // as long as a known name takes
        return wrong;
    }
    if (u->disabled) return error(401, "unauthorized", "user " + name + " is disabled (an admin enables them again)");
    const auto now = db::utc_now();
    const auto locked = [&](const std::string& until) {
        return error(423, "locked", "user " + name + " is locked until " + until + " after " + std::to_string(kLockAfter) +
                                        " failed sign-ins in a row: wait, or an admin enables them");
    };
    if (!u->locked_until_utc.empty() && u->locked_until_utc > now) return locked(u->locked_until_utc);
    if (pin && u->pin_hash.empty()) return error(401, "unauthorized", "user " + name + " has no PIN: sign in with the password");
    if (secret_matches(pin ? u->pin_hash : u->password_hash, secret)) return *u;
    const auto until = db::utc_at(unix_now_s() + 60.0 * kLockMinutes);
    core::Lock lock(mu_);
    if (store_.user_login_failed(u->id, kLockAfter, until) >= kLockAfter) return locked(until);
    return wrong;
}

http::Response People::sign_in(const http::Request& rq) {
    const auto parsed = requests::sign_in_request(rq.body);
    if (!parsed.value) return error(400, parsed.code, parsed.error);
    const auto& s = *parsed.value;
    auto checked = check_secret(s.name, s.secret, s.pin);
    if (auto* refusal = std::get_if<http::Response>(&checked)) return std::move(*refusal);
    const auto& u = std::get<db::UserRow>(checked);
    const auto token = new_token();
    db::TokenRow t;
    t.user_id = u.id;
    t.kind = s.pin ? db::TokenKind::pin_session : db::TokenKind::session;
    t.token_sha256 = sha256_hex(token);
    t.expires_utc = db::utc_at(unix_now_s() + 3600.0 * kSessionHours);
    core::Lock lock(mu_);
    const auto id = store_.add_token(t);
    store_.user_logged_in(u.id);
    const Principal who{u.name, u.role, s.pin ? Principal::Via::pin_session : Principal::Via::session, u.id, id};
    auto out = principal_json(who);
    out["token"] = token;
    out["expires_utc"] = t.expires_utc;
    return json_reply(201, out);
}

http::Response People::whoami(const Principal& who) const { return json_reply(200, principal_json(who)); }

http::Response People::sign_out(const Principal& who) {
    if (who.via != Principal::Via::session && who.via != Principal::Via::pin_session)
        return error(409, "conflict", std::string("only a session signs out; this request came with ") +
                                          (who.via == Principal::Via::none ? "no credentials" : to_string(who.via)));
    core::Lock lock(mu_);
    store_.revoke_token(who.token_id);
    return json_reply(200, {{"signed_out", who.name}});
}

std::variant<db::UserRow, http::Response> People::confirm_password(const Principal& who, const std::string& password) {
    if (who.via == Principal::Via::none || who.via == Principal::Via::token_file)
        return error(403, "forbidden", "a signature is a person's: sign in as a user (the token file is no one's)");
    auto checked = check_secret(who.name, password, false);
    // A wrong password here refuses the signature, not the request's credentials (a 401 would ask the
    // page to sign in again): 403, and it counts towards the lockout as a sign-in's does.
    if (auto* refusal = std::get_if<http::Response>(&checked); refusal && refusal->status == 401)
        return error(403, "wrong_password", "that is not " + who.name + "'s password: nothing was signed");
    return checked;
}

}  // namespace tiltbench::daemon
