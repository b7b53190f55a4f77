#include "tiltbench/daemon/requests.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <nlohmann/json.hpp>

#include "tiltbench/db/text.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/core/json_reader.hpp"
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
    // A key given twice: nlohmann keeps the last silently, the client meant one of them.
    if (const auto twice = tiltbench::json::duplicate_keys(body); !twice.empty()) {
        error = "the request body gives a key twice: " + twice.front();
        code = "bad_request";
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

std::optional<double> number_of(std::string_view text) {
    if (text.empty() || text.size() > 40) return std::nullopt;
    const std::string t(text);
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(t.c_str(), &end);
    if (end != t.c_str() + t.size() || errno == ERANGE || !std::isfinite(v)) return std::nullopt;
    return v;
}

std::optional<std::int64_t> id_of(std::string_view s) {
    if (s.empty() || s.size() > kMaxIdDigits || s.find_first_not_of("0123456789") != std::string_view::npos)
        return std::nullopt;
    std::int64_t v = 0;
    for (char c : s) v = v * 10 + (c - '0');
    return v;
}

namespace {
bool j_has(const tiltbench::json::ObjectReader& r, const char* key) {
    const auto it = r.json().find(key);
    return it != r.json().end() && it->is_string();
}
// The fields a sweep and a campaign share: devices, lot, part, profile, operator, verdict, calibration override.
void read_sweep_fields(tiltbench::json::ObjectReader& r, SweepRequest& rq, std::vector<std::string>& errors) {
    // {"A": "SN1", "G": "SN7"}: each serial in the slot named; ["SN1", null, "SN3"]: in slot order, null leaving one empty.
    r.known("devices");
    const auto it = r.json().find("devices");
    if (it == r.json().end()) {
        errors.push_back("devices: is required");
    } else if (it->is_object()) {
        for (const auto& [slot, serial] : it->items()) {
            if (!serial.is_string() || serial.get<std::string>().empty()) {
                errors.push_back("devices." + slot + ": must be a serial (a non-empty string), not " +
                                 (serial.is_string() ? std::string("an empty one") : std::string(serial.type_name())));
                continue;
            }
            rq.slots.push_back(slot);
            rq.devices.push_back(db::normalised_text(serial.get<std::string>()));
        }
    } else if (it->is_array()) {
        for (std::size_t i = 0; i < it->size(); ++i) {
            const auto& d = (*it)[i];
            if (d.is_null()) rq.devices.emplace_back();  // this slot stays empty
            else if (!d.is_string() || d.get<std::string>().empty())
                errors.push_back("devices[" + std::to_string(i) + "]: must be a serial (a non-empty string) or null (an empty slot)");
            else rq.devices.push_back(db::normalised_text(d.get<std::string>()));
        }
    } else {
        errors.push_back(std::string("devices: must be an object of slot: serial ({\"A\": \"SN1\"}) or an array in slot order, not ") +
                         it->type_name());
    }
    // What a person typed, trimmed and in NFC (db/text.hpp); the store refuses what breaks the rule, naming it.
    rq.lot = db::normalised_text(r.string("lot", true));
    rq.part_number = db::normalised_text(r.string("part_number", true));
    rq.profile = r.string("profile", false);
    rq.operator_name = db::normalised_text(r.string("operator", false));
    rq.verdict = r.boolean("verdict", true);
    rq.calibration_override = db::normalised_text(r.string("calibration_override", false));
    if (rq.calibration_override.size() > 1024) errors.push_back("calibration_override: at most 1024 bytes");
    rq.customer = db::normalised_text(r.string("customer", false));
    rq.received_date = r.string("received_date", false);
    rq.item_condition = db::normalised_text(r.string("item_condition", false));
    if (rq.item_condition.size() > 1024) errors.push_back("item_condition: at most 1024 bytes");
    if (!rq.received_date.empty() && !calendar_date(rq.received_date))
        errors.push_back("received_date: '" + rq.received_date.substr(0, 40) + "' is not a date YYYY-MM-DD");
    const auto rule = [&](const std::string& path, const std::string& v, db::TextKind kind) {
        if (const auto problem = db::text_problem(v, kind)) errors.push_back(path + ": " + *problem);
    };
    for (std::size_t i = 0; i < rq.devices.size(); ++i)
        rule(rq.slots.empty() ? "devices[" + std::to_string(i) + "]" : "devices." + rq.slots[i], rq.devices[i], db::TextKind::name);
    if (j_has(r, "lot") && rq.lot.empty()) errors.push_back("lot: is empty (or only spaces)");
    if (j_has(r, "part_number") && rq.part_number.empty()) errors.push_back("part_number: is empty (or only spaces)");
    rule("lot", rq.lot, db::TextKind::name);
    rule("part_number", rq.part_number, db::TextKind::name);
    rule("operator", rq.operator_name, db::TextKind::text);
    rule("calibration_override", rq.calibration_override, db::TextKind::text);
    rule("customer", rq.customer, db::TextKind::text);
    rule("item_condition", rq.item_condition, db::TextKind::text);
}
}  // namespace

Parsed<SweepRequest> sweep_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<SweepRequest>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    SweepRequest rq;
    read_sweep_fields(r, rq, errors);
    rq.orientation_deg = static_cast<int>(r.integer_in("orientation", false, 0, 0, 270));
    if (j->contains("partner")) rq.partner_run = r.integer_in("partner", false, 0, 1, kMaxPageOffset);
    r.reject_unknown();
    if (!errors.empty()) return refuse<SweepRequest>(joined(errors));
    return {rq, "", ""};
}

