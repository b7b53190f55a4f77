// The station's people (issue 31): who is asking, and what they may do.
//
// A request names its user with `Authorization: Bearer <token>`: the token
// file's (the admin's bootstrap credential: "token-file", role admin), a
// user's API token, or a session token from signing in (POST /sessions with
// a password; with a bench PIN the session acts as an operator whatever the
// user's role). Tokens are stored as their SHA-256 only, passwords and PINs
// as Argon2id (libsodium crypto_pwhash_str, its "interactive" limits: 2
// passes over 64 MiB). Five failed sign-ins in a row lock the user for 15
// minutes (an admin's enable, or a new password, lifts it); every sign-in,
// failed or not, is in the audit log as every request that is not a GET is.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <variant>

#include "http.hpp"
#include "tiltbench/core/mutex.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon {

struct Principal {
    enum class Via { none, token_file, api_token, session, pin_session };
    std::string name;  // '' : no credentials (reads the config opens)
    db::Role role = db::Role::operator_;
    Via via = Via::none;
    std::int64_t user_id = 0, token_id = 0;
    // The role it acts in: a PIN's session is an operator's.
    db::Role acting() const { return via == Via::pin_session ? db::Role::operator_ : role; }
};
const char* to_string(Principal::Via v);

// SHA-256 as 64 lowercase hex digits (libsodium).
std::string sha256_hex(const std::string& bytes);

// The 403 of a principal (known, not none) on a route that needs `need`,
// or nothing when it may: `path_user` is the {name} of a /users/{name} route.
std::optional<http::Response> forbidden(const Principal& who, http::Privilege need, const std::string& route,
                                        const std::string& path_user);

class People {
public:
    static constexpr int kLockAfter = 5;            // failed sign-ins in a row
    static constexpr int kLockMinutes = 15;
    static constexpr int kSessionHours = 12;
    static constexpr std::size_t kMinPassword = 8, kMaxPassword = 1024;

    // `store`: the people's own connection; `token_file_token`: the token file's.
    People(db::Store store, std::string token_file_token);

    // The one an Authorization header names, or the 401 that refuses it.
    // No header: Principal{} (Via::none), for the caller to allow or refuse.
    std::variant<Principal, http::Response> identify(std::string_view authorization);

    // The routes' handlers (routes.cpp: the users and sessions rows).
    http::Response list_users();
    http::Response add_user(const http::Request& rq);
    http::Response set_password(const http::Request& rq);
    http::Response set_disabled(const http::Request& rq, bool disabled);
    http::Response add_token(const http::Request& rq);
    http::Response sign_in(const http::Request& rq);
    http::Response whoami(const Principal& who) const;
    http::Response sign_out(const Principal& who);

    // Whether `password` is the principal's own (a signature's second
    // factor): a wrong one counts as a failed sign-in. The user, or the
    // refusal (403: the token file, which is no one, or a wrong password; 423 locked).
    std::variant<db::UserRow, http::Response> confirm_password(const Principal& who, const std::string& password);

private:
    // A user's sign-in with a password or PIN: the user, or the refusal.
    std::variant<db::UserRow, http::Response> check_secret(const std::string& name, const std::string& secret, bool pin);

    mutable core::Mutex mu_;
    db::Store store_ TB_GUARDED_BY(mu_);
    const std::string token_file_token_;
};

}  // namespace tiltbench::daemon
