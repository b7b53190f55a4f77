// An issued certificate (schema 12, db/migrations/012_certificates.sql):
// numbered once when first issued for a determination, the same on every
// rendering; an amended one names the one it replaces (ISO/IEC 17025 7.8.8).
#pragma once

#include <cstdint>
#include <string>

namespace tiltbench::db {

struct CertificateRow {
    std::int64_t id = 0;
    std::string number;                 // "<station>-C000042": unique in the lab
    std::int64_t determination_id = 0;  // the station's own id of it (the lab: its lab id)
    std::string replaces;               // the number of the certificate it amends, '' none
    std::string replaced_by;            // the one that names this one in `replaces`, '' none (read, not stored)
    std::string issued_utc, issued_by;  // when, and the user whose request issued it
    std::string station;                // the lab's: whose certificate ('' on a station's own)
};

// The number of the certificate with row id `id` on `station`.
std::string certificate_number(const std::string& station, std::int64_t id);

}  // namespace tiltbench::db
