// What the REST handlers take from a request, parsed and validated apart from
// any HTTP library: bodies, ids, query strings. Pure functions of their text
// (the fuzz target calls them on anything); each failure is one message that
// names the field and the problem, for a 400.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "tiltbench/daemon/campaign.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon::requests {

inline constexpr std::int64_t kDefaultPageLimit = 50, kMaxPageLimit = 1000;
// Offsets beyond this are refused rather than echoed: 2^53, the largest
// count a JSON reader keeps exactly.
inline constexpr std::int64_t kMaxPageOffset = 1LL << 53;
inline constexpr std::size_t kMaxQueryValueBytes = 256;

template <class T>
struct Parsed {
    std::optional<T> value;
    std::string error;  // when !value
    std::string code = "bad_request";  // "malformed_json" for a body that is not JSON
};

// A query string's parameter: its value when present.
using Query = std::function<std::optional<std::string>(const std::string& key)>;

// A path id: 1 to 18 decimal digits, nothing else.
std::optional<std::int64_t> id_of(std::string_view text);
// A finite decimal number, the whole text of it (a query parameter), or none.
std::optional<double> number_of(std::string_view text);

// POST /api/v1/sweeps: {"devices": [..], "lot", "part_number", "profile"?, "operator"?, "orientation"?, "partner"?}
Parsed<SweepRequest> sweep_request(std::string_view body);
// POST /api/v1/campaigns: a sweep's fields and "orientations" (the sweep order).
Parsed<CampaignRequest> campaign_request(std::string_view body);
// POST /api/v1/prompts/{id}: {"action": "done" | "abort"}
Parsed<std::string> prompt_action(std::string_view body);
// POST /api/v1/determinations/{id}/review: {"decision": "accept" | "reject", "note": "..."} (a note is required
// with reject, at most 1024 bytes).
struct Review {
    bool accept = false;
    std::string note;
};
Parsed<Review> review_request(std::string_view body);
// People (daemon/api/people.hpp). A password is 8 to 1024 bytes of anything
// but NUL, taken as given (no trimming); a PIN is 4 to 8 digits.
// POST /api/v1/users: {"name", "role", "password", "pin"?, "full_name"?}
struct NewUser {
    std::string name, full_name;  // full_name: the printed name of their signatures
    db::Role role = db::Role::operator_;
    std::string password, pin;
};
Parsed<NewUser> new_user_request(std::string_view body);
// POST /api/v1/users/{name}/password: {"password"?, "pin"?} (at least one; "pin": "" removes the PIN)
struct Secrets {
    std::optional<std::string> password, pin;
};
Parsed<Secrets> secrets_request(std::string_view body);
// POST /api/v1/users/{name}/tokens: {"label"?} (the body may be empty)
Parsed<std::string> token_request(std::string_view body);
// POST /api/v1/sessions: {"name", "password"} or {"name", "pin"}
struct SignIn {
    std::string name, secret;
    bool pin = false;
};
Parsed<SignIn> sign_in_request(std::string_view body);
// POST /api/v1/determinations/{id}/signatures, /lots/{lot}/signatures:
// {"meaning": "reviewed" | "approved" | "rejected", "password", "comment"?}
// (a comment is required with rejected, at most 1024 bytes)
struct Signing {
    db::SignatureMeaning meaning = db::SignatureMeaning::reviewed;
    std::string password, comment;
};
Parsed<Signing> signing_request(std::string_view body);
// What a password or PIN lacks, or "" when it will do.
std::string password_problem(const std::string& password);
std::string pin_problem(const std::string& pin);

// ?limit=1..1000&offset=0..2^53
Parsed<db::Page> page(const Query& query);

// A time filter's bound: UTC as the store writes it, or a prefix of it
// ("2026-12", "2026-12-15", "2026-12-15T03:04:05.000Z"). An `until` bound
// takes in the whole of what it names (until=2026-12-15: all of that day).
std::optional<std::string> utc_bound(const std::string& text, bool until);

struct LotQuery {
    std::vector<std::string> estimators;  // every one unless ?estimator= names one
    double outlier_z = db::kOutlierZ;
    db::DateRange range;
};
// ?estimator=NAME&z=Z&since=UTC&until=UTC (from/to are since/until's old names)
Parsed<LotQuery> lot_query(const Query& query);
// GET /sweeps: ?lot&device&part&station&state&since&until&before=RUN_ID&limit
Parsed<db::RunFilter> run_filter(const Query& query);
struct DeviceQuery {
    std::string prefix, after;
    std::int64_t limit = kDefaultPageLimit;
};
// GET /devices: ?prefix=A00&after=SERIAL&limit
Parsed<DeviceQuery> device_query(const Query& query);
// GET /lots: ?part&since&until&limit&offset
Parsed<db::LotFilter> lot_filter(const Query& query);
// GET /audit: ?since&until&run&before=ID&limit
Parsed<db::AuditFilter> audit_filter(const Query& query);

}  // namespace tiltbench::daemon::requests
