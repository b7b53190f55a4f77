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
    std::string full_name;  // the printed name of their signatures ('' : the name; schema 10)
    const std::string& printed_name() const { return full_name.empty() ? name : full_name; }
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

// An electronic signature (schema 10): who signed which record, meaning
// what, when, and the SHA-256 of the record's canonical JSON as signed.
enum class SignatureMeaning { reviewed, approved, rejected };
const char* to_string(SignatureMeaning m);
std::optional<SignatureMeaning> signature_meaning(std::string_view word);

struct SignatureRow {
    std::int64_t id = 0;
    std::string record_kind;  // "determination" or "lot"
    std::string record_key;   // the determination's id, or the lot's name
    std::string user_name, printed_name, role;
    SignatureMeaning meaning = SignatureMeaning::reviewed;
    std::string comment, signed_utc, record_sha256;
    std::string station;  // the lab's: whose signature ('' on a station's own)
};

}  // namespace tiltbench::db
