// Fuzz target: the REST request parsing and validation. The first byte picks
// what the rest is: a sweep body, a prompt body, a path id, a query string
// ("k=v&k=v", for paging, lot statistics and the lists' filters), or a
// people's body (a new user, secrets, a token's label, a sign-in).
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>

#include "tiltbench/daemon/requests.hpp"

namespace rq = tiltbench::daemon::requests;

namespace {
rq::Query query_of(const std::string& s) {
    std::map<std::string, std::string> m;
    std::size_t at = 0;
    while (at <= s.size()) {
        const std::size_t amp = std::min(s.find('&', at), s.size());
        const std::string pair = s.substr(at, amp - at);
        const std::size_t eq = pair.find('=');
        m[pair.substr(0, eq)] = eq == std::string::npos ? "" : pair.substr(eq + 1);
        at = amp + 1;
    }
    return [m](const std::string& k) -> std::optional<std::string> {
        const auto it = m.find(k);
        if (it == m.end()) return std::nullopt;
        return it->second;
    };
}
template <class T>
void check(const rq::Parsed<T>& p) {
    if (!p.value && p.error.empty()) __builtin_trap();  // refused without saying why
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size == 0) return 0;
    const std::string rest(reinterpret_cast<const char*>(data) + 1, size - 1);
    switch (data[0] % 13) {
        case 0: check(rq::sweep_request(rest)); break;
        case 1: check(rq::prompt_action(rest)); break;
        case 2: {
            const auto id = rq::id_of(rest);
            if (id && *id < 0) __builtin_trap();
            break;
        }
        case 3: {
            const auto p = rq::page(query_of(rest));
            check(p);
            if (p.value && (p.value->limit < 1 || p.value->limit > rq::kMaxPageLimit || p.value->offset < 0 ||
                            p.value->offset > rq::kMaxPageOffset))
                __builtin_trap();
            break;
        }
        case 4: {
            const auto q = rq::lot_query(query_of(rest));
            check(q);
            if (q.value && !(q.value->outlier_z > 0 && q.value->outlier_z < 100)) __builtin_trap();
            break;
        }
        case 5: {
            const auto f = rq::run_filter(query_of(rest));
            check(f);
            if (f.value && (f.value->limit < 1 || f.value->limit > rq::kMaxPageLimit || f.value->before_id < 0)) __builtin_trap();
            break;
        }
        case 6: check(rq::device_query(query_of(rest))); break;
        case 7: check(rq::lot_filter(query_of(rest))); break;
        case 9: {  // a user accepted has a password and PIN that will do
            const auto u = rq::new_user_request(rest);
            check(u);
            if (u.value && (!rq::password_problem(u.value->password).empty() || u.value->name.empty() ||
                            (!u.value->pin.empty() && !rq::pin_problem(u.value->pin).empty())))
                __builtin_trap();
            break;
        }
        case 10: check(rq::secrets_request(rest)); break;
        case 11: check(rq::token_request(rest)); break;
        case 12: {
            const auto s = rq::sign_in_request(rest);
            check(s);
            if (s.value && s.value->secret.size() > 1024) __builtin_trap();
            break;
        }
        default: check(rq::audit_filter(query_of(rest))); break;
    }
    return 0;
}
