// Electronic signatures (issue 31; 21 CFR Part 11 11.50, 11.70, 11.200): an
// engineer signs a determination or a lot's release with their password
// given again, a meaning (reviewed, approved, rejected) and a comment. The
// signature holds the printed name, the UTC time, the meaning and the
// SHA-256 of the record's canonical JSON: the record as signed. Shown with
// the record, each is "valid" while the record still hashes so.
//
// The canonical JSON is the record's content without the numbers the lab
// gives anew (ids of the determination, its sweeps and run): the station's
// record and the lab's copy of it hash alike. Keys sorted, numbers in their
// shortest exact form (nlohmann::json's dump()).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "http.hpp"
#include "people.hpp"
#include "tiltbench/daemon/requests.hpp"
#include "tiltbench/db/records.hpp"
#include "tiltbench/db/store.hpp"

namespace tiltbench::daemon::signing {

nlohmann::json canonical_determination(const db::Determination& d);
nlohmann::json canonical_lot(const std::string& lot, std::vector<db::LotDeviceRow> members);
std::string record_sha256(const nlohmann::json& canonical);

// The signatures as the API shows them, each with "valid": whether the
// record hashes now as it did when signed.
nlohmann::json signatures_json(const std::vector<db::SignatureRow>& signatures, const std::string& record_sha256_now);

// POST /determinations/{id}/signatures and /lots/{lot}/signatures (the
// store: a connection that writes; the password checked by `people`).
http::Response sign_determination(db::Store& store, People& people, const Principal& who, std::int64_t id,
                                  const requests::Signing& asked);
http::Response sign_lot(db::Store& store, People& people, const Principal& who, const std::string& lot,
                        const requests::Signing& asked);

// Whether a determination's signatures approve it: the latest is "approved"
// and its record still hashes so. Else why not, for a 409.
std::string approval_missing(const db::DeterminationRecord& record);

}  // namespace tiltbench::daemon::signing
