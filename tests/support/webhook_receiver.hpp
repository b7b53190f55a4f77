// Test helper: a webhook receiver as an MES would run one, on a free
// loopback port (cpp-httplib's server): it checks each POST's signature
// (HMAC-SHA256 by OpenSSL, not the station's own code), deduplicates on the
// delivery id, and records every request it got. It can be made to answer
// an error, to answer slowly, to refuse one event, or to be down (stopped,
// then listening again on the same port).
#pragma once

#include <httplib.h>
#include <openssl/hmac.h>

#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <map>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace tiltbench::testing_support {

class WebhookReceiver {
public:
    struct Request {
        std::string event, delivery_id, timestamp, body;
        bool signature_ok = false;
        int answered = 0;  // the status it was answered with
    };

    explicit WebhookReceiver(std::string secret, int port = 0) : secret_(std::move(secret)) {
        port_ = port;
        start();
    }
    // Over https with this certificate and key (PEM files).
    WebhookReceiver(std::string secret, std::string cert_file, std::string key_file)
        : secret_(std::move(secret)), cert_(std::move(cert_file)), key_(std::move(key_file)) {
        start();
    }
    ~WebhookReceiver() { down(); }
    WebhookReceiver(const WebhookReceiver&) = delete;
    WebhookReceiver& operator=(const WebhookReceiver&) = delete;

    int port() const { return port_; }
    // Stopped: connections to its port are refused.
    void down() {
        if (!server_) return;
        server_->stop();
        thread_.join();
        server_.reset();
    }
    void up() {
        if (!server_) start();
    }
    void answer_with(int status) { status_ = status; }       // 200 again: normal
    void answer_after(double seconds) { delay_s_ = seconds; }  // 0: at once
    void refuse_seq(std::int64_t seq) { refused_seq_ = seq; }   // 0: none

    std::vector<Request> requests() const {
        std::lock_guard<std::mutex> lock(mu_);
        return requests_;
    }
    // The first accepted (2xx) request of each delivery id, in the order accepted.
    std::vector<Request> accepted() const {
        std::lock_guard<std::mutex> lock(mu_);
        std::vector<Request> out;
        std::set<std::string> seen;
        for (const auto& r : requests_)
            if (r.answered / 100 == 2 && seen.insert(r.delivery_id).second) out.push_back(r);
        return out;
    }
    std::size_t accepted_count() const { return accepted().size(); }

    static std::string hmac_hex(const std::string& key, const std::string& text) {
        unsigned char mac[EVP_MAX_MD_SIZE];
        unsigned int n = 0;
        HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), reinterpret_cast<const unsigned char*>(text.data()), text.size(),
             mac, &n);
        static const char* hex = "0123456789abcdef";
        std::string out;
        for (unsigned int i = 0; i < n; ++i) {
            out += hex[mac[i] >> 4];
            out += hex[mac[i] & 15];
        }
        return out;
    }

private:
    void start() {
        if (cert_.empty()) server_ = std::make_unique<httplib::Server>();
        else server_ = std::make_unique<httplib::SSLServer>(cert_.c_str(), key_.c_str());
        server_->Post("/hook", [this](const httplib::Request& rq, httplib::Response& res) { handle(rq, res); });
        if (port_ == 0) {
            port_ = server_->bind_to_any_port("127.0.0.1");
        } else {
            bool bound = false;
            for (int i = 0; i < 200 && !(bound = server_->bind_to_port("127.0.0.1", port_)); ++i)
                std::this_thread::sleep_for(std::chrono::milliseconds(25));
            if (!bound) throw std::runtime_error("WebhookReceiver: cannot listen again on port " + std::to_string(port_));
        }
        if (port_ <= 0) throw std::runtime_error("WebhookReceiver: cannot listen");
        thread_ = std::thread([this] { server_->listen_after_bind(); });
        while (!server_->is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    void handle(const httplib::Request& rq, httplib::Response& res) {
        Request r;
        r.event = rq.get_header_value("X-Tiltbench-Event");
        r.delivery_id = rq.get_header_value("X-Tiltbench-Delivery");
        r.timestamp = rq.get_header_value("X-Tiltbench-Timestamp");
        r.body = rq.body;
        r.signature_ok = rq.get_header_value("Content-Type") == "application/json" &&
                         rq.get_header_value("X-Tiltbench-Signature") == "sha256=" + hmac_hex(secret_, r.timestamp + "." + r.body);
        if (const double d = delay_s_.load(); d > 0) std::this_thread::sleep_for(std::chrono::duration<double>(d));
        int status = status_.load();
        if (!r.signature_ok) status = 401;
        const auto j = nlohmann::json::parse(r.body, nullptr, false);
        if (refused_seq_ && j.is_object() && j.value("seq", std::int64_t{0}) == refused_seq_) status = 422;
        r.answered = status;
        {
            std::lock_guard<std::mutex> lock(mu_);
            requests_.push_back(r);
        }
        res.status = status;
        res.set_content(status / 100 == 2 ? "{\"ok\":true}" : "{\"ok\":false}", "application/json");
    }

    std::string secret_, cert_, key_;
    int port_ = 0;
    std::unique_ptr<httplib::Server> server_;
    std::thread thread_;
    std::atomic<int> status_{200};
    std::atomic<double> delay_s_{0};
    std::atomic<std::int64_t> refused_seq_{0};
    mutable std::mutex mu_;
    std::vector<Request> requests_;
};

}  // namespace tiltbench::testing_support