Parsed<CampaignRequest> campaign_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<CampaignRequest>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    CampaignRequest rq;
    read_sweep_fields(r, rq.sweep, errors);
    if (const auto* o = r.array("orientations", true))
        for (std::size_t i = 0; i < o->size(); ++i) {
            if (!(*o)[i].is_number_integer()) errors.push_back("orientations[" + std::to_string(i) + "]: must be a whole number of degrees");
            else rq.orientations_deg.push_back((*o)[i].get<int>());
        }
    r.reject_unknown();
    if (errors.empty())
        if (const auto problem = campaign_orientations_problem(rq.orientations_deg); !problem.empty())
            errors.push_back("orientations: " + problem);
    if (!errors.empty()) return refuse<CampaignRequest>(joined(errors));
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

Parsed<Review> review_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<Review>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    Review rv;
    rv.accept = r.choice("decision", true, "", {"accept", "reject"}) == "accept";
    rv.note = r.string("note", false);
    r.reject_unknown();
    if (rv.note.size() > 1024) errors.push_back("note: at most 1024 bytes");
    if (errors.empty() && !rv.accept && rv.note.empty()) errors.push_back("note: say why the result is rejected");
    if (!errors.empty()) return refuse<Review>(joined(errors));
    return {rv, "", ""};
}

std::string password_problem(const std::string& p) {
    if (p.size() < 8) return "a password needs at least 8 bytes (this one has " + std::to_string(p.size()) + ")";
    if (p.size() > 1024) return "a password has at most 1024 bytes";
    if (p.find('\0') != std::string::npos) return "a password cannot hold a NUL character";
    return "";
}

std::string pin_problem(const std::string& pin) {
    if (pin.size() < 4 || pin.size() > 8) return "a PIN is 4 to 8 digits (this one has " + std::to_string(pin.size()) + " characters)";
    for (const char c : pin)
        if (c < '0' || c > '9') return "a PIN is digits only";
    return "";
}

Parsed<NewUser> new_user_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<NewUser>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    NewUser u;
    u.name = db::normalised_text(r.string("name", true));
    u.role = db::role_from(r.choice("role", true, "operator", {"operator", "engineer", "admin"})).value_or(db::Role::operator_);
    u.password = r.string("password", true);
    u.pin = r.string("pin", false);
    u.full_name = db::normalised_text(r.string("full_name", false));
    r.reject_unknown();
    if (errors.empty()) {
        if (const auto p = password_problem(u.password); !p.empty()) errors.push_back("password: " + p);
        if (!u.pin.empty())
            if (const auto p = pin_problem(u.pin); !p.empty()) errors.push_back("pin: " + p);
        if (u.name == "token-file") errors.push_back("name: token-file is the token file's own name in the records");
    }
    if (!errors.empty()) return refuse<NewUser>(joined(errors));
    return {u, "", ""};
}

