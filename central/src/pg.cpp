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

Connection::Deadline Connection::deadline() const {
    return std::chrono::steady_clock::now() +
           std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(timeout_s_));
}

// A poll of the socket in 50 ms slices up to the deadline.
void Connection::wait(const std::string& what, short events, Deadline deadline) {
    using clock = std::chrono::steady_clock;
    PGconn* c = h_->conn;
    for (;;) {
        if (stop_ && stop_->load()) lost(what, "stopped while waiting for the server");
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - clock::now()).count();
        if (left <= 0) lost(what, "no answer within " + std::to_string(timeout_s_) + " s");
        pollfd p{PQsocket(c), events, 0};
        const int n = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, 50)));
        if (n > 0) return;
        if (n < 0 && errno != EINTR) lost(what, std::string("poll: ") + std::strerror(errno));
    }
}

void Connection::failed(const std::string& what, PGresult* r) {
    const Result owned(r);
    const char* state = PQresultErrorField(r, PG_DIAG_SQLSTATE);
    std::string sqlstate = state ? state : "";
    if (sqlstate.empty() && PQstatus(h_->conn) != CONNECTION_OK) sqlstate = "08006";  // the connection went
    throw PgError("PostgreSQL at " + server_ + ": " + what + ": " + trimmed(PQresultErrorMessage(r)), sqlstate);
}

void Connection::copy_in(const std::string& what, const std::string& sql, std::string_view data) {
    if (!ok()) throw PgError("PostgreSQL at " + server_ + ": " + what + ": the connection is closed", "08003");
    PGconn* c = h_->conn;
    const auto until = deadline();
    if (!PQsendQuery(c, sql.c_str())) lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
    for (int f; (f = PQflush(c)) != 0;) {
        if (f < 0) lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
        wait(what, POLLIN | POLLOUT, until);
        if (!PQconsumeInput(c)) lost(what, trimmed(PQerrorMessage(c)));
    }
    while (PQisBusy(c)) {
        wait(what, POLLIN, until);
        if (!PQconsumeInput(c)) lost(what, trimmed(PQerrorMessage(c)));
    }
    PGresult* r = PQgetResult(c);
    if (!r) lost(what, "no answer to the COPY");
    if (PQresultStatus(r) != PGRES_COPY_IN) {
        while (PGresult* rest = PQgetResult(c)) PQclear(rest);  // the statement's end
        failed(what, r);
    }
    PQclear(r);
    // The data in slices of 256 KiB; the non-blocking connection takes a
    // slice (1) or says its buffer is full (0): then the socket, writable.
    constexpr std::size_t kSlice = 256 * 1024;
    for (std::size_t at = 0; at < data.size();) {
        const auto n = std::min(kSlice, data.size() - at);
        const int put = PQputCopyData(c, data.data() + at, static_cast<int>(n));
        if (put < 0) lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
        if (put == 0) {
            wait(what, POLLOUT, until);
            continue;
        }
        at += n;
    }
    for (int end; (end = PQputCopyEnd(c, nullptr)) != 1;) {
        if (end < 0) lost(what, "cannot send: " + trimmed(PQerrorMessage(c)));
        wait(what, POLLOUT, until);
    }
    results(what);
}

Rows Connection::results(const std::string& what) {
    PGconn* c = h_->conn;
    // Send, then read until the results are in, up to the deadline.
    const auto until = deadline();
    const auto wait = [&](short events) { this->wait(what, events, until); };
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
        PGresult* r = error->r;
        error->r = nullptr;
        failed(what, r);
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
