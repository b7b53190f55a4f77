// Test helper: a real mosquitto broker of the test's own on a free loopback
// port (Debian mosquitto), and an MES's MQTT subscriber to it (libmosquitto).
#pragma once

#include <fcntl.h>
#include <mosquitto.h>
#include <netinet/in.h>
#include <pwd.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "free_port.hpp"

extern char** environ;

namespace tiltbench::testing_support {

// A real mosquitto broker of the test's own on a free loopback port, its
// sessions kept on disk across a stop (persistence), stopped and started
// again on the same port.
class Broker {
public:
    // `secure`: the listener's lines for TLS and accounts (cafile, certfile, keyfile, password_file), else anonymous plain MQTT.
    explicit Broker(const std::filesystem::path& dir, const std::string& secure = "") : dir_(dir), port_(free_loopback_port("Broker")) {
        // As root, mosquitto drops to user "mosquitto" unless told to stay: the folder is the test's.
        const passwd* me = getpwuid(getuid());
        std::ofstream(dir_ / "mosquitto.conf") << "user " << (me ? me->pw_name : "root") << "\nlistener " << port_ << " 127.0.0.1\n"
                                               << (secure.empty() ? "allow_anonymous true\n" : secure + "allow_anonymous false\n")
                                               << "persistence true\npersistence_location " << dir_.string()
                                               << "/\nlog_dest file " << dir_.string() << "/mosquitto.log\n";
        start();
    }
    ~Broker() { stop(); }
    int port() const { return port_; }
    void start() {
        const std::string conf = (dir_ / "mosquitto.conf").string();
        std::vector<std::string> args = {"/usr/sbin/mosquitto", "-c", conf};
        std::vector<char*> argv;
        for (auto& a : args) argv.push_back(a.data());
        argv.push_back(nullptr);
        posix_spawn_file_actions_t fa;  // its warnings (run as root) to a file of its own
        posix_spawn_file_actions_init(&fa);
        const std::string err = (dir_ / "mosquitto.err").string();
        posix_spawn_file_actions_addopen(&fa, 2, err.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
        const int rc = posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ);
        posix_spawn_file_actions_destroy(&fa);
        if (rc != 0) throw std::runtime_error("spawn mosquitto");
        // Listening once a connection is taken.
        for (int i = 0; i < 500; ++i) {
            const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
            sockaddr_in a{};
            a.sin_family = AF_INET;
            a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
            a.sin_port = htons(static_cast<std::uint16_t>(port_));
            const bool up = ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
            ::close(fd);
            if (up) return;
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        throw std::runtime_error("mosquitto did not listen on " + std::to_string(port_));
    }
    void stop() {
        if (pid_ <= 0) return;
        ::kill(pid_, SIGTERM);
        waitpid(pid_, nullptr, 0);
        pid_ = -1;
    }

private:
    std::filesystem::path dir_;
    int port_;
    pid_t pid_ = -1;
};

// An MES's MQTT client: subscribed at QoS 1 to the station's topics with a
// session the broker keeps (clean_session false), recording every message.
class Subscriber {
public:
    struct Message {
        std::string topic, payload;
        bool retained = false;
    };
    // `ca_file`: over TLS, trusting it; `user`/`password`: the broker's
    // account; `cert_file`/`key_file`: its client certificate.
    Subscriber(int port, const std::string& topic, const std::string& ca_file = "", const std::string& user = "",
               const std::string& password = "", const std::string& host = "127.0.0.1", const std::string& cert_file = "",
               const std::string& key_file = "")
        : topic_(topic) {
        mosquitto_lib_init();
        m_ = mosquitto_new("mes-subscriber", false, this);
        if (!ca_file.empty())
            mosquitto_tls_set(m_, ca_file.c_str(), nullptr, cert_file.empty() ? nullptr : cert_file.c_str(),
                              key_file.empty() ? nullptr : key_file.c_str(), nullptr);
        if (!user.empty()) mosquitto_username_pw_set(m_, user.c_str(), password.c_str());
        mosquitto_connect_callback_set(m_, [](mosquitto* m, void* self, int rc) {
            if (rc == 0) mosquitto_subscribe(m, nullptr, static_cast<Subscriber*>(self)->topic_.c_str(), 1);
        });
        mosquitto_subscribe_callback_set(m_, [](mosquitto*, void* self, int, int, const int*) {
            static_cast<Subscriber*>(self)->subscribed_ = true;
        });
        mosquitto_message_callback_set(m_, [](mosquitto*, void* self, const mosquitto_message* msg) {
            auto* s = static_cast<Subscriber*>(self);
            std::lock_guard<std::mutex> lock(s->mu_);
            s->messages_.push_back({msg->topic, std::string(static_cast<const char*>(msg->payload), static_cast<std::size_t>(msg->payloadlen)),
                                    msg->retain});
        });
        mosquitto_reconnect_delay_set(m_, 1, 1, false);
        mosquitto_connect(m_, host.c_str(), port, 10);
        mosquitto_loop_start(m_);
        for (int i = 0; i < 500 && !subscribed_; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    ~Subscriber() {
        mosquitto_disconnect(m_);
        mosquitto_loop_stop(m_, false);
        mosquitto_destroy(m_);
    }
    std::vector<Message> messages() const {
        std::lock_guard<std::mutex> lock(mu_);
        return messages_;
    }
    bool subscribed() const { return subscribed_; }

private:
    std::string topic_;
    mosquitto* m_ = nullptr;
    std::atomic<bool> subscribed_{false};
    mutable std::mutex mu_;
    std::vector<Message> messages_;
};


}  // namespace tiltbench::testing_support