Parsed<Signing> signing_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<Signing>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    Signing s;
    s.meaning = db::signature_meaning(r.choice("meaning", true, "reviewed", {"reviewed", "approved", "rejected"}))
                    .value_or(db::SignatureMeaning::reviewed);
    s.password = r.string("password", true);
    s.comment = db::normalised_text(r.string("comment", false));
    r.reject_unknown();
    if (s.comment.size() > 1024) errors.push_back("comment: at most 1024 bytes");
    if (errors.empty() && s.meaning == db::SignatureMeaning::rejected && s.comment.empty())
        errors.push_back("comment: say why it is rejected");
    if (!errors.empty()) return refuse<Signing>(joined(errors));
    return {s, "", ""};
}

Parsed<Secrets> secrets_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<Secrets>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    Secrets s;
    if (j->contains("password")) s.password = r.string("password", true);
    if (j->contains("pin")) s.pin = r.string("pin", true);
    r.reject_unknown();
    if (errors.empty() && !s.password && !s.pin) errors.push_back("(top level): give \"password\", \"pin\" or both");
    if (errors.empty() && s.password)
        if (const auto p = password_problem(*s.password); !p.empty()) errors.push_back("password: " + p);
    if (errors.empty() && s.pin && !s.pin->empty())
        if (const auto p = pin_problem(*s.pin); !p.empty()) errors.push_back("pin: " + p);
    if (!errors.empty()) return refuse<Secrets>(joined(errors));
    return {s, "", ""};
}

Parsed<std::string> token_request(std::string_view body) {
    if (body.empty()) return {std::string(), "", ""};
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<std::string>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    auto label = db::normalised_text(r.string("label", false));
    r.reject_unknown();
    if (label.size() > db::kMaxTextBytes) errors.push_back("label: at most " + std::to_string(db::kMaxTextBytes) + " bytes");
    if (!errors.empty()) return refuse<std::string>(joined(errors));
    return {label, "", ""};
}

