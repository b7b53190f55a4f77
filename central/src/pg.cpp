#include "tiltbench/central/pg.hpp"

#include <libpq-fe.h>

#include <poll.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <unordered_map>

namespace tiltbench::central {

struct Connection::Handle {
    PGconn* conn = nullptr;
    std::unordered_map<std::string, std::string> prepared;  // SQL text: its statement's name
    ~Handle() {
        if (conn) PQfinish(conn);
    }
};

namespace {

// libpq's message on one line: its lines ("...failed: No such file\n\tIs the
// server running...") joined by a space, the ends trimmed.
std::string trimmed(const char* s) {
    std::string t;
    for (const char* p = s ? s : ""; *p; ++p) {
        const bool space = *p == '\n' || *p == '\t' || *p == ' ' || *p == '\r';
        if (space && (t.empty() || t.back() == ' ')) continue;
        t += space ? ' ' : *p;
    }
    while (!t.empty() && t.back() == ' ') t.pop_back();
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
    explicit Result(PGresult* p) : r(p) {}
    Result(const Result&) = delete;
    Result& operator=(const Result&) = delete;
    ~Result() { PQclear(r); }
};

}  // namespace

Connection::Connection(std::unique_ptr<Handle> h, std::string server) : h_(std::move(h)), server_(std::move(server)) {}
Connection::Connection(Connection&&) noexcept = default;
Connection& Connection::operator=(Connection&&) noexcept = default;
Connection::~Connection() = default;

Connection Connection::open(const std::string& conninfo, double timeout_s, const std::atomic<bool>* stop) {
    const std::string timeout = std::to_string(std::max(1, static_cast<int>(std::ceil(timeout_s))));
    const char* keys[] = {"dbname", "connect_timeout", "application_name", nullptr};
    const char* values[] = {conninfo.c_str(), timeout.c_str(), "tiltbench", nullptr};
    auto h = std::make_unique<Handle>();
    h->conn = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
    if (!h->conn) throw PgError("PostgreSQL: out of memory making a connection", "");
    if (PQstatus(h->conn) != CONNECTION_OK)
        throw PgError("PostgreSQL at " + describe(h->conn) + ": cannot connect: " + trimmed(PQerrorMessage(h->conn)), "08001");
    PQsetNoticeProcessor(h->conn, [](void*, const char*) {}, nullptr);  // the server's notices are not errors: the log has them
    // Non-blocking: a send never waits on a full socket, so every wait is the poll below, with its deadline.
    if (PQsetnonblocking(h->conn, 1) != 0)
        throw PgError("PostgreSQL at " + describe(h->conn) + ": cannot make the connection non-blocking", "08001");
    auto server = describe(h->conn);
    Connection c(std::move(h), std::move(server));
    c.timeout_s_ = timeout_s;
    c.stop_ = stop;
    return c;
}

bool Connection::ok() const { return h_ && h_->conn && PQstatus(h_->conn) == CONNECTION_OK; }

void Connection::lost(const std::string& what, const std::string& why) {
    h_.reset();  // in an unknown state: never used again
    throw PgError("PostgreSQL at " + server_ + ": " + what + ": " + why, "08006");
}

Rows Connection::query(const std::string& what, const std::string& sql, const Params& params) {
    if (!ok()) throw PgError("PostgreSQL at " + server_ + ": " + what + ": the connection is closed", "08003");
    PGconn* c = h_->conn;
    std::vector<const char*> values;
    values.reserve(params.size());
    for (const auto& p : params) values.push_back(p ? p->c_str() : nullptr);
    const int sent = params.empty() ? PQsendQuery(c, sql.c_str())
                                    : PQsendQueryParams(c, sql.c_str(), static_cast<int>(values.size()), nullptr,
                                                        values.data(), nullptr, nullptr, 0);
    if (!sent) lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
    return results(what);
}

Rows Connection::prepared(const std::string& what, const std::string& sql, const Params& params) {
    if (!ok()) throw PgError("PostgreSQL at " + server_ + ": " + what + ": the connection is closed", "08003");
    PGconn* c = h_->conn;
    auto it = h_->prepared.find(sql);
    if (it == h_->prepared.end()) {
        const std::string name = "tb" + std::to_string(h_->prepared.size() + 1);
        if (!PQsendPrepare(c, name.c_str(), sql.c_str(), 0, nullptr)) lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
        results(what + " (preparing it)");
        it = h_->prepared.emplace(sql, name).first;
    }
    std::vector<const char*> values;
    values.reserve(params.size());
    for (const auto& p : params) values.push_back(p ? p->c_str() : nullptr);
    if (!PQsendQueryPrepared(c, it->second.c_str(), static_cast<int>(values.size()), values.data(), nullptr, nullptr, 0))
        lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
    return results(what);
}

Rows Connection::results(const std::string& what) {
    PGconn* c = h_->conn;
    // Send, then read until the results are in: each wait a poll of the
    // socket in 50 ms slices up to the deadline.
    using clock = std::chrono::steady_clock;
    const auto deadline = clock::now() + std::chrono::duration<double>(timeout_s_);
    const auto wait = [&](short events) {
        for (;;) {
            if (stop_ && stop_->load()) lost(what, "stopped while waiting for the server");
            const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - clock::now()).count();
            if (left <= 0) lost(what, "no answer within " + std::to_string(timeout_s_) + " s");
            pollfd p{PQsocket(c), events, 0};
            const int n = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, 50)));
            if (n > 0) return;
            if (n < 0 && errno != EINTR) lost(what, std::string("poll: ") + std::strerror(errno));
        }
    };
    for (int f; (f = PQflush(c)) != 0;) {
        if (f < 0) lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
        wait(POLLIN | POLLOUT);
        if (!PQconsumeInput(c)) lost(what, trimmed(PQerrorMessage(c)));
    }
    // Every result in turn (a text of several statements has one each): the
    // first error is the answer; else the last result's rows.
    std::optional<Result> last, error;
    for (;;) {
        while (PQisBusy(c)) {
            wait(POLLIN);
            if (!PQconsumeInput(c)) lost(what, trimmed(PQerrorMessage(c)));
        }
        PGresult* r = PQgetResult(c);
        if (!r) break;
        const auto status = PQresultStatus(r);
        if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
            if (!error) error.emplace(r);
            else PQclear(r);
        } else {
            last.reset();
            last.emplace(r);
        }
    }
    if (error) {
        const char* state = PQresultErrorField(error->r, PG_DIAG_SQLSTATE);
        std::string sqlstate = state ? state : "";
        if (sqlstate.empty() && PQstatus(c) != CONNECTION_OK) sqlstate = "08006";  // the connection went
        throw PgError("PostgreSQL at " + server_ + ": " + what + ": " + trimmed(PQresultErrorMessage(error->r)), sqlstate);
    }
    if (PQstatus(c) != CONNECTION_OK) lost(what, trimmed(PQerrorMessage(c)));
    Rows out;
    if (!last) return out;
    const PGresult* r = last->r;
    const int nf = PQnfields(r), nt = PQntuples(r);
    for (int f = 0; f < nf; ++f) out.columns.emplace_back(PQfname(r, f));
    out.rows.reserve(static_cast<std::size_t>(nt));
    for (int t = 0; t < nt; ++t) {
        std::vector<std::optional<std::string>> row;
        row.reserve(static_cast<std::size_t>(nf));
        for (int f = 0; f < nf; ++f)
            row.push_back(PQgetisnull(r, t, f) ? std::nullopt
                                               : std::optional<std::string>(std::string(PQgetvalue(r, t, f),
                                                                                        static_cast<std::size_t>(PQgetlength(r, t, f)))));
        out.rows.push_back(std::move(row));
    }
    return out;
}

void Connection::exec(const std::string& what, const std::string& sql, const Params& params) { query(what, sql, params); }

}  // namespace tiltbench::central
