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

// POST /api/v1/sweeps: {"devices": [..], "lot", "part_number", "profile"?, "operator"?, "orientation"?, "partner"?}
Parsed<SweepRequest> sweep_request(std::string_view body);
// POST /api/v1/prompts/{id}: {"action": "done" | "abort"}
Parsed<std::string> prompt_action(std::string_view body);
// ?limit=1..1000&offset=0..2^53
Parsed<db::Page> page(const Query& query);

struct LotQuery {
    std::vector<std::string> estimators;  // every one unless ?estimator= names one
    double outlier_k = 3.0;
    db::DateRange range;
};
// ?estimator=NAME&k=K&from=UTC&to=UTC
Parsed<LotQuery> lot_query(const Query& query);

}  // namespace tiltbench::daemon::requests
