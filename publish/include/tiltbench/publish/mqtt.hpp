// MQTT (publisher.hpp's Transport) through libmosquitto: each event a QoS 1
// message on <prefix>/<station>/<event>, acknowledged by the broker's
// PUBACK; and the station's state, retained, on <prefix>/<station>/state
// (idle, running, paused, fault), with a last will of "offline" that the
// broker publishes when the station goes without a word. The connection is
// kept and made again by libmosquitto's own thread; the state is said again
// on every connection.
#pragma once

#include <memory>
#include <string>

#include "tiltbench/publish/publisher.hpp"

namespace tiltbench::publish {

struct MqttSettings {
    std::string host;
    int port = 1883;
    std::string topic_prefix = "tiltbench", station;  // topics <topic_prefix>/<station>/...
    std::string client_id;                            // '' : "tiltbench-<station>"
    std::string username, password_file;              // password_file: read at the start
    bool tls = false;
    std::string ca_file, cert_file, key_file;  // ca_file '' : the system's CA store
    double timeout_s = 10;                     // for a connection, and for each PUBACK
    int keepalive_s = 30;
};

// The MQTT transport with its station-state topic.
class MqttTransport : public Transport {
public:
    // The station's state as its retained topic says it: "idle", "running", "paused", "fault".
    virtual void station_state(const std::string& word) = 0;
};

std::unique_ptr<MqttTransport> make_mqtt(MqttSettings settings);

}  // namespace tiltbench::publish