Parsed<SignIn> sign_in_request(std::string_view body) {
    std::string error, code = "bad_request";
    const auto j = object_body(body, error, code);
    if (!j) return refuse<SignIn>(error, code);
    std::vector<std::string> errors;
    tiltbench::json::ObjectReader r(*j, "", errors);
    SignIn s;
    s.name = db::normalised_text(r.string("name", true));
    const bool has_pin = j->contains("pin"), has_password = j->contains("password");
    if (has_pin == has_password) {
        r.known("pin");
        r.known("password");
        errors.push_back("(top level): give \"password\" or \"pin\" (one of them)");
    } else {
        s.pin = has_pin;
        s.secret = r.string(has_pin ? "pin" : "password", true);
    }
    r.reject_unknown();
    if (s.secret.size() > 1024) errors.push_back(std::string(s.pin ? "pin" : "password") + ": at most 1024 bytes");
    if (!errors.empty()) return refuse<SignIn>(joined(errors));
    return {s, "", ""};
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

std::optional<std::string> utc_bound(const std::string& v, bool until) {
    static constexpr std::string_view kLatest = "9999-99-99T99:99:99.999Z";  // above any time it is a prefix of
    if (!utc_like(v)) return std::nullopt;
    return until ? v + std::string(kLatest.substr(v.size())) : v;
}

namespace {

// A query parameter that is a plain value (no control characters), at most kMaxQueryValueBytes.
bool text_param(const Query& query, const char* key, std::string& out, std::string& error) {
    const auto v = query(key);
    if (!v) return true;
    if (v->size() > kMaxQueryValueBytes) {
        error = std::string(key) + " is longer than " + std::to_string(kMaxQueryValueBytes) + " bytes";
        return false;
    }
    for (unsigned char c : *v)
        if (c < 0x20 || c == 0x7F) {
            error = std::string(key) + " contains a control character";
            return false;
        }
    out = *v;
    return true;
}

bool range_params(const Query& query, db::DateRange& range, std::string& error) {
    const std::pair<const char*, const char*> keys[] = {{"since", "from"}, {"until", "to"}};
    for (const auto& [key, old] : keys) {
        auto v = query(key);
        const char* name = key;
        if (!v) {
            v = query(old);
            name = old;
        }
        if (!v) continue;
        const bool until = std::string_view(key) == "until";
        const auto bound = utc_bound(*v, until);
        if (!bound) {
            error = std::string(name) + " must be a UTC time like 2026-12-15 or 2026-12-15T03:04:05.000Z";
            return false;
        }
        (until ? range.to_utc : range.from_utc) = *bound;
    }
    return true;
}

bool limit_param(const Query& query, std::int64_t& limit, std::string& error) {
    if (const auto v = query("limit")) {
        const auto n = id_of(*v);
        if (!n || *n < 1 || *n > kMaxPageLimit) {
            error = "limit must be a whole number from 1 to " + std::to_string(kMaxPageLimit);
            return false;
        }
        limit = *n;
    }
    return true;
}

bool id_param(const Query& query, const char* key, std::int64_t& id, std::string& error) {
    if (const auto v = query(key)) {
        const auto n = id_of(*v);
        if (!n || *n < 1) {
            error = std::string(key) + " must be an id, a whole number from 1";
            return false;
        }
        id = *n;
    }
    return true;
}

}  // namespace

Parsed<LotQuery> lot_query(const Query& query) {
    LotQuery q;
    q.estimators.assign(std::begin(est::kResultNames), std::end(est::kResultNames));
    if (const auto e = query("estimator")) {
        bool known = false;
        for (const char* name : est::kResultNames) known = known || *e == name;
        if (!known)
            return refuse<LotQuery>("unknown estimator '" + e->substr(0, kMaxQueryValueBytes) + "' (one of " +
                                    joined(q.estimators) + ")");
        q.estimators = {*e};
    }
    if (query("k"))
        return refuse<LotQuery>("k (outliers beyond k standard deviations) is gone: outliers are found by the robust "
                                "modified z-score; give its threshold as z (default 3.5)");
    if (const auto k = query("z")) {
        double v = -1;
        std::size_t used = 0;
        try {
            v = std::stod(*k, &used);
        } catch (const std::exception&) {
            v = -1;
        }
        if (used != k->size() || !(v > 0 && v < 100)) return refuse<LotQuery>("z must be a number in (0, 100)");
        q.outlier_z = v;
    }
    std::string error;
    if (!range_params(query, q.range, error)) return refuse<LotQuery>(error);
    return {q, "", ""};
}

Parsed<db::RunFilter> run_filter(const Query& query) {
    db::RunFilter f;
    std::string error;
    if (!text_param(query, "lot", f.lot, error) || !text_param(query, "device", f.device, error) ||
        !text_param(query, "part", f.part_number, error) || !text_param(query, "station", f.station, error) ||
        !text_param(query, "state", f.state, error) || !range_params(query, f.range, error) ||
        !id_param(query, "before", f.before_id, error) || !limit_param(query, f.limit, error))
        return refuse<db::RunFilter>(error);
    static const char* kStates[] = {"running", "interrupted", "failed", "aborted", "completed"};
    if (!f.state.empty() && std::find(std::begin(kStates), std::end(kStates), f.state) == std::end(kStates))
        return refuse<db::RunFilter>("state must be one of running, interrupted, failed, aborted, completed");
    return {f, "", ""};
}

Parsed<DeviceQuery> device_query(const Query& query) {
    DeviceQuery q;
    std::string error;
    if (!text_param(query, "prefix", q.prefix, error) || !text_param(query, "after", q.after, error) ||
        !limit_param(query, q.limit, error))
        return refuse<DeviceQuery>(error);
    return {q, "", ""};
}

Parsed<db::LotFilter> lot_filter(const Query& query) {
    db::LotFilter f;
    std::string error;
    const auto p = page(query);
    if (!p.value) return refuse<db::LotFilter>(p.error);
    f.page = *p.value;
    if (!text_param(query, "part", f.part_number, error) || !range_params(query, f.range, error))
        return refuse<db::LotFilter>(error);
    return {f, "", ""};
}

Parsed<db::AuditFilter> audit_filter(const Query& query) {
    db::AuditFilter f;
    std::string error;
    std::int64_t run = 0;
    if (!range_params(query, f.range, error) || !id_param(query, "run", run, error) ||
        !id_param(query, "before", f.before_id, error) || !limit_param(query, f.limit, error))
        return refuse<db::AuditFilter>(error);
    if (run) f.run_id = run;
    return {f, "", ""};
}

}  // namespace tiltbench::daemon::requests
