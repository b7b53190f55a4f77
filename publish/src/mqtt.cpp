// MQTT (mqtt.hpp) through libmosquitto's threaded interface.
#include "tiltbench/publish/mqtt.hpp"

#include <mosquitto.h>

#include <chrono>
#include <cstdio>
#include <condition_variable>
#include <fstream>
#include <mutex>
#include <set>
#include <sstream>

namespace tiltbench::publish {

namespace {

struct Library {  // mosquitto_lib_init once for the process
    Library() { mosquitto_lib_init(); }
};

std::string seconds_text(double s) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g s", s);
    return buf;
}

std::string read_file_trimmed(const std::string& path, std::string& why) {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
        why = "cannot read " + path;
        return {};
    }
    std::stringstream ss;
    ss << in.rdbuf();
    std::string s = ss.str();
    while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
    return s;
}

class Mqtt : public MqttTransport {
public:
    explicit Mqtt(MqttSettings s) : s_(std::move(s)) {
        static Library lib;
        base_ = s_.topic_prefix + "/" + s_.station;
        const std::string id = s_.client_id.empty() ? "tiltbench-" + s_.station : s_.client_id;
        m_ = mosquitto_new(id.c_str(), true, this);
        if (!m_) {
            setup_error_ = "mosquitto_new failed";
            return;
        }
        mosquitto_int_option(m_, MOSQ_OPT_PROTOCOL_VERSION, MQTT_PROTOCOL_V311);
        mosquitto_connect_callback_set(m_, [](mosquitto*, void* self, int rc) { static_cast<Mqtt*>(self)->on_connect(rc); });
        mosquitto_disconnect_callback_set(m_, [](mosquitto*, void* self, int rc) { static_cast<Mqtt*>(self)->on_disconnect(rc); });
        mosquitto_publish_callback_set(m_, [](mosquitto*, void* self, int mid) { static_cast<Mqtt*>(self)->on_publish(mid); });
        // A connect that fails or stalls in libmosquitto's own loop (its TLS handshake, a CONNECT never
        // answered) calls back nothing: its log says how far it got.
        mosquitto_log_callback_set(m_, [](mosquitto*, void* self, int level, const char* text) {
            if (text) static_cast<Mqtt*>(self)->on_log(level, text);
        });
        const std::string state_topic = base_ + "/state";
        mosquitto_will_set(m_, state_topic.c_str(), 7, "offline", 1, true);
        if (!s_.username.empty()) {
            std::string why;
            const std::string pw = s_.password_file.empty() ? "" : read_file_trimmed(s_.password_file, why);
            if (!why.empty()) setup_error_ = "the MQTT password: " + why;
            mosquitto_username_pw_set(m_, s_.username.c_str(), s_.password_file.empty() ? nullptr : pw.c_str());
        }
        if (s_.tls) {
            const int rc = mosquitto_tls_set(m_, s_.ca_file.empty() ? nullptr : s_.ca_file.c_str(),
                                             s_.ca_file.empty() ? "/etc/ssl/certs" : nullptr,
                                             s_.cert_file.empty() ? nullptr : s_.cert_file.c_str(),
                                             s_.key_file.empty() ? nullptr : s_.key_file.c_str(), nullptr);
            if (rc != MOSQ_ERR_SUCCESS) setup_error_ = std::string("MQTT TLS: ") + mosquitto_strerror(rc);
        }
        mosquitto_reconnect_delay_set(m_, 1, 10, true);
        if (!setup_error_.empty()) return;
        mosquitto_connect_async(m_, s_.host.c_str(), s_.port, s_.keepalive_s);  // a failure here is retried by the loop
        mosquitto_loop_start(m_);
    }
    ~Mqtt() override {
        if (!m_) return;
        if (connected()) {  // a clean goodbye: the broker sends no will for it, so say it
            int mid = 0;
            if (publish_waited(base_ + "/state", "offline", true, mid) == MOSQ_ERR_SUCCESS) wait_ack(mid, 2.0);
        }
        mosquitto_disconnect(m_);
        mosquitto_loop_stop(m_, false);
        mosquitto_destroy(m_);
    }
    const char* kind() const override { return "mqtt"; }
    std::string target() const override { return std::string(s_.tls ? "mqtts://" : "mqtt://") + s_.host + ":" + std::to_string(s_.port); }
    bool connected() const override {
        std::lock_guard<std::mutex> lock(mu_);
        return connected_;
    }
    void stop() override {
        std::lock_guard<std::mutex> lock(mu_);
        stopping_ = true;
        cv_.notify_all();
    }
    Attempt send(const Delivery& d) override {
        Attempt a;
        if (!setup_error_.empty()) {
            a.error = setup_error_;
            return a;
        }
        if (!wait_connected(s_.timeout_s)) {
            std::lock_guard<std::mutex> lock(mu_);
            // No CONNACK and no disconnect yet: libmosquitto retries a failed TCP connect without a word.
            const std::string none = "no session within " + seconds_text(s_.timeout_s) + no_session();
            a.error = "not connected to the broker: " + (last_error_.empty() ? none : last_error_);
            return a;
        }
        const std::string topic = base_ + "/" + db::to_string(d.kind);
        int mid = 0;
        const int rc = publish_waited(topic, d.body, false, mid);
        if (rc != MOSQ_ERR_SUCCESS) {
            a.error = std::string("publish: ") + mosquitto_strerror(rc);
            return a;
        }
        if (!wait_ack(mid, s_.timeout_s)) {
            a.error = "no PUBACK from the broker within " + std::to_string(static_cast<int>(s_.timeout_s)) + " s";
            return a;
        }
        a.acknowledged = a.answered = true;
        return a;
    }
    void station_state(const std::string& word) override {
        {
            std::lock_guard<std::mutex> lock(mu_);
            if (word == state_) return;
            state_ = word;
            if (!connected_) return;  // said on connecting
        }
        say_state(word);
    }

private:
    void say_state(const std::string& word) {
        const std::string t = base_ + "/state";
        mosquitto_publish(m_, nullptr, t.c_str(), static_cast<int>(word.size()), word.data(), 1, true);
    }
    void on_connect(int rc) {
        std::string state;
        {
            std::lock_guard<std::mutex> lock(mu_);
            connected_ = rc == 0;
            last_error_ = rc == 0 ? "" : std::string("refused: ") + mosquitto_connack_string(rc);
            if (rc == 0) forget_log();
            state = state_;
            cv_.notify_all();
        }
        if (rc == 0 && !state.empty()) say_state(state);
    }
    // Its own lock: libmosquitto logs from calls made under mu_ (a publish).
    void on_log(int level, const std::string& text) {
        std::lock_guard<std::mutex> lock(log_mu_);
        if (level & MOSQ_LOG_ERR) logged_error_ = text;
        if (text.find("sending CONNECT") != std::string::npos) connect_sent_ = true;
    }
    void forget_log() {
        std::lock_guard<std::mutex> lock(log_mu_);
        logged_error_.clear();
        connect_sent_ = false;
    }
    // Why there is no session, as far as the log tells.
    std::string no_session() const {
        std::lock_guard<std::mutex> lock(log_mu_);
        const std::string tls_files = " (over TLS: tls.ca_file, tls.cert_file, tls.key_file)";
        if (!logged_error_.empty()) return ": " + logged_error_ + (s_.tls ? tls_files : "");
        if (connect_sent_)
            return ": the broker took the connection and has not answered its CONNECT" +
                   std::string(s_.tls ? " (over TLS a broker that wants a client certificate, tls.cert_file and tls.key_file, or "
                                        "refuses this one may say nothing)"
                                      : "");
        return " (is it running and listening on " + s_.host + ":" + std::to_string(s_.port) + "?)";
    }
    void on_disconnect(int rc) {
        std::lock_guard<std::mutex> lock(mu_);
        const bool was_accepted = connected_;
        connected_ = false;
        // A refused CONNACK ends in a disconnect too: the broker's reason (not authorised, ...) is the one to keep.
        const bool refused = rc == MOSQ_ERR_CONN_REFUSED && last_error_.rfind("refused: ", 0) == 0;
        if (rc != 0 && !refused && !was_accepted)  // before its CONNACK: over TLS most often the handshake's verdict on us
            last_error_ = std::string("the broker closed the connection before accepting it (") + mosquitto_strerror(rc) + ")" +
                          (s_.tls ? "; over TLS it may want a client certificate (tls.cert_file, tls.key_file) or refuse this one" : "");
        else if (rc != 0 && !refused)
            last_error_ = std::string("connection lost: ") + mosquitto_strerror(rc);
        cv_.notify_all();
    }
    // A QoS 1 message whose PUBACK wait_ack(mid) waits for. Published under
    // the lock, so its PUBACK (on libmosquitto's thread) finds it waited for.
    int publish_waited(const std::string& topic, const std::string& payload, bool retain, int& mid) {
        std::lock_guard<std::mutex> lock(mu_);
        const int rc = mosquitto_publish(m_, &mid, topic.c_str(), static_cast<int>(payload.size()), payload.data(), 1, retain);
        if (rc == MOSQ_ERR_SUCCESS) waited_.insert(mid);
        return rc;
    }
    void on_publish(int mid) {
        std::lock_guard<std::mutex> lock(mu_);
        if (waited_.erase(mid)) acked_.insert(mid);  // the state's own messages are not waited for
        cv_.notify_all();
    }
    bool wait_connected(double seconds) {
        std::unique_lock<std::mutex> lock(mu_);
        return cv_.wait_for(lock, std::chrono::duration<double>(seconds), [&] { return connected_ || stopping_; }) && connected_;
    }
    bool wait_ack(int mid, double seconds) {
        std::unique_lock<std::mutex> lock(mu_);
        const bool got = cv_.wait_for(lock, std::chrono::duration<double>(seconds), [&] { return acked_.count(mid) > 0 || stopping_; });
        const bool acked = acked_.erase(mid) > 0;
        waited_.erase(mid);  // given up on: its PUBACK, if it comes, is nobody's
        return got && acked;
    }

    MqttSettings s_;
    std::string base_, setup_error_;
    mosquitto* m_ = nullptr;
    mutable std::mutex mu_;
    std::condition_variable cv_;
    bool connected_ = false, stopping_ = false;
    std::string last_error_, state_;
    mutable std::mutex log_mu_;
    std::string logged_error_;  // libmosquitto's last error in its log (a failed TLS handshake), under log_mu_
    bool connect_sent_ = false;  // its log said it sent a CONNECT, under log_mu_
    std::set<int> waited_, acked_;
};

}  // namespace

std::unique_ptr<MqttTransport> make_mqtt(MqttSettings settings) { return std::make_unique<Mqtt>(std::move(settings)); }

}  // namespace tiltbench::publish
