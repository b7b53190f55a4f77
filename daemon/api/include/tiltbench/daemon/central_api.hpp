// The lab's read API (tiltbenchd --central): the station's read routes at
// the same paths (runs, run records, device history, lots, lot statistics,
// exports, a part's trend), answered from the lab database on PostgreSQL
// across every station that replicates to it, so `tiltbench --url` works
// against it as against a station. There is no fixture and no engine: every
// request that would change something is refused (405, naming the station
// role it needs). Runs and sweeps are numbered by their lab ids.
#pragma once

#include <memory>
#include <string>
#include <vector>

namespace tiltbench::daemon {

struct CentralSettings {
    std::string conninfo;     // libpq's; the password from ~/.pgpass or PGPASSFILE, never here
    double timeout_s = 10;    // connect and each statement
    std::string token;        // "": reads are open; else they need "Authorization: Bearer <token>"
    std::string version;
};

class CentralApi {
public:
    explicit CentralApi(CentralSettings settings);
    ~CentralApi();
    CentralApi(const CentralApi&) = delete;
    CentralApi& operator=(const CentralApi&) = delete;

    // Connects once, brings the lab schema up to date (central::migrate):
    // "" when it can serve, else why not (the service starts all the same
    // and answers 503 until the database is there).
    std::string check_database();
    int bind(const std::string& address, int port, std::string& error);  // port 0: any free; -1 with `error`
    void serve();  // blocks until stop()
    void stop();
    double heartbeat_s() const;
    static std::vector<std::string> routes();  // "METHOD /path", as openapi.json lists them

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

}  // namespace tiltbench::daemon
