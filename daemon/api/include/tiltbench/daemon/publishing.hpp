// The station's publishers (config "publish"; publish/publisher.hpp), as the
// service runs them: started with the station, told of the engine's state
// (the MQTT state topic; a fault is an event of its own), and shown in
// /health, /metrics, GET /api/v1/publish and `tiltbench station`.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "tiltbench/config/config.hpp"
#include "tiltbench/daemon/engine.hpp"
#include "tiltbench/publish/publisher.hpp"

namespace tiltbench::publish {
class MqttTransport;
}

namespace tiltbench::daemon {

// What the MQTT state topic says of a station in this engine state: idle, running, paused, fault.
const char* station_state_word(const Progress& p);
// A fault: a run failed, or paused for anything but the operator.
bool is_fault(const Progress& p);

class Publishing {
public:
    // The config's publishers, started; none (nullptr) when it has none.
    // `api_port`: for the default base_url (http://<host name>:<port>).
    static std::unique_ptr<Publishing> start(const config::Station& station, int api_port,
                                             std::function<void(int level, const std::string& message)> log);
    ~Publishing();  // stops them
    Publishing(const Publishing&) = delete;
    Publishing& operator=(const Publishing&) = delete;

    // From the engine's thread: the state topic, and a fault event when a fault begins.
    void progress(const Progress& p);
    void wake();  // events were committed, or dead letters asked for again
    // The fault events a full disk refused, written now if the database takes
    // them (the service's tick). How many still wait.
    std::size_t write_kept();
    std::vector<publish::PublisherStatus> statuses() const;
    bool has(const std::string& name) const;
    // GET /api/v1/publish: each publisher's status; /health's "publish".
    nlohmann::json status_json() const;
    // GET /api/v1/publish/{name}/dead-letters (NotFound: no such publisher).
    nlohmann::json dead_letters_json(const std::string& name);
    // POST /api/v1/publish/{name}/retry: its dead letters asked for again, and
    // a wait to retry cut short. How many dead letters (NotFound: no such publisher).
    std::int64_t retry(const std::string& name);
    const std::string& database_path() const { return database_path_; }

private:
    Publishing() = default;
    struct Faults;
    std::string database_path_;
    std::vector<std::unique_ptr<publish::Publisher>> publishers_;
    publish::MqttTransport* mqtt_ = nullptr;  // the MQTT publisher's transport (it owns it), if any
    std::unique_ptr<Faults> faults_;
};

}  // namespace tiltbench::daemon
