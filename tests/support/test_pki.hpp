// Test helper: a certificate authority of the test's own, made by the
// openssl command line in a folder: its CA (ca.pem), a server certificate
// for localhost and 127.0.0.1 (server.pem, server.key), and client
// certificates on request (<name>.pem, <name>.key, CN=<name>). Two days
// valid; nothing else trusts it.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>

namespace tiltbench::testing_support {

class TestPki {
public:
    explicit TestPki(std::filesystem::path dir) : dir_(std::move(dir)) {
        run("openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -subj '/CN=tiltbench test CA' -days 2 2>/dev/null && "
            "printf 'subjectAltName=DNS:localhost,IP:127.0.0.1\\nbasicConstraints=CA:FALSE\\n' > server.cnf && "
            "printf 'basicConstraints=CA:FALSE\\nextendedKeyUsage=clientAuth\\n' > client.cnf");
        sign("server", "localhost", "server.cnf");
    }
    std::string ca() const { return path("ca.pem"); }
    std::string server_cert() const { return path("server.pem"); }
    std::string server_key() const { return path("server.key"); }
    // A client certificate, CN=name, signed by this CA: name.pem and name.key.
    void client(const std::string& name) { sign(name, name, "client.cnf"); }
    std::string cert(const std::string& name) const { return path(name + ".pem"); }
    std::string key(const std::string& name) const { return path(name + ".key"); }
    std::string path(const std::string& file) const { return (dir_ / file).string(); }

private:
    void sign(const std::string& name, const std::string& cn, const std::string& ext) {
        run("openssl req -newkey rsa:2048 -nodes -keyout " + name + ".key -out " + name + ".csr -subj '/CN=" + cn +
            "' 2>/dev/null && openssl x509 -req -in " + name + ".csr -CA ca.pem -CAkey ca.key -CAcreateserial -out " + name +
            ".pem -days 2 -extfile " + ext + " 2>/dev/null");
    }
    void run(const std::string& commands) const {
        const std::string cmd = "cd '" + dir_.string() + "' && " + commands;
        if (std::system(cmd.c_str()) != 0) throw std::runtime_error("TestPki: failed: " + cmd);
    }
    std::filesystem::path dir_;
};

}  // namespace tiltbench::testing_support
