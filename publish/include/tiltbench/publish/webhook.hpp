// A webhook (publisher.hpp's Transport): each event one HTTP POST of its
// message, signed with the receiver's shared secret.
//
//   POST <url>
//   Content-Type: application/json
//   X-Tiltbench-Event: determination
//   X-Tiltbench-Delivery: <the event's delivery id>
//   X-Tiltbench-Timestamp: <Unix seconds of this attempt>
//   X-Tiltbench-Signature: sha256=<hex HMAC-SHA256(secret, timestamp + "." + body)>
//
// A 2xx acknowledges; anything else, or no answer within timeout_s, is a
// failed attempt. https is verified against the system's CA store, or
// ca_file's; the host name is checked against the certificate.
#pragma once

#include <memory>
#include <string>

#include "tiltbench/publish/publisher.hpp"

namespace tiltbench::publish {

struct WebhookSettings {
    std::string url;          // http:// or https://, with its path
    std::string secret_file;  // the shared secret, its trailing whitespace dropped; read at each attempt until read
    std::string ca_file;      // '' : the system's CA store
    double timeout_s = 10;    // to connect, and for the answer
    std::string user_agent = "tiltbench";
};

// "" when `url` is one a webhook can POST to, else why not (for the config's checks).
std::string webhook_url_problem(const std::string& url);
std::unique_ptr<Transport> make_webhook(WebhookSettings settings);

// The X-Tiltbench-Signature value: "sha256=" + hex HMAC-SHA256(secret, timestamp + "." + body).
std::string webhook_signature(const std::string& secret, const std::string& timestamp, const std::string& body);

}  // namespace tiltbench::publish
