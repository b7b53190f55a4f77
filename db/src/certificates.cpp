// Issued certificates (schema 12, db/migrations/012_certificates.sql).
#include "statement.hpp"
#include <cstdio>

#include "tiltbench/db/text.hpp"

namespace tiltbench::db {

std::string certificate_number(const std::string& station, std::int64_t id) {
    char digits[32];
    std::snprintf(digits, sizeof digits, "-C%06lld", static_cast<long long>(id));
    return station + digits;
}

namespace {

// The columns of a certificate with the one that replaces it, `c` the certificates table.
constexpr const char* kCertificateColumns =
    "SELECT c.id, c.number, c.determination_id, COALESCE(c.replaces, ''), "
    "COALESCE((SELECT n.number FROM certificates n WHERE n.replaces = c.number ORDER BY n.id LIMIT 1), ''), "
    "c.issued_utc, c.issued_by FROM certificates c ";

CertificateRow certificate_from(const sql::Row& c) {
    return {c.i64(0), c.text(1), c.i64(2), c.text(3), c.text(4), c.text(5), c.text(6), ""};
}

}  // namespace

std::optional<CertificateRow> Store::certificate(const std::string& number) {
    static const std::string q = std::string(kCertificateColumns) + "WHERE c.number = ?1";
    std::optional<CertificateRow> out;
    first(q.c_str(), "read certificate " + number, [&](const sql::Row& c) { out = certificate_from(c); }, number);
    return out;
}

std::optional<CertificateRow> Store::determination_certificate(std::int64_t determination_id) {
    static const std::string q = std::string(kCertificateColumns) + "WHERE c.determination_id = ?1";
    std::optional<CertificateRow> out;
    first(q.c_str(), "read the certificate of determination " + std::to_string(determination_id),
          [&](const sql::Row& c) { out = certificate_from(c); }, determination_id);
    return out;
}

std::optional<CertificateRow> Store::certificate_by_id(std::int64_t id) {
    static const std::string q = std::string(kCertificateColumns) + "WHERE c.id = ?1";
    std::optional<CertificateRow> out;
    first(q.c_str(), "read certificate " + std::to_string(id), [&](const sql::Row& c) { out = certificate_from(c); }, id);
    return out;
}

CertificateRow Store::issue_certificate(std::int64_t determination_id, const std::string& station, const std::string& by,
                                       bool* issued_now) {
    if (issued_now) *issued_now = false;
    const std::string what = "issue the certificate of determination " + std::to_string(determination_id);
    if (const auto problem = station.empty() ? std::optional<std::string>("is empty") : text_problem(station, TextKind::name))
        throw StoreError("the certificate's station name " + *problem);
    if (const auto problem = by.empty() ? std::nullopt : text_problem(by, TextKind::text))
        throw StoreError("the certificate's issuer " + *problem);
    std::optional<CertificateRow> out;
    transaction(what, [&] {
        if ((out = determination_certificate(determination_id))) return;  // issued already: that one
        const auto d = determination(determination_id);                    // NotFound
        // The device's latest certificate before this determination in the same lot: the one this amends.
        std::optional<std::string> replaces;
        first("SELECT c.number FROM certificates c JOIN determinations t ON t.id = c.determination_id "
              "WHERE t.device_id = ?1 AND t.lot_id = ?2 AND t.id < ?3 ORDER BY t.id DESC LIMIT 1",
              what, [&](const sql::Row& c) { replaces = c.text(0); }, d.device_id, d.lot_id, determination_id);
        std::int64_t id = 1;
        first("SELECT COALESCE(MAX(id), 0) + 1 FROM certificates", what, [&](const sql::Row& c) { id = c.i64(0); });
        execute("INSERT INTO certificates(id, number, determination_id, replaces, issued_utc, issued_by) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                what, id, certificate_number(station, id), determination_id, replaces, utc_now(), by);
        out = determination_certificate(determination_id);
        if (issued_now) *issued_now = true;
    });
    if (!out) throw StoreError(what + ": it is not there after its commit");
    return *out;
}

}  // namespace tiltbench::db
