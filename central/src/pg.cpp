#include "tiltbench/central/pg.hpp"

#include <libpq-fe.h>

#include <algorithm>
#include <cmath>

namespace tiltbench::central {

struct Connection::Handle {
    PGconn* conn = nullptr;
    ~Handle() {
        if (conn) PQfinish(conn);
    }
};

namespace {

std::string trimmed(const char* s) {
    std::string t = s ? s : "";
    while (!t.empty() && (t.back() == '\n' || t.back() == ' ')) t.pop_back();
    return t;
}

// The server as libpq resolved it.
std::string describe(PGconn* c) {
    const char* host = PQhost(c);
    const char* port = PQport(c);
    const char* db = PQdb(c);
    return std::string(host && *host ? host : "(default host)") + ":" + (port && *port ? port : "5432") + " db " +
           (db && *db ? db : "(default)");
}

struct Result {
    PGresult* r;
    ~Result() { PQclear(r); }
};

}  // namespace

Connection::Connection(std::unique_ptr<Handle> h, std::string server) : h_(std::move(h)), server_(std::move(server)) {}
Connection::Connection(Connection&&) noexcept = default;
Connection& Connection::operator=(Connection&&) noexcept = default;
Connection::~Connection() = default;

Connection Connection::open(const std::string& conninfo, double timeout_s) {
    const std::string timeout = std::to_string(std::max(1, static_cast<int>(std::ceil(timeout_s))));
    const char* keys[] = {"dbname", "connect_timeout", "application_name", nullptr};
    const char* values[] = {conninfo.c_str(), timeout.c_str(), "tiltbench", nullptr};
    auto h = std::make_unique<Handle>();
    h->conn = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
    if (!h->conn) throw PgError("PostgreSQL: out of memory making a connection", "");
    if (PQstatus(h->conn) != CONNECTION_OK)
        throw PgError("PostgreSQL at " + describe(h->conn) + ": cannot connect: " + trimmed(PQerrorMessage(h->conn)), "08001");
    PQsetNoticeProcessor(h->conn, [](void*, const char*) {}, nullptr);  // the server's notices are not errors: the log has them
    auto server = describe(h->conn);
    return Connection(std::move(h), std::move(server));
}

bool Connection::ok() const { return h_ && h_->conn && PQstatus(h_->conn) == CONNECTION_OK; }

Rows Connection::query(const std::string& what, const std::string& sql, const Params& params) {
    std::vector<const char*> values;
    values.reserve(params.size());
    for (const auto& p : params) values.push_back(p ? p->c_str() : nullptr);
    Result r{PQexecParams(h_->conn, sql.c_str(), static_cast<int>(values.size()), nullptr, values.data(), nullptr, nullptr, 0)};
    const auto status = r.r ? PQresultStatus(r.r) : PGRES_FATAL_ERROR;
    if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
        const char* state = r.r ? PQresultErrorField(r.r, PG_DIAG_SQLSTATE) : nullptr;
        std::string sqlstate = state ? state : "";
        if (sqlstate.empty() && PQstatus(h_->conn) != CONNECTION_OK) sqlstate = "08006";  // the connection went
        throw PgError("PostgreSQL at " + server_ + ": " + what + ": " + trimmed(PQerrorMessage(h_->conn)), sqlstate);
    }
    Rows out;
    const int nf = PQnfields(r.r), nt = PQntuples(r.r);
    for (int f = 0; f < nf; ++f) out.columns.emplace_back(PQfname(r.r, f));
    out.rows.reserve(static_cast<std::size_t>(nt));
    for (int t = 0; t < nt; ++t) {
        std::vector<std::optional<std::string>> row;
        row.reserve(static_cast<std::size_t>(nf));
        for (int f = 0; f < nf; ++f)
            row.push_back(PQgetisnull(r.r, t, f) ? std::nullopt
                                                  : std::optional<std::string>(std::string(PQgetvalue(r.r, t, f),
                                                                                           static_cast<std::size_t>(PQgetlength(r.r, t, f)))));
        out.rows.push_back(std::move(row));
    }
    return out;
}

void Connection::exec(const std::string& what, const std::string& sql, const Params& params) { query(what, sql, params); }

}  // namespace tiltbench::central
