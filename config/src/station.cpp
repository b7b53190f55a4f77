#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <set>
#include <string_view>

#include "tiltbench/config/config.hpp"
#include "tiltbench/config/stackup.hpp"
#include "tiltbench/db/text.hpp"
#include "tiltbench/core/format.hpp"
#include "tiltbench/core/json_reader.hpp"
#include "tiltbench/drivers/registry.hpp"
#include "tiltbench/estimators/result.hpp"

namespace tiltbench::config {

namespace {

using nlohmann::json;
using tiltbench::json::ObjectReader;

constexpr std::size_t kMaxAngles = 100000;
constexpr std::size_t kMinAngles = 5;
constexpr std::size_t kMaxDuts = 8;
constexpr double kSameAngleDeg = 1e-9;

const std::vector<std::string> kEstimatorNames(std::begin(est::kEstimatorNames), std::end(est::kEstimatorNames));

// A name the records keep (station, fixture, slot, part number, profile)
// under their one text rule (db/text.hpp), refused here with its JSON path
// rather than at the first write of a run.
void check_name(ObjectReader& r, const std::string& key, const std::string& value) {
    if (!r.valid() || !r.json().contains(key) || !r.json()[key].is_string()) return;  // missing or mistyped: said already
    if (value.empty()) return r.error(r.path(key), "must not be empty");
    if (const auto problem = db::text_problem(value, db::TextKind::name)) r.error(r.path(key), *problem);
}

// Angles from:  "ranges": [{"from_deg", "to_deg", "step_deg"}], "dense": [...same],
// "angles_deg": [..]. Sorted and de-duplicated; "direction": descending reverses.
std::vector<double> expand_angles(ObjectReader& r, std::vector<std::string>& errors) {
    std::vector<double> a;
    for (const char* key : {"ranges", "dense"}) {
        const json* list = r.array(key, false);
        for (std::size_t i = 0; list && i < list->size(); ++i) {
            ObjectReader z((*list)[i], r.path(key) + "[" + std::to_string(i) + "]", errors);
            const double from = z.number_in("from_deg", true, 0, -360, 360);
            const double to = z.number_in("to_deg", true, 0, -360, 360);
            const double step = z.number_in("step_deg", true, 1, 1e-4, 360);
            z.reject_unknown();
            if (!z.valid()) continue;
            if (to < from) {
                z.error(z.path("to_deg"), "must not be below from_deg");
                continue;
            }
            const double n = std::floor((to - from) / step + 1e-9) + 1;
            if (n > static_cast<double>(kMaxAngles)) {
                z.error(z.path("step_deg"), "gives more than 100000 angles");
                continue;
            }
            for (long k = 0; k < static_cast<long>(n); ++k) a.push_back(from + static_cast<double>(k) * step);
        }
    }
    if (const json* list = r.array("angles_deg", false)) {
        for (std::size_t i = 0; i < list->size(); ++i) {
            const auto& v = (*list)[i];
            if (!v.is_number() || !(std::fabs(v.get<double>()) <= 360.0))
                r.error(r.path("angles_deg") + "[" + std::to_string(i) + "]", "must be a number of degrees in [-360, 360]");
            else
                a.push_back(v.get<double>());
        }
    }
    std::sort(a.begin(), a.end());
    a.erase(std::unique(a.begin(), a.end(), [](double x, double y) { return std::fabs(x - y) < kSameAngleDeg; }), a.end());
    if (r.choice("direction", false, "ascending", {"ascending", "descending"}) == "descending") std::reverse(a.begin(), a.end());
    return a;
}

Profile parse_profile(const json& j, const std::string& path, std::vector<std::string>& errors) {
    ObjectReader r(j, path, errors);
    Profile p;
    p.name = r.string("name", true);
    check_name(r, "name", p.name);
    p.angles_deg = expand_angles(r, errors);
    if (const json* s = r.object("settle", false)) {
        ObjectReader sr(*s, r.path("settle"), errors);
        p.settle.window_s = sr.number_in("window_s", false, p.settle.window_s, 0.0, 600);
        p.settle.max_deviation_deg = sr.number_in("max_deviation_deg", false, p.settle.max_deviation_deg, 0.0, 10);
        p.settle.max_drift_deg_per_s = sr.number_in("max_drift_deg_per_s", false, p.settle.max_drift_deg_per_s, 0.0, 10);
        p.settle.timeout_s = sr.number_in("timeout_s", false, p.settle.timeout_s, 0.001, 3600);
        p.settle.vibration_limit_deg =
            sr.number_in("vibration_limit_deg", false, 3.0 * p.settle.max_deviation_deg, 0.0, 10);
        sr.reject_unknown();
    }
    p.samples_per_point = static_cast<int>(r.integer_in("samples_per_point", false, p.samples_per_point, 1, 100000));
    p.point_timeout_s = r.number_in("point_timeout_s", false, p.point_timeout_s, 0.001, 86400);
    p.sweep_timeout_s = r.number_in("sweep_timeout_s", false, p.sweep_timeout_s, 1.0, 7 * 86400.0);
    if (j.is_object() && j.contains("move_speed_deg_per_s"))
        p.move_speed_deg_per_s = r.number_in("move_speed_deg_per_s", true, 1.0, 0.001, 10000.0);
    r.reject_unknown();
    if (r.valid() && p.angles_deg.size() < kMinAngles)
        r.error(r.path("ranges"), "the profile has " + std::to_string(p.angles_deg.size()) + " angle(s); at least 5 are needed");
    return p;
}


}  // namespace

const char* to_string(Quantity q) {
    switch (q) {
        case Quantity::E: return "E";
        case Quantity::magnitude: return "magnitude";
        case Quantity::max_component: return "max_component";
    }
    return "?";
}

const char* to_string(Plan p) {
    switch (p) {
        case Plan::single: return "single";
        case Plan::reversal: return "reversal";
        case Plan::two_axis: return "two_axis";
    }
    return "?";
}

namespace {

json identity_json(const Identity& id) {
    json j = {{"model", id.model},           {"serial", id.serial},           {"calibration_due", id.calibration_due},
              {"calibration_u_deg", id.calibration_u_deg}, {"calibration_k", id.calibration_k},
              {"resolution_deg", id.resolution_deg}, {"zero_tolerance_deg", id.zero_tolerance_deg},
              {"noise_deg", id.noise_deg}};
    // Only when given: an older run's config hash stays what it was.
    if (!id.certificate.empty()) j["certificate"] = id.certificate;
    if (!id.calibrated_by.empty()) j["calibrated_by"] = id.calibrated_by;
    return j;
}

json laboratory_json(const Laboratory& l) {
    json j = {{"name", l.name}, {"address", l.address}, {"procedure", {{"id", l.procedure_id}, {"version", l.procedure_version}}}};
    if (!l.accreditation.empty()) j["accreditation"] = l.accreditation;
    return j;
}

json profile_json(const Profile& p) {
    json j = {{"name", p.name},
            {"angles_deg", p.angles_deg},
            {"settle",
             {{"window_s", p.settle.window_s},
              {"max_deviation_deg", p.settle.max_deviation_deg},
              {"max_drift_deg_per_s", p.settle.max_drift_deg_per_s},
              {"timeout_s", p.settle.timeout_s},
              {"vibration_limit_deg", p.settle.vibration_limit_deg}}},
            {"samples_per_point", p.samples_per_point},
            {"point_timeout_s", p.point_timeout_s},
            {"sweep_timeout_s", p.sweep_timeout_s}};
    if (p.move_speed_deg_per_s) j["move_speed_deg_per_s"] = *p.move_speed_deg_per_s;
    return j;
}

}  // namespace

// Why a libpq connection string may not be in a config: it holds a
// password (keyword form `password=...`, or a URI's `user:secret@` or
// `?password=`); "" when it holds none. An empty one names no database.
// Scanned by hand, in one pass: std::regex recurses per character and a
// long string would overflow the stack.
std::string password_in(const std::string& conninfo) {
    if (conninfo.find_first_not_of(" \t") == std::string::npos) return "must name the lab database, not be empty";
    const std::string_view c(conninfo);
    const auto scheme = c.find("://");
    const bool uri = scheme != std::string_view::npos && (c.rfind("postgresql://", 0) == 0 || c.rfind("postgres://", 0) == 0);
    bool holds = false;
    if (uri) {
        // The authority (up to the path or the query); its user info is what comes before the last '@'.
        const auto from = scheme + 3;
        const auto end = c.find_first_of("/?", from);
        const auto authority = c.substr(from, end == std::string_view::npos ? std::string_view::npos : end - from);
        const auto at = authority.rfind('@');
        holds = at != std::string_view::npos && authority.substr(0, at).find(':') != std::string_view::npos;
        if (const auto q = c.find('?'); q != std::string_view::npos)
            for (auto p = c.find("password=", q); p != std::string_view::npos; p = c.find("password=", p + 1))
                holds = holds || c[p - 1] == '?' || c[p - 1] == '&';
    } else {
        // A keyword "password" at the start or after white space, then optional spaces and '='.
        for (auto p = c.find("password"); p != std::string_view::npos && !holds; p = c.find("password", p + 1)) {
            if (p > 0 && !std::isspace(static_cast<unsigned char>(c[p - 1]))) continue;
            auto q = p + 8;
            while (q < c.size() && std::isspace(static_cast<unsigned char>(c[q]))) ++q;
            holds = q < c.size() && c[q] == '=';
        }
    }
    if (holds)
        return "holds a password; a config is no place for one: put it in the service user's ~/.pgpass or in the file "
               "PGPASSFILE names (systemd: Environment=PGPASSFILE=...), and leave it out of the connection string";
    return "";
}

const Profile* Station::profile(const std::string& n) const {
    for (const auto& p : profiles)
        if (p.name == n) return &p;
    return nullptr;
}

const SpecLimit* Station::limit(const std::string& part_number) const {
    for (const auto& l : limits)
        if (l.part_number == part_number) return &l;
    return nullptr;
}

namespace {

// ---- load_station's steps: each reads one block of the config into the
// station, every error with its JSON path into `errors`.

void read_replication(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    if (const json* rep = r.object("replication", false)) {
        ObjectReader rr(*rep, "replication", errors);
        s.replication.postgresql = rr.string("postgresql", true);
        s.replication.timeout_s = rr.number_in("timeout_s", false, s.replication.timeout_s, 1.0, 300.0);
        s.replication.batch_rows = rr.integer_in("batch_rows", false, s.replication.batch_rows, 1, 1000000);
        rr.reject_unknown();
        if (const auto why = rep->contains("postgresql") ? password_in(s.replication.postgresql) : ""; !why.empty())
            errors.push_back(rr.path("postgresql") + ": " + why);
    }
}

std::vector<std::string> read_events(ObjectReader& r, std::vector<std::string>& errors) {
    std::vector<std::string> out;
    const json* list = r.array("events", false);
    if (!list) return out;
    for (std::size_t i = 0; i < list->size(); ++i) {
        const auto& e = (*list)[i];
        const std::string at = r.path("events") + "[" + std::to_string(i) + "]";
        const bool known = e.is_string() && std::find(std::begin(kEventWords), std::end(kEventWords), e.get<std::string>()) != std::end(kEventWords);
        if (!known) {
            std::string words;
            for (const char* w : kEventWords) words += (words.empty() ? "" : ", ") + std::string(w);
            errors.push_back(at + ": must be one of " + words + ", not " + e.dump());
        } else if (std::find(out.begin(), out.end(), e.get<std::string>()) != out.end()) {
            errors.push_back(at + ": " + e.dump() + " is named twice");
        } else {
            out.push_back(e.get<std::string>());
        }
    }
    if (list->empty()) errors.push_back(r.path("events") + ": is empty (leave it out for every kind)");
    return out;
}

std::string url_problem(const std::string& url) {
    if (url.rfind("http://", 0) != 0 && url.rfind("https://", 0) != 0) return "must begin with http:// or https://";
    const auto host_at = url.find("://") + 3;
    if (host_at >= url.size() || url[host_at] == '/') return "names no host";
    for (const char c : url)
        if (static_cast<unsigned char>(c) <= ' ' || c == 0x7f) return "has a space or control character";
    if (url.find('@') != std::string::npos && url.find('@') < url.find('/', host_at)) return "must not carry a user or password";
    return "";
}

Webhook read_webhook(const json& j, const std::string& at, std::vector<std::string>& errors) {
    Webhook w;
    ObjectReader r(j, at, errors);
    if (!r.valid()) return w;
    w.name = r.string("name", true);
    w.url = r.string("url", true);
    w.secret_file = r.string("secret_file", true);
    w.ca_file = r.string("ca_file", false);
    w.events = read_events(r, errors);
    w.timeout_s = r.number_in("timeout_s", false, w.timeout_s, 0.1, 300.0);
    r.reject_unknown();
    if (j.contains("url") && !w.url.empty())
        if (const auto why = url_problem(w.url); !why.empty()) errors.push_back(r.path("url") + ": " + why);
    return w;
}

Mqtt read_mqtt(const json& j, const std::string& at, std::vector<std::string>& errors) {
    Mqtt m;
    ObjectReader r(j, at, errors);
    if (!r.valid()) return m;
    m.name = r.string("name", false, m.name);
    m.host = r.string("host", true);
    m.port = static_cast<int>(r.integer_in("port", false, m.port, 1, 65535));
    m.topic_prefix = r.string("topic_prefix", false, m.topic_prefix);
    m.client_id = r.string("client_id", false);
    m.username = r.string("username", false);
    m.password_file = r.string("password_file", false);
    m.events = read_events(r, errors);
    m.timeout_s = r.number_in("timeout_s", false, m.timeout_s, 0.1, 300.0);
    m.keepalive_s = static_cast<int>(r.integer_in("keepalive_s", false, m.keepalive_s, 5, 3600));
    if (const json* t = r.object("tls", false)) {
        ObjectReader tr(*t, r.path("tls"), errors);
        m.tls.enabled = true;
        m.tls.ca_file = tr.string("ca_file", false);
        m.tls.cert_file = tr.string("cert_file", false);
        m.tls.key_file = tr.string("key_file", false);
        tr.reject_unknown();
        if (m.tls.cert_file.empty() != m.tls.key_file.empty())
            errors.push_back(tr.path("cert_file") + ": a client certificate needs both cert_file and key_file");
    }
    r.reject_unknown();
    if (m.topic_prefix.empty() || m.topic_prefix.find_first_of("+#") != std::string::npos || m.topic_prefix.back() == '/')
        errors.push_back(r.path("topic_prefix") + ": must be a topic without + or # and not end in /, not '" + m.topic_prefix + "'");
    if (!m.password_file.empty() && m.username.empty())
        errors.push_back(r.path("password_file") + ": a password needs a username");
    return m;
}

void read_publish(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    const json* p = r.object("publish", false);
    if (!p) return;
    ObjectReader pr(*p, "publish", errors);
    auto& out = s.publish;
    out.base_url = pr.string("base_url", false);
    if (!out.base_url.empty()) {
        if (const auto why = url_problem(out.base_url); !why.empty()) errors.push_back(pr.path("base_url") + ": " + why);
        while (!out.base_url.empty() && out.base_url.back() == '/') out.base_url.pop_back();
    }
    out.retry_min_s = pr.number_in("retry_min_s", false, out.retry_min_s, 0.01, 3600.0);
    out.retry_max_s = pr.number_in("retry_max_s", false, out.retry_max_s, 0.01, 86400.0);
    if (out.retry_max_s < out.retry_min_s) errors.push_back(pr.path("retry_max_s") + ": must be at least retry_min_s");
    out.dead_letter_after_s = pr.number_in("dead_letter_after_s", false, out.dead_letter_after_s, 0.0, 365.0 * 86400);
    std::vector<std::string> names;
    const auto named = [&](const std::string& name, const std::string& at) {
        if (const auto why = db::text_problem(name, db::TextKind::name); why && !name.empty()) errors.push_back(at + ": " + *why);
        if (std::find(names.begin(), names.end(), name) != names.end()) errors.push_back(at + ": '" + name + "' names another publisher too");
        names.push_back(name);
    };
    if (const json* hooks = pr.array("webhooks", false))
        for (std::size_t i = 0; i < hooks->size(); ++i) {
            const std::string at = pr.path("webhooks") + "[" + std::to_string(i) + "]";
            out.webhooks.push_back(read_webhook((*hooks)[i], at, errors));
            named(out.webhooks.back().name, at + ".name");
        }
    if (const json* m = pr.object("mqtt", false)) {
        out.mqtt = read_mqtt(*m, pr.path("mqtt"), errors);
        named(out.mqtt->name, pr.path("mqtt") + ".name");
    }
    pr.reject_unknown();
}

// fixture_offset; its bound_deg when given (the default depends on the instruments, read later).
std::optional<double> read_fixture_offset(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    std::optional<double> fixture_bound;
    if (const json* fo = r.object("fixture_offset", false)) {
        ObjectReader fr(*fo, "fixture_offset", errors);
        s.fixture_offset.apply = fr.boolean("apply", s.fixture_offset.apply);
        s.fixture_offset.max_age_days = fr.number_in("max_age_days", false, s.fixture_offset.max_age_days, 0.0, 3650.0);
        if (fo->contains("bound_deg")) fixture_bound = fr.number_in("bound_deg", false, kDefaultFixtureOffsetBoundDeg, 0.0, 10.0);
        fr.reject_unknown();
    }
    return fixture_bound;
}

void read_gravity_check(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    if (const json* g = r.object("gravity_check", false)) {
        ObjectReader gr(*g, "gravity_check", errors);
        s.gravity_check.sensitivity_tolerance =
            gr.number_in("sensitivity_tolerance", false, s.gravity_check.sensitivity_tolerance, 0.0, 1.0);
        s.gravity_check.sigmas = gr.number_in("sigmas", false, s.gravity_check.sigmas, 1.0, 100.0);
        s.gravity_check.flips = gr.boolean("flips", s.gravity_check.flips);
        gr.reject_unknown();
    }
}

// What building the drivers tells of the bench: the accelerometer's channels,
// the inclinometer's axis; each expanded preset by its block's path.
struct DriversRead {
    std::size_t channels = 0;
    std::optional<drv::AngleRange> tilt_range;
    json expanded_presets = json::object();
};

DriversRead read_drivers(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    DriversRead out;
    std::size_t& channels = out.channels;
    std::optional<drv::AngleRange>& tilt_range = out.tilt_range;
    json& expanded_presets = out.expanded_presets;
    // Drivers: built (not opened) to check their blocks and learn the channels.
    if (const json* d = r.object("drivers", true)) {
        ObjectReader dr(*d, "drivers", errors);
        drv::VirtualClock clock;
        drv::BuildContext ctx{clock, s.presets_dir, {}, {}, {}};
        const std::pair<const char*, drv::Role> roles[] = {{"fixture", drv::Role::fixture},
                                                           {"inclinometer", drv::Role::inclinometer},
                                                           {"accelerometer", drv::Role::accelerometer},
                                                           {"environment", drv::Role::environment}};
        for (const auto& [key, role] : roles) {
            const json* block = dr.object(key, role != drv::Role::environment);  // the room sensor is optional
            if (!block) continue;
            auto dev = drv::build_device(role, *block, dr.path(key), ctx, errors);
            if (role == drv::Role::accelerometer && dev) channels = static_cast<drv::Accelerometer*>(dev.get())->channel_count();
            if (role == drv::Role::inclinometer && dev) tilt_range = static_cast<drv::Inclinometer*>(dev.get())->angle_range();
        }
        dr.reject_unknown();
        s.fixture = d->value("fixture", json::object());
        s.inclinometer = d->value("inclinometer", json::object());
        s.accelerometer = d->value("accelerometer", json::object());
        s.environment = d->value("environment", json());
        const auto block_of = [&s](std::string_view key) -> json& {
            return key == "fixture" ? s.fixture : key == "inclinometer" ? s.inclinometer : key == "accelerometer" ? s.accelerometer : s.environment;
        };
        // A block that named a preset is kept as built: the preset's keys in it.
        for (const auto& [key, role] : roles) {
            const auto it = ctx.expanded.find(dr.path(key));
            if (it == ctx.expanded.end()) continue;
            block_of(key) = json::parse(it->second.block_json);
            expanded_presets[it->first] = it->second.preset;
        }
        // Comments are for people: a changed comment is not a changed config (config_hash).
        for (json* block : {&s.fixture, &s.inclinometer, &s.accelerometer, &s.environment})
            if (block->is_object()) tiltbench::json::strip_comments(*block);
    }
    // Informational: which preset each expanded block came from (as stored in
    // an effective config; loading one again accepts it).
    if (const json* ep = r.object("expanded_presets", false))
        if (expanded_presets.empty()) expanded_presets = *ep;
    return out;
}

void read_instruments(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    if (const json* ins = r.object("instruments", false)) {
        ObjectReader ir(*ins, "instruments", errors);
        const std::pair<const char*, Identity*> which[] = {{"inclinometer", &s.inclinometer_identity},
                                                           {"fixture", &s.fixture_identity}};
        for (const auto& [key, id] : which) {
            const json* block = ir.object(key, false);
            if (!block) continue;
            ObjectReader r2(*block, ir.path(key), errors);
            id->model = r2.string("model", false);
            id->serial = r2.string("serial", false);
            id->calibration_due = r2.string("calibration_due", false);
            if (!id->calibration_due.empty() && !calendar_date(id->calibration_due))
                r2.error(r2.path("calibration_due"), "'" + id->calibration_due.substr(0, 40) + "' is not a date YYYY-MM-DD");
            id->calibration_u_deg = r2.number_in("calibration_u_deg", false, 0.0, 0.0, 10.0);
            id->calibration_k = r2.number_in("calibration_k", false, 2.0, 1.0, 10.0);
            id->resolution_deg = r2.number_in("resolution_deg", false, 0.0, 0.0, 10.0);
            id->zero_tolerance_deg = r2.number_in("zero_tolerance_deg", false, 0.0, 0.0, 10.0);
            id->noise_deg = r2.number_in("noise_deg", false, 0.0, 0.0, 10.0);
            id->certificate = r2.string("certificate", false);
            id->calibrated_by = r2.string("calibrated_by", false);
            r2.reject_unknown();
        }
        ir.reject_unknown();
    }
}

// "laboratory": {"name", "address", "accreditation", "procedure": {"id", "version"}}; a name is
// required when the block is given, and a procedure's id with its version.
void read_laboratory(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    const json* lab = r.object("laboratory", false);
    if (!lab) return;
    ObjectReader lr(*lab, "laboratory", errors);
    auto& l = s.laboratory;
    l.name = lr.string("name", true);
    if (lab->contains("name") && l.name.empty()) lr.error(lr.path("name"), "must not be empty");
    l.address = lr.string("address", false);
    l.accreditation = lr.string("accreditation", false);
    if (const json* p = lr.object("procedure", false)) {
        ObjectReader pr(*p, lr.path("procedure"), errors);
        l.procedure_id = pr.string("id", true);
        l.procedure_version = pr.string("version", true);
        pr.reject_unknown();
    }
    lr.reject_unknown();
}

void read_duts(ObjectReader& r, Station& s, std::size_t channels, std::vector<std::string>& errors) {
    if (const json* duts = r.array("duts", true)) {
        std::set<std::string> slots;
        std::set<std::size_t> used;
        if (duts->empty() || duts->size() > kMaxDuts) r.error("duts", "must list 1 to 8 DUT slots, not " + std::to_string(duts->size()));
        for (std::size_t i = 0; i < duts->size(); ++i) {
            const std::string path = "duts[" + std::to_string(i) + "]";
            ObjectReader dr((*duts)[i], path, errors);
            DutSlot slot;
            slot.slot = dr.string("slot", true);
            check_name(dr, "slot", slot.slot);
            slot.channel = static_cast<std::size_t>(dr.integer_in("channel", true, 0, 0, 63));
            slot.nominal_phase_deg = dr.number_in("nominal_phase_deg", false, 0.0, -360, 360);
            dr.reject_unknown();
            if (!dr.valid()) continue;
            if (!slots.insert(slot.slot).second) dr.error(dr.path("slot"), "slot '" + slot.slot + "' is listed twice");
            if (!used.insert(slot.channel).second) dr.error(dr.path("channel"), "channel " + std::to_string(slot.channel) + " belongs to another slot");
            if (channels > 0 && slot.channel >= channels)
                dr.error(dr.path("channel"), "the accelerometer has " + std::to_string(channels) + " channel(s) (0 to " +
                                                 std::to_string(channels - 1) + ")");
            s.duts.push_back(slot);
        }
    }
}

void read_profiles(ObjectReader& r, Station& s, const std::optional<drv::AngleRange>& tilt_range, std::vector<std::string>& errors) {
    if (const json* profiles = r.array("profiles", true)) {
        std::set<std::string> names;
        if (profiles->empty()) r.error("profiles", "must list at least one profile");
        for (std::size_t i = 0; i < profiles->size(); ++i) {
            const std::string path = "profiles[" + std::to_string(i) + "]";
            auto p = parse_profile((*profiles)[i], path, errors);
            if (!p.name.empty() && !names.insert(p.name).second) errors.push_back(path + ".name: profile '" + p.name + "' is listed twice");
            s.profiles.push_back(std::move(p));
        }
    }
    // A profile the inclinometer's axis cannot read: refused, not a sweep whose
    // far points read folded or saturated angles.
    if (tilt_range)
        for (std::size_t i = 0; i < s.profiles.size(); ++i) {
            const auto& a = s.profiles[i].angles_deg;
            if (a.empty()) continue;
            const auto [lo, hi] = std::minmax_element(a.begin(), a.end());
            if (*lo >= tilt_range->min_deg && *hi <= tilt_range->max_deg) continue;
            char buf[320];
            std::snprintf(buf, sizeof buf,
                          "the profile's angles %+.1f to %+.1f deg leave what the inclinometer's axis reads (%+.1f to %+.1f "
                          "deg, drivers.inclinometer.angle_range_deg): use an axis that covers the sweep, or keep the "
                          "profile within it",
                          *lo, *hi, tilt_range->min_deg, tilt_range->max_deg);
            errors.push_back("profiles[" + std::to_string(i) + "]: " + buf);
        }
    s.default_profile = r.string("default_profile", false, s.profiles.empty() ? "" : s.profiles.front().name);
    if (!s.profiles.empty() && !s.profile(s.default_profile))
        r.error("default_profile", "no profile named '" + s.default_profile + "'");
}

void read_limits(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    if (const json* limits = r.array("limits", false)) {
        std::set<std::string> parts;
        for (std::size_t i = 0; i < limits->size(); ++i) {
            ObjectReader lr((*limits)[i], "limits[" + std::to_string(i) + "]", errors);
            SpecLimit l;
            l.part_number = lr.string("part_number", true);
            check_name(lr, "part_number", l.part_number);
            l.max_abs_misalignment_deg = lr.number_in("max_abs_misalignment_deg", true, 1.0, 0.0, 45.0);
            l.estimator = lr.choice("estimator", false, l.estimator, kEstimatorNames);
            l.verdict_rule = lr.choice("verdict_rule", false, l.verdict_rule, {"simple", "guard_band"});
            const auto q = lr.choice("quantity", false, "E", {"E", "magnitude", "max_component"});
            l.quantity = q == "magnitude" ? Quantity::magnitude : q == "max_component" ? Quantity::max_component : Quantity::E;
            const auto plan = lr.choice("plan", false, l.quantity == Quantity::E ? "single" : "two_axis",
                                        {"single", "reversal", "two_axis"});
            l.plan = plan == "reversal" ? Plan::reversal : plan == "two_axis" ? Plan::two_axis : Plan::single;
            if (l.quantity != Quantity::E && l.plan != Plan::two_axis)
                lr.error(lr.path("plan"), std::string("a part judged by its ") + to_string(l.quantity) +
                                              " needs both axes: its plan is two_axis (a 0/90/180/270 campaign), not " + plan);
            if (const json* st = lr.object("stackup", false)) {
                auto parsed = parse_stackup(st->dump());
                for (const auto& e : parsed.errors) errors.push_back(lr.path("stackup") + ": " + e);
                if (parsed.ok() && !parsed.layers.empty()) {
                    l.stackup_rss_deg = est::stackup(parsed.layers).rss_deg;
                    l.stackup = *st;
                }
            }
            l.approval_required = lr.choice("approval", false, "none", {"none", "required"}) == "required";
            lr.reject_unknown();
            if (lr.valid() && !parts.insert(l.part_number).second)
                lr.error(lr.path("part_number"), "part number '" + l.part_number + "' has two limits");
            s.limits.push_back(l);
        }
    }
}

void read_api(ObjectReader& r, Station& s, std::vector<std::string>& errors) {
    if (const json* api = r.object("api", false)) {
        ObjectReader ar(*api, "api", errors);
        s.api.listen_address = ar.string("listen", false, s.api.listen_address);
        s.api.port = static_cast<int>(ar.integer_in("port", false, s.api.port, 1, 65535));
        s.api.token_file = ar.string("token_file", false, s.api.token_file);
        s.api.open_reads = ar.boolean("open_reads", s.api.open_reads);
        s.api.max_body_bytes = static_cast<std::size_t>(ar.integer_in("max_body_bytes", false, 64 * 1024, 1024, 16 << 20));
        s.api.header_timeout_s = ar.number_in("header_timeout_s", false, s.api.header_timeout_s, 0.1, 600);
        s.api.idle_timeout_s = ar.number_in("idle_timeout_s", false, s.api.idle_timeout_s, 0.1, 3600);
        s.api.max_connections = static_cast<int>(ar.integer_in("max_connections", false, s.api.max_connections, 8, 100000));
        s.api.max_connections_per_address = static_cast<int>(
            ar.integer_in("max_connections_per_address", false, s.api.max_connections_per_address, 1, 100000));
        s.api.max_event_clients = static_cast<int>(ar.integer_in("max_event_clients", false, s.api.max_event_clients, 1, 100000));
        if (const json* hosts = ar.array("allowed_hosts", false)) {
            for (std::size_t i = 0; i < hosts->size(); ++i) {
                const auto& h = (*hosts)[i];
                const std::string at = ar.path("allowed_hosts") + "[" + std::to_string(i) + "]";
                if (!h.is_string() || h.get<std::string>().empty() ||
                    h.get<std::string>().find_first_of(" /\t\r\n,:@") != std::string::npos)
                    ar.error(at, "must be a host name or address without a port (like \"bench-7.lab.example\")");
                else
                    s.api.allowed_hosts.push_back(h.get<std::string>());
            }
        }
        ar.reject_unknown();
        if (s.api.listen_address.empty()) ar.error("api.listen", "must not be empty");
    }
}

// The effective config: everything as it will be used.
json effective_config(const Station& s, const json& expanded_presets) {
    json duts = json::array();
    for (const auto& d : s.duts) duts.push_back({{"slot", d.slot}, {"channel", d.channel}, {"nominal_phase_deg", d.nominal_phase_deg}});
    json profiles = json::array();
    for (const auto& p : s.profiles) profiles.push_back(profile_json(p));
    json limits = json::array();
    for (const auto& l : s.limits) {
        json lj = {{"part_number", l.part_number},
                   {"max_abs_misalignment_deg", l.max_abs_misalignment_deg},
                   {"estimator", l.estimator},
                   {"verdict_rule", l.verdict_rule},
                   {"quantity", to_string(l.quantity)},
                   {"plan", to_string(l.plan)}};
        if (!l.stackup.is_null()) lj["stackup"] = l.stackup;
        if (l.approval_required) lj["approval"] = "required";  // only when set: older runs' config hashes stay
        limits.push_back(std::move(lj));
    }
    json out = {{"station", s.name},
                   {"fixture_name", s.fixture_name},
                   {"fixture_offset",
                    {{"apply", s.fixture_offset.apply},
                     {"max_age_days", s.fixture_offset.max_age_days},
                     {"bound_deg", s.fixture_offset.bound_deg}}},
                   {"gravity_check",
                    {{"sensitivity_tolerance", s.gravity_check.sensitivity_tolerance},
                     {"sigmas", s.gravity_check.sigmas},
                     {"flips", s.gravity_check.flips}}},
                   {"database", s.database_path},
                   {"presets_dir", s.presets_dir},
                   {"instruments", {{"inclinometer", identity_json(s.inclinometer_identity)}, {"fixture", identity_json(s.fixture_identity)}}},
                   {"expanded_presets", expanded_presets},
                   {"drivers", {{"fixture", s.fixture}, {"inclinometer", s.inclinometer}, {"accelerometer", s.accelerometer}}},
                   {"duts", duts},
                   {"profiles", profiles},
                   {"default_profile", s.default_profile},
                   {"limits", limits},
                   {"api",
                    {{"listen", s.api.listen_address},
                     {"port", s.api.port},
                     {"token_file", s.api.token_file},
                     {"open_reads", s.api.open_reads},
                     {"max_body_bytes", s.api.max_body_bytes},
                     {"header_timeout_s", s.api.header_timeout_s},
                     {"idle_timeout_s", s.api.idle_timeout_s},
                     {"max_connections", s.api.max_connections},
                     {"max_connections_per_address", s.api.max_connections_per_address},
                     {"max_event_clients", s.api.max_event_clients},
                     {"allowed_hosts", s.api.allowed_hosts}}}};
    // Only when given: older runs' config hashes stay.
    if (s.laboratory.given()) out["laboratory"] = laboratory_json(s.laboratory);
    if (s.environment.is_object()) out["drivers"]["environment"] = s.environment;
    return out;
}

}  // namespace

Loaded load_station(std::string_view text, const std::string& source) {
    Loaded out;
    std::vector<std::string> errors;
    json j;
    try {
        j = json::parse(text);
    } catch (const json::exception& e) {  // parse_error, and out_of_range for a number too large
        out.errors.push_back(source + ": not valid JSON: " + e.what());
        return out;
    }
    for (const auto& d : tiltbench::json::duplicate_keys(text)) errors.push_back(d);
    Station s;
    ObjectReader r(j, "", errors);
    s.name = r.string("station", false, s.name);
    check_name(r, "station", s.name);
    s.fixture_name = r.string("fixture_name", false, s.fixture_name);
    check_name(r, "fixture_name", s.fixture_name);
    s.database_path = r.string("database", false, s.database_path);
    s.presets_dir = r.string("presets_dir", false, s.presets_dir);
    read_replication(r, s, errors);
    read_publish(r, s, errors);
    const auto fixture_bound = read_fixture_offset(r, s, errors);
    read_gravity_check(r, s, errors);
    const auto bench = read_drivers(r, s, errors);  // built (not opened): their blocks checked, the channels learnt
    read_instruments(r, s, errors);
    read_laboratory(r, s, errors);
    read_duts(r, s, bench.channels, errors);
    read_profiles(r, s, bench.tilt_range, errors);
    read_limits(r, s, errors);
    read_api(r, s, errors);
    const auto& listen = s.api.listen_address;
    const bool loopback = listen.rfind("127.", 0) == 0 || listen == "::1" || listen == "localhost";
    if (!loopback && s.api.open_reads)
        out.warnings.push_back(source + ": api: listening on " + listen +
                               " with open_reads: anyone who reaches this machine can read every result without "
                               "the token (set \"open_reads\": false, or listen on 127.0.0.1)");
    r.reject_unknown();

    for (auto& e : errors) out.errors.push_back(source + ": " + e);
    if (!out.errors.empty()) return out;
    s.fixture_offset.bound_deg = fixture_bound.value_or(
        s.inclinometer_identity.zero_tolerance_deg > 0 ? s.inclinometer_identity.zero_tolerance_deg : kDefaultFixtureOffsetBoundDeg);
    s.effective = effective_config(s, bench.expanded_presets);
    out.station = std::move(s);
    return out;
}

const char* default_station_json() {
    return R"json({
  "station": "sim-station",
  "fixture_name": "sim-plate",
  "database": "/var/lib/tiltbench/tiltbench.db",
  "drivers": {
    "fixture": {"type": "sim", "slew_deg_per_s": 30, "ringing_deg": 0.05, "settle_time_constant_s": 0.2},
    "inclinometer": {"type": "sim", "resolution_deg": 0.1, "noise_deg": 0.03, "sample_period_s": 0.02},
    "accelerometer": {"type": "sim", "sample_period_s": 0.002, "duts": [
      {"name": "MA6", "offset_v": 2.09, "sensitivity_v_per_g": 0.1, "misalignment_deg": 0.42, "noise_v": 0.002},
      {"name": "MA7", "offset_v": 2.15, "sensitivity_v_per_g": 0.1, "misalignment_deg": 0.74, "noise_v": 0.002},
      {"name": "MA8", "offset_v": 2.25, "sensitivity_v_per_g": 0.1, "misalignment_deg": 0.46, "noise_v": 0.002}
    ]}
  },
  "duts": [
    {"slot": "A", "channel": 0},
    {"slot": "B", "channel": 1},
    {"slot": "C", "channel": 2}
  ],
  "profiles": [
    {"name": "paper", "ranges": [{"from_deg": -110, "to_deg": 90, "step_deg": 1}],
     "settle": {"window_s": 0.5, "max_deviation_deg": 0.1, "max_drift_deg_per_s": 0.1, "timeout_s": 20},
     "samples_per_point": 16},
    {"name": "symmetric", "ranges": [{"from_deg": -180, "to_deg": 0, "step_deg": 1}],
     "settle": {"window_s": 0.5, "max_deviation_deg": 0.1, "max_drift_deg_per_s": 0.1, "timeout_s": 20},
     "samples_per_point": 16},
    {"name": "full_circle", "ranges": [{"from_deg": -180, "to_deg": 179, "step_deg": 1}],
     "settle": {"window_s": 0.5, "max_deviation_deg": 0.1, "max_drift_deg_per_s": 0.1, "timeout_s": 20},
     "samples_per_point": 16},
    {"name": "quick", "ranges": [{"from_deg": -180, "to_deg": 0, "step_deg": 5}],
     "dense": [{"from_deg": -110, "to_deg": -70, "step_deg": 1}],
     "settle": {"window_s": 0.3, "max_deviation_deg": 0.1, "max_drift_deg_per_s": 0.2, "timeout_s": 20},
     "samples_per_point": 8},
    {"name": "derivative", "ranges": [{"from_deg": -110, "to_deg": 110, "step_deg": 1}],
     "settle": {"window_s": 0.5, "max_deviation_deg": 0.1, "max_drift_deg_per_s": 0.1, "timeout_s": 20},
     "samples_per_point": 16},
    {"name": "tumble", "ranges": [{"from_deg": -180, "to_deg": 178, "step_deg": 2}],
     "settle": {"window_s": 0.5, "max_deviation_deg": 0.1, "max_drift_deg_per_s": 0.1, "timeout_s": 20},
     "samples_per_point": 16}
  ],
  "default_profile": "symmetric",
  "limits": [{"part_number": "MA-100", "max_abs_misalignment_deg": 1.0, "estimator": "sine_fit"}],
  "api": {"listen": "127.0.0.1", "port": 8470, "token_file": "/var/lib/tiltbench/token", "open_reads": true}
})json";
}

}  // namespace tiltbench::config
