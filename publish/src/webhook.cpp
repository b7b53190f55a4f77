// A webhook (webhook.hpp) over cpp-httplib, HMAC-SHA256 by libsodium.
#include "tiltbench/publish/webhook.hpp"

#include <httplib.h>
#include <sodium.h>

#include <atomic>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <chrono>
#include <fstream>
#include <mutex>
#include <sstream>

namespace tiltbench::publish {

namespace {

struct Url {
    std::string scheme_host_port, path;  // "https://mes.example:8443", "/hook?x=1"
};

std::optional<Url> parse(const std::string& url, std::string* why = nullptr) {
    const auto fail = [&](const std::string& w) -> std::optional<Url> {
        if (why) *why = w;
        return std::nullopt;
    };
    const auto colon = url.find("://");
    if (colon == std::string::npos) return fail("is not a URL (http://host[:port]/path or https://...)");
    const std::string scheme = url.substr(0, colon);
    if (scheme != "http" && scheme != "https") return fail("must be http:// or https://, not " + scheme + "://");
    const auto slash = url.find('/', colon + 3);
    const std::string authority = url.substr(colon + 3, slash == std::string::npos ? std::string::npos : slash - colon - 3);
    if (authority.empty()) return fail("names no host");
    if (authority.find('@') != std::string::npos) return fail("must not carry a user or password (the secret is secret_file's)");
    for (const char c : url)
        if (static_cast<unsigned char>(c) <= ' ' || c == 0x7f) return fail("has a space or control character");
    return Url{scheme + "://" + authority, slash == std::string::npos ? "/" : url.substr(slash)};
}

std::string read_secret(const std::string& path, std::string& why) {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
        why = "cannot read the secret file " + path + ": " + std::strerror(errno);
        return {};
    }
    std::stringstream ss;
    ss << in.rdbuf();
    std::string s = ss.str();
    while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.pop_back();
    if (s.empty()) why = "the secret file " + path + " is empty";
    return s;
}

// What went wrong, in words (cpp-httplib's own names are one word each).
std::string failure(httplib::Error e) {
    switch (e) {
        case httplib::Error::Connection: return "cannot connect (refused, or no route)";
        case httplib::Error::ConnectionTimeout: return "the connection timed out";
        case httplib::Error::Read: return "no answer (the connection was closed, or the answer did not come within timeout_s)";
        case httplib::Error::Write: return "the request could not be sent (the connection was closed)";
        case httplib::Error::SSLConnection: return "the TLS handshake failed";
        case httplib::Error::SSLLoadingCerts: return "the CA certificates could not be loaded (ca_file, or the system's store)";
        case httplib::Error::SSLServerVerification: return "the receiver's certificate is not trusted";
        case httplib::Error::Canceled: return "cut off (the service is stopping)";
        default: return httplib::to_string(e);
    }
}

class Webhook : public Transport {
public:
    explicit Webhook(WebhookSettings s) : s_(std::move(s)), url_(*parse(s_.url)) {}
    const char* kind() const override { return "webhook"; }
    std::string target() const override { return s_.url; }
    bool connected() const override { return connected_.load(); }
    void stop() override {
        std::lock_guard<std::mutex> lock(mu_);
        if (client_) client_->stop();
    }
    Attempt send(const Delivery& d) override {
        Attempt a;
        std::string why;
        const std::string secret = read_secret(s_.secret_file, why);
        if (!why.empty()) {
            a.error = why;
            return a;
        }
        const std::string ts = std::to_string(std::chrono::duration_cast<std::chrono::seconds>(
                                                  std::chrono::system_clock::now().time_since_epoch()).count());
        httplib::Headers h = {{"X-Tiltbench-Event", db::to_string(d.kind)},
                              {"X-Tiltbench-Delivery", d.delivery_id},
                              {"X-Tiltbench-Timestamp", ts},
                              {"X-Tiltbench-Signature", webhook_signature(secret, ts, d.body)},
                              {"User-Agent", s_.user_agent}};
        httplib::Client* c = client();
        auto res = c->Post(url_.path, h, d.body, "application/json");
        if (!res) {
            connected_ = false;
            a.error = failure(res.error());
            if (res.error() == httplib::Error::SSLServerVerification)
                a.error += " (certificate: " + std::string(X509_verify_cert_error_string(c->get_openssl_verify_result())) + ")";
            return a;
        }
        connected_ = true;
        a.answered = true;
        a.acknowledged = res->status >= 200 && res->status < 300;
        if (!a.acknowledged) a.error = "HTTP " + std::to_string(res->status) + (res->reason.empty() ? "" : " " + res->reason);
        return a;
    }

private:
    httplib::Client* client() {
        std::lock_guard<std::mutex> lock(mu_);
        if (!client_) {
            client_ = std::make_unique<httplib::Client>(url_.scheme_host_port);
            const auto t = std::chrono::duration<double>(s_.timeout_s);
            client_->set_connection_timeout(std::chrono::duration_cast<std::chrono::microseconds>(t));
            client_->set_read_timeout(std::chrono::duration_cast<std::chrono::microseconds>(t));
            client_->set_write_timeout(std::chrono::duration_cast<std::chrono::microseconds>(t));
            client_->set_keep_alive(true);
            client_->set_tcp_nodelay(true);  // headers and body go at once, not 40 ms apart (Nagle against delayed ACKs)
            client_->enable_server_certificate_verification(true);
            if (!s_.ca_file.empty()) client_->set_ca_cert_path(s_.ca_file.c_str());
        }
        return client_.get();
    }

    WebhookSettings s_;
    Url url_;
    std::mutex mu_;
    std::unique_ptr<httplib::Client> client_;
    std::atomic<bool> connected_{false};
};

}  // namespace

std::string webhook_url_problem(const std::string& url) {
    std::string why;
    return parse(url, &why) ? "" : why;
}

std::unique_ptr<Transport> make_webhook(WebhookSettings settings) { return std::make_unique<Webhook>(std::move(settings)); }

std::string webhook_signature(const std::string& secret, const std::string& timestamp, const std::string& body) {
    crypto_auth_hmacsha256_state st;
    crypto_auth_hmacsha256_init(&st, reinterpret_cast<const unsigned char*>(secret.data()), secret.size());
    crypto_auth_hmacsha256_update(&st, reinterpret_cast<const unsigned char*>(timestamp.data()), timestamp.size());
    crypto_auth_hmacsha256_update(&st, reinterpret_cast<const unsigned char*>("."), 1);
    crypto_auth_hmacsha256_update(&st, reinterpret_cast<const unsigned char*>(body.data()), body.size());
    unsigned char mac[crypto_auth_hmacsha256_BYTES];
    crypto_auth_hmacsha256_final(&st, mac);
    char hex[2 * crypto_auth_hmacsha256_BYTES + 1];
    sodium_bin2hex(hex, sizeof hex, mac, sizeof mac);
    return std::string("sha256=") + hex;
}

}  // namespace tiltbench::publish
