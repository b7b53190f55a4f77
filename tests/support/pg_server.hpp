// Test helper: a PostgreSQL server of the test's own (Debian postgresql-15):
// initdb in a temporary folder, pg_ctl start on a free TCP port of 127.0.0.1
// and a unix socket in that folder, stopped (fast, or immediate as a crash)
// and started again on demand; removed at the end. As root (CI) the server
// runs as user postgres, which initdb requires.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "free_port.hpp"
#include "temp_dir.hpp"

namespace tiltbench::testing_support {

class PgServer {
public:
    // fsync off for tests (a crash of the machine is not what they test); on for benchmarks.
    explicit PgServer(bool fsync = false) : dir_("tiltbench-pg"), fsync_(fsync) {
        bin_ = find_bin();
        data_ = (dir_.path() / "data").string();
        port_ = free_loopback_port("PgServer");
        if (::geteuid() == 0) {
            std::filesystem::permissions(dir_.path(), std::filesystem::perms::all);
            as_ = "runuser -u postgres -- ";
            run("chown postgres " + dir_.path().string());
        }
        const std::string setup_log = (dir_.path() / "setup.log").string();  // ours; server.log is the server's
        run(as_ + bin_ + "/initdb -D " + data_ + " -A trust -U postgres --no-sync -E UTF8 > " + setup_log + " 2>&1");
        start();
        run(as_ + bin_ + "/createdb -h " + dir_.path().string() + " -p " + std::to_string(port_) + " -U postgres lab >> " + setup_log +
            " 2>&1");
    }
    ~PgServer() {
        if (running_ && std::system((as_ + bin_ + "/pg_ctl -D " + data_ + " -m immediate -w stop > /dev/null 2>&1").c_str()) != 0)
            std::fprintf(stderr, "PgServer: pg_ctl stop failed; see %s\n", log().c_str());
    }
    PgServer(const PgServer&) = delete;
    PgServer& operator=(const PgServer&) = delete;

    void start() {
        run(as_ + bin_ + "/pg_ctl -D " + data_ + " -w -t 60 -l " + log() + " -o \"-p " + std::to_string(port_) + " -k " +
            dir_.path().string() + " -c listen_addresses=127.0.0.1 -c fsync=" + (fsync_ ? "on" : "off") + "\" start > /dev/null");
        running_ = true;
    }
    // "fast": as an admin stops it; "immediate": as a crash (no checkpoint).
    void stop(const std::string& mode = "fast") {
        run(as_ + bin_ + "/pg_ctl -D " + data_ + " -m " + mode + " -w stop > /dev/null");
        running_ = false;
    }
    // Over the unix socket, or TCP on 127.0.0.1 (what a TCP proxy in a test forwards to).
    std::string conninfo(const std::string& db = "lab") const {
        return "host=" + dir_.path().string() + " port=" + std::to_string(port_) + " dbname=" + db + " user=postgres";
    }
    std::string tcp_conninfo(const std::string& db = "lab") const {
        return "host=127.0.0.1 port=" + std::to_string(port_) + " dbname=" + db + " user=postgres";
    }
    int port() const { return port_; }
    std::string log() const { return (dir_.path() / "server.log").string(); }

private:
    static void run(const std::string& cmd) {
        const int rc = std::system(cmd.c_str());
        if (rc != 0) throw std::runtime_error("PgServer: `" + cmd + "` failed (" + std::to_string(WEXITSTATUS(rc)) + ")");
    }
    static std::string find_bin() {
        for (const char* v : {"17", "16", "15"}) {
            const std::string b = std::string("/usr/lib/postgresql/") + v + "/bin";
            if (std::filesystem::exists(b + "/initdb")) return b;
        }
        throw std::runtime_error("PgServer: no /usr/lib/postgresql/*/bin/initdb (apt-get install postgresql)");
    }
    TempDir dir_;
    std::string bin_, data_, as_;
    int port_ = 0;
    bool fsync_ = false;
    bool running_ = false;
};

}  // namespace tiltbench::testing_support
