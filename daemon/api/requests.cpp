#include "tiltbench/daemon/requests.hpp"

#include <cmath>
#include <nlohmann/json.hpp>

#include "tiltbench/drivers/json_reader.hpp"
#include "tiltbench/estimators/result.hpp"

namespace tiltbench::daemon::requests {

namespace {

constexpr std::size_t kMaxIdDigits = 18;  // below 2^63

template <class T>
Parsed<T> refuse(std::string why, std::string code = "bad_request") {
    Parsed<T> p;
    p.error = std::move(why);
    p.code = std::move(code);
    return p;
}

std::string joined(const std::vector<std::string>& errors) {
    std::string all;
    for (const auto& e : errors) all += (all.empty() ? "" : "; ") + e;
    return all;
}

// A JSON object body, or why not.
std::optional<nlohmann::json> object_body(std::string_view body, std::string& error, std::string& code) {
    auto j = nlohmann::json::parse(body, nullptr, false);
    if (j.is_discarded()) {
        error = "the request body is not valid JSON";
        code = "malformed_json";
        return std::nullopt;
    }
    if (!j.is_object()) {
        error = "the request body must be a JSON object";
        return std::nullopt;
    }
    return j;
}

// ISO 8601 UTC as the store writes it, or a prefix of it: "2026-12-15",
// "2026-12-15T03:04:05.678Z". Digits and separators only.
bool utc_like(const std::string& v) {
    static constexpr std::string_view kShape = "dddd-dd-ddTdd:dd:dd.dddZ";
    if (v.size() < 4 || v.size() > kShape.size()) return false;
    for (std::size_t i = 0; i < v.size(); ++i) {
        const char want = kShape[i];
        if (want == 'd' ? !(v[i] >= '0' && v[i] <= '9') : v[i] != want) return false;
    }
    return true;
}

}  // namespace

std::optional<std::int64_t> id_of(std::string_view s) {
    if (s.empty() || s.size() > kMaxIdDigits || s.find_first_not_of("0123456789") != std::string_view::npos)
        return std::nullopt;
    std::int64_t v = 0;
    for (char c : s) v = v * 10 + (c - '0');
    return v;
}

Parsed<SweepRequest> sweep_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<SweepRequest>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    SweepRequest rq;
    if (const auto* devices = r.array("devices", true))
        for (std::size_t i = 0; i < devices->size(); ++i) {
            if (!(*devices)[i].is_string()) errors.push_back("devices[" + std::to_string(i) + "]: must be a string");
            else rq.devices.push_back((*devices)[i].get<std::string>());
        }
    rq.lot = r.string("lot", true);
    rq.part_number = r.string("part_number", true);
    rq.profile = r.string("profile", false);
    rq.operator_name = r.string("operator", false);
    rq.orientation_deg = static_cast<int>(r.integer_in("orientation", false, 0, 0, 270));
    if (j->contains("partner")) rq.partner_run = r.integer_in("partner", false, 0, 1, kMaxPageOffset);
    r.reject_unknown();
    if (!errors.empty()) return refuse<SweepRequest>(joined(errors));
    return {rq, "", ""};
}

Parsed<std::string> prompt_action(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<std::string>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    auto action = r.choice("action", true, "", {"done", "abort"});
    r.reject_unknown();
    if (!errors.empty()) return refuse<std::string>(joined(errors));
    return {action, "", ""};
}

Parsed<db::Page> page(const Query& query) {
    db::Page p{kDefaultPageLimit, 0};
    if (const auto v = query("limit")) {
        const auto n = id_of(*v);
        if (!n || *n < 1 || *n > kMaxPageLimit)
            return refuse<db::Page>("limit must be a whole number from 1 to " + std::to_string(kMaxPageLimit));
        p.limit = *n;
    }
    if (const auto v = query("offset")) {
        const auto n = id_of(*v);
        if (!n || *n > kMaxPageOffset)
            return refuse<db::Page>("offset must be a whole number from 0 to " + std::to_string(kMaxPageOffset));
        p.offset = *n;
    }
    return {p, "", ""};
}

Parsed<LotQuery> lot_query(const Query& query) {
    LotQuery q;
    q.estimators.assign(std::begin(est::kEstimatorNames), std::end(est::kEstimatorNames));
    if (const auto e = query("estimator")) {
        bool known = false;
        for (const char* name : est::kEstimatorNames) known = known || *e == name;
        if (!known)
            return refuse<LotQuery>("unknown estimator '" + e->substr(0, kMaxQueryValueBytes) + "' (one of " +
                                    joined(q.estimators) + ")");
        q.estimators = {*e};
    }
    if (const auto k = query("k")) {
        double v = -1;
        std::size_t used = 0;
        try {
            v = std::stod(*k, &used);
        } catch (const std::exception&) {
            v = -1;
        }
        if (used != k->size() || !(v > 0 && v < 100)) return refuse<LotQuery>("k must be a number in (0, 100)");
        q.outlier_k = v;
    }
    for (const char* key : {"from", "to"}) {
        const auto v = query(key);
        if (!v) continue;
        if (!utc_like(*v))
            return refuse<LotQuery>(std::string(key) + " must be a UTC time like 2026-12-15 or 2026-12-15T03:04:05.000Z");
        (std::string(key) == "from" ? q.range.from_utc : q.range.to_utc) = *v;
    }
    return {q, "", ""};
}

}  // namespace tiltbench::daemon::requests
