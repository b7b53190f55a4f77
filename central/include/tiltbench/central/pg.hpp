// A PostgreSQL connection through libpq, as plain as libmodbus: every call
// either does what it says or throws PgError naming the server, what was
// being done, PostgreSQL's own message and its SQLSTATE. Parameters are
// always bound ($1, $2, ...), never spliced into the SQL text.
#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

struct pg_result;  // libpq-fe.h's PGresult

namespace tiltbench::central {

class PgError : public std::runtime_error {
public:
    PgError(const std::string& what, std::string sqlstate) : std::runtime_error(what), sqlstate_(std::move(sqlstate)) {}
    // "42601" syntax error, "23505" unique violation, "08006" connection failure,
    // "" when libpq failed before the server said anything.
    const std::string& sqlstate() const { return sqlstate_; }
    // The connection is gone (the server stopped, the network cut): reconnect and retry.
    bool connection_lost() const { return sqlstate_.rfind("08", 0) == 0 || sqlstate_.rfind("57P", 0) == 0; }

private:
    std::string sqlstate_;
};

// The rows of a query, as text (NULL is nullopt).
struct Rows {
    std::vector<std::string> columns;
    std::vector<std::vector<std::optional<std::string>>> rows;
};

using Params = std::vector<std::optional<std::string>>;

class Connection {
public:
    // `conninfo` as libpq takes it ("host=/run/postgresql dbname=lab user=tiltbench");
    // a password comes from the libpq environment or ~/.pgpass, never from the config.
    // Gives up after `timeout_s` (libpq's connect_timeout, whole seconds, at
    // least 1), and so does every statement after it: a server that stops
    // answering (a cut network) ends the statement with connection_lost()
    // and the connection (reconnect). `stop`, when given, is looked at
    // every 50 ms while waiting: set, the wait ends the same way.
    static Connection open(const std::string& conninfo, double timeout_s, const std::atomic<bool>* stop = nullptr);
    Connection(Connection&&) noexcept;
    Connection& operator=(Connection&&) noexcept;
    ~Connection();

    // The server as a person names it ("/tmp/pg-x:5433 db lab"), for errors and logs.
    const std::string& server() const { return server_; }
    bool ok() const;
    // A statement with no rows wanted; `what` names it in errors ("create the schema").
    // Without parameters the text may hold several statements (a migration).
    void exec(const std::string& what, const std::string& sql, const Params& params = {});
    Rows query(const std::string& what, const std::string& sql, const Params& params = {});
    // The same for a statement asked again and again (the read API's): made
    // a prepared statement on its first use, planned once per connection.
    // One statement, no several.
    Rows prepared(const std::string& what, const std::string& sql, const Params& params = {});
    // COPY ... FROM STDIN (`sql`) fed `data`, its whole input in the format
    // `sql` names, within the same deadline as a statement.
    void copy_in(const std::string& what, const std::string& sql, std::string_view data);

private:
    struct Handle;
    explicit Connection(std::unique_ptr<Handle> h, std::string server);
    Rows results(const std::string& what);  // the sent statement's, up to the deadline
    using Deadline = std::chrono::steady_clock::time_point;
    Deadline deadline() const;
    void wait(const std::string& what, short events, Deadline deadline);  // the socket ready, or lost()
    [[noreturn]] void failed(const std::string& what, pg_result* r);
    [[noreturn]] void lost(const std::string& what, const std::string& why);
    std::unique_ptr<Handle> h_;
    std::string server_;
    double timeout_s_ = 10;
    const std::atomic<bool>* stop_ = nullptr;
};

}  // namespace tiltbench::central
