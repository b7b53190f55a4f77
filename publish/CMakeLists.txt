# tiltbench_publish: the station's events to the factory (issue 33): their
# messages (message.cpp), the publisher's thread (publisher.cpp), a webhook
# (webhook.cpp, cpp-httplib with OpenSSL, HMAC by libsodium), MQTT
# (mqtt.cpp, libmosquitto).
find_package(PkgConfig REQUIRED)
pkg_check_modules(PUBLISH_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pkg_check_modules(PUBLISH_SODIUM REQUIRED IMPORTED_TARGET libsodium)
pkg_check_modules(PUBLISH_MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
find_package(OpenSSL REQUIRED)
find_package(nlohmann_json REQUIRED)

add_library(tiltbench_publish STATIC src/message.cpp src/publisher.cpp src/webhook.cpp src/mqtt.cpp)
target_include_directories(tiltbench_publish PUBLIC include)
target_link_libraries(tiltbench_publish PUBLIC tiltbench_db
  PRIVATE tiltbench_core nlohmann_json::nlohmann_json PkgConfig::PUBLISH_HTTPLIB PkgConfig::PUBLISH_SODIUM PkgConfig::PUBLISH_MOSQUITTO OpenSSL::SSL OpenSSL::Crypto)
