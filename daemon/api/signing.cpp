// Electronic signatures (signing.hpp).
#include "signing.hpp"

#include <algorithm>

#include "mappers.hpp"

namespace tiltbench::daemon::signing {

using nlohmann::json;
using http::error;
using http::json_reply;

json canonical_determination(const db::Determination& d) {
    auto j = mappers::determination(d);
    for (const char* renumbered : {"id", "sweeps", "sweep_id", "run_id", "supersedes"}) j.erase(renumbered);
    return j;
}

json canonical_lot(const std::string& lot, std::vector<db::LotDeviceRow> members) {
    std::sort(members.begin(), members.end(), [](const auto& a, const auto& b) {
        return std::tie(a.serial, a.station) < std::tie(b.serial, b.station);
    });
    json devices = json::array();
    for (const auto& m : members)
        devices.push_back({{"serial", m.serial},
                           {"station", m.station},
                           {"determination", m.determination ? canonical_determination(*m.determination) : json(nullptr)}});
    return {{"lot", lot}, {"devices", devices}};
}

std::string record_sha256(const json& canonical) { return sha256_hex(canonical.dump()); }

json signatures_json(const std::vector<db::SignatureRow>& signatures, const std::string& now) {
    json out = json::array();
    for (const auto& g : signatures) {
        json j = {{"id", g.id},
                  {"meaning", db::to_string(g.meaning)},
                  {"comment", g.comment},
                  {"user", g.user_name},
                  {"printed_name", g.printed_name},
                  {"role", g.role},
                  {"signed_utc", g.signed_utc},
                  {"record_sha256", g.record_sha256},
                  {"valid", g.record_sha256 == now}};
        if (!g.station.empty()) j["station"] = g.station;
        out.push_back(std::move(j));
    }
    return out;
}

namespace {

// The password again, then the signature of `kind` `key` whose content hashes to `sha`.
http::Response sign(db::Store& store, People& people, const Principal& who, const std::string& kind, const std::string& key,
                    const std::string& sha, const requests::Signing& asked, std::vector<db::SignatureRow> before) {
    auto confirmed = people.confirm_password(who, asked.password);
    if (auto* refusal = std::get_if<http::Response>(&confirmed)) return std::move(*refusal);
    const auto& user = std::get<db::UserRow>(confirmed);
    db::SignatureRow g;
    g.record_kind = kind;
    g.record_key = key;
    g.user_name = user.name;
    g.printed_name = user.printed_name();
    g.role = db::to_string(user.role);
    g.meaning = asked.meaning;
    g.comment = asked.comment;
    g.signed_utc = db::utc_now();
    g.record_sha256 = sha;
    g.id = store.add_signature(g);
    before.push_back(g);
    auto res = json_reply(201, {{"signature", signatures_json({g}, sha).at(0)},
                                {"record", {{"kind", kind}, {"key", key}, {"sha256", sha}}},
                                {"signatures", signatures_json(before, sha)}});
    return res;
}

}  // namespace

http::Response sign_determination(db::Store& store, People& people, const Principal& who, std::int64_t id,
                                  const requests::Signing& asked) {
    const auto record = store.determination_record(id);  // NotFound: 404
    const auto& d = record.determination;
    if (d.state == db::DeterminationState::pending || d.state == db::DeterminationState::review)
        return error(409, "conflict", "determination " + std::to_string(id) + " is " + db::to_string(d.state) +
                                          ": a signature is of a decided one (pass, fail, no_verdict)");
    if (record.superseded_by)
        return error(409, "conflict", "determination " + std::to_string(id) + " is superseded by " +
                                          std::to_string(*record.superseded_by) + ": sign the latest");
    return sign(store, people, who, "determination", std::to_string(id), record_sha256(canonical_determination(d)), asked,
                record.signatures);
}

http::Response sign_lot(db::Store& store, People& people, const Principal& who, const std::string& lot,
                        const requests::Signing& asked) {
    auto members = store.lot_devices(lot);  // NotFound: no lot
    if (members.empty()) return error(404, "not_found", "lot " + lot + " has no devices to release");
    return sign(store, people, who, "lot", lot, record_sha256(canonical_lot(lot, std::move(members))), asked,
                store.lot_signatures(lot));
}

std::string approval_missing(const db::DeterminationRecord& record) {
    const auto id = std::to_string(record.determination.id);
    if (record.signatures.empty())
        return "determination " + id + " of " + record.determination.serial + " is not approved: an engineer signs it " +
               "\"approved\" (POST /api/v1/determinations/" + id + "/signatures, or tiltbench determination sign " + id + ")";
    const auto& last = record.signatures.back();
    if (last.meaning != db::SignatureMeaning::approved)
        return "determination " + id + " of " + record.determination.serial + " was last signed \"" + db::to_string(last.meaning) +
               "\" by " + last.printed_name + ", not approved";
    if (last.record_sha256 != record_sha256(canonical_determination(record.determination)))
        return "determination " + id + " of " + record.determination.serial +
               " no longer matches what was approved (its SHA-256 differs): the records were changed after signing";
    return "";
}

}  // namespace tiltbench::daemon::signing
