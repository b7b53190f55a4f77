// People on the station (schema 9, db/migrations/009_users.sql): users with
// a role, and their bearer credentials, of which only a SHA-256 is stored.
// The Store keeps them; daemon/api/people.hpp hashes, checks and decides.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace tiltbench::db {

// What a user may do: each role has the privileges of the ones before it.
//   operator  start, pause, resume and abort runs and campaigns, answer prompts
//   engineer  also review and sign determinations, change profiles and parts
//   admin     also users, the station's config and instruments
enum class Role { operator_, engineer, admin };
const char* to_string(Role r);
std::optional<Role> role_from(std::string_view word);

struct UserRow {
    std::int64_t id = 0;
    std::string name;
    Role role = Role::operator_;
    std::string password_hash, pin_hash;  // Argon2id strings; pin_hash '' : no PIN
    bool disabled = false;
    int failed_logins = 0;
    std::string locked_until_utc;  // '' : not locked
    std::string created_utc, last_login_utc;
};

enum class TokenKind { api, session, pin_session };
const char* to_string(TokenKind k);

struct TokenRow {
    std::int64_t id = 0;
    std::int64_t user_id = 0;
    TokenKind kind = TokenKind::api;
    std::string token_sha256, label, created_utc, expires_utc;  // expires '' : never
    bool revoked = false;
};

}  // namespace tiltbench::db
