// Station config: the embedded default, the shipped examples, and every
// error reported at once with its JSON path.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <fstream>
#include <sstream>

#include "errors.hpp"
#include "files.hpp"
#include "tiltbench/config/config.hpp"
#include "tiltbench/core/json_reader.hpp"

using namespace tiltbench::config;
using tiltbench::testing_support::has_error;

namespace {
using tiltbench::testing_support::read_file;
}  // namespace

TEST(StationConfig, EmbeddedDefaultIsTheSimulatedBenchWithThreeDuts) {
    const auto l = load_station(default_station_json(), "(embedded)");
    ASSERT_TRUE(l.station) << l.errors.front();
    const auto& s = *l.station;
    EXPECT_EQ(s.accelerometer["type"], "sim");
    ASSERT_EQ(s.duts.size(), 3u);
    EXPECT_EQ(s.duts[2].channel, 2u);
    const auto* paper = s.profile("paper");
    ASSERT_TRUE(paper);
    ASSERT_EQ(paper->angles_deg.size(), 201u);
    EXPECT_EQ(paper->angles_deg.front(), -110.0);
    EXPECT_EQ(paper->angles_deg.back(), 90.0);
    EXPECT_EQ(s.default_profile, "symmetric");  // unbiased by a 2nd harmonic (issue 28)
    EXPECT_EQ(s.api.port, 8470);
    EXPECT_EQ(s.api.listen_address, "127.0.0.1");
    ASSERT_TRUE(s.limit("MA-100"));
    EXPECT_EQ(s.limit("MA-100")->estimator, "sine_fit");
    // The effective config has every default filled in, and loads again to the same.
    EXPECT_EQ(s.effective["profiles"][0]["samples_per_point"], 16);
    EXPECT_EQ(s.effective["api"]["max_body_bytes"], 65536);
    const auto again = load_station(s.effective.dump(), "(effective)");
    ASSERT_TRUE(again.station) << again.errors.front();
    EXPECT_EQ(again.station->effective, s.effective);
}

// The package's /etc/tiltbench/tiltbench.json: the embedded default with
// comments for people, which change nothing (the same effective config, so
// the same config_hash), at any depth.
TEST(StationConfig, TheShippedTemplateIsTheEmbeddedDefaultWithComments) {
    const auto text = read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/tiltbench.json");
    EXPECT_NE(text.find("\"//\""), std::string::npos);
    const auto tmpl = load_station(text, "tiltbench.json");
    ASSERT_TRUE(tmpl.station) << tmpl.errors.front();
    const auto def = load_station(default_station_json(), "(embedded)");
    ASSERT_TRUE(def.station);
    EXPECT_EQ(tmpl.station->effective, def.station->effective);
    EXPECT_TRUE(tmpl.warnings.empty());

    // A comment inside a driver block and a sim DUT is accepted and not stored;
    // a key that only looks like one is still unknown, with its path.
    auto j = nlohmann::json::parse(default_station_json());
    j["drivers"]["fixture"]["// why"] = "the plate of bench 2";
    j["drivers"]["accelerometer"]["duts"][0]["//"] = {"a list", "of lines"};
    const auto commented = load_station(j.dump(), "commented.json");
    ASSERT_TRUE(commented.station) << commented.errors.front();
    EXPECT_EQ(commented.station->effective, def.station->effective);
    j["drivers"]["fixture"]["/ why"] = "one slash";
    const auto bad = load_station(j.dump(), "bad.json");
    EXPECT_FALSE(bad.station);
    EXPECT_TRUE(has_error(bad.errors, "drivers.fixture./ why: unknown key")) << ::testing::PrintToString(bad.errors);
}

TEST(StationConfig, DenseZonesMergeIntoTheAngleList) {
    const auto l = load_station(default_station_json(), "(embedded)");
    const auto* quick = l.station->profile("quick");
    ASSERT_TRUE(quick);
    // -180..0 every 5 (37) plus -110..-70 every 1 (41), of which 9 coincide:
    // a whole 20 deg derivative window about every angle of the -90 deg zone.
    EXPECT_EQ(quick->angles_deg.size(), 37u + 41u - 9u);
    EXPECT_TRUE(std::is_sorted(quick->angles_deg.begin(), quick->angles_deg.end()));
    const auto* derivative = l.station->profile("derivative");
    ASSERT_TRUE(derivative);
    EXPECT_EQ(derivative->angles_deg.size(), 221u);  // -110..+110: both extrema with a whole window
}

TEST(StationConfig, ModbusDemoExampleLoadsWithTheShippedPresets) {
    auto text = read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/station-modbus-demo.json");
    auto j = nlohmann::json::parse(text);
    j["presets_dir"] = std::string(TILTBENCH_SOURCE_DIR) + "/config/devices";
    const auto l = load_station(j.dump(), "station-modbus-demo.json");
    ASSERT_TRUE(l.station) << l.errors.front();
    EXPECT_EQ(l.station->fixture["type"], "modbus_tcp");
    EXPECT_EQ(l.station->default_profile, "quick");
}

// The effective config a run stores and hashes holds each preset's keys, so
// a preset file edited between two runs gives them different config hashes.
TEST(StationConfig, PresetsAreExpandedInTheEffectiveConfig) {
    namespace fs = std::filesystem;
    const fs::path dir = fs::temp_directory_path() / ("tiltbench-presets-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    fs::copy(std::string(TILTBENCH_SOURCE_DIR) + "/config/devices", dir, fs::copy_options::recursive);
    auto j = nlohmann::json::parse(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/station-modbus-demo.json"));
    j["presets_dir"] = dir.string();
    const auto first = load_station(j.dump(), "demo");
    ASSERT_TRUE(first.station) << first.errors.front();
    const auto& acc = first.station->effective["drivers"]["accelerometer"];
    EXPECT_FALSE(acc.contains("preset"));
    EXPECT_TRUE(acc.contains("channels") || acc.contains("registers") || acc.size() > 4) << acc.dump();
    EXPECT_EQ(first.station->effective["expanded_presets"]["drivers.accelerometer"],
              j["drivers"]["accelerometer"]["preset"]);
    // The effective config loads again as it is, to the same effective config.
    const auto again = load_station(first.station->effective.dump(), "effective");
    ASSERT_TRUE(again.station) << again.errors.front();
    EXPECT_TRUE(again.station->effective == first.station->effective);
    // Edit the preset file: the effective config (and so config_hash) changes.
    const std::string name = j["drivers"]["accelerometer"]["preset"];
    auto preset = nlohmann::json::parse(read_file((dir / (name + ".json")).string()));
    preset["description"] = "edited";  // not part of a device's map: no change
    std::ofstream((dir / (name + ".json")).string()) << preset.dump();
    EXPECT_TRUE(load_station(j.dump(), "demo").station->effective == first.station->effective);
    const std::string before = first.station->effective["drivers"]["accelerometer"].dump();
    ASSERT_TRUE(preset.contains("channels")) << preset.dump();
    preset["channels"][0]["name"] = "ain1-renamed";  // a change to the device's map
    std::ofstream((dir / (name + ".json")).string()) << preset.dump();
    const auto edited = load_station(j.dump(), "demo");
    ASSERT_TRUE(edited.station) << edited.errors.front();
    EXPECT_EQ(edited.station->effective["drivers"]["accelerometer"]["channels"][0]["name"], "ain1-renamed");
    EXPECT_TRUE(edited.station->effective.dump() != first.station->effective.dump());
    fs::remove_all(dir);
}

// Two devices at one address on one bus answer each other's requests:
// refused at load (and so by --check-config), naming both.
TEST(StationConfig, TwoDevicesAtOneAddressOnABusAreRefused) {
    auto j = nlohmann::json::parse(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/station-modbus-demo.json"));
    j["presets_dir"] = std::string(TILTBENCH_SOURCE_DIR) + "/config/devices";
    j["drivers"]["inclinometer"]["unit_id"] = 1;  // the accelerometer's, behind the same gateway
    auto l = load_station(j.dump(), "demo");
    ASSERT_FALSE(l.station);
    ASSERT_EQ(l.errors.size(), 1u) << l.errors.front();
    EXPECT_EQ(l.errors[0], "demo: drivers.accelerometer.unit_id: unit_id 1 is drivers.inclinometer's too, on tcp:127.0.0.1:1502: "
                           "two devices at one address on a bus answer each other's requests; give each its own (the "
                           "device's manual says how to set it)");
    // On RS-485: the same slave_id on one serial line; another line is another bus.
    for (const char* role : {"fixture", "inclinometer", "accelerometer"}) {
        auto& d = j["drivers"][role];
        d["type"] = "modbus_rtu";
        d.erase("host");
        d.erase("port");
        d.erase("unit_id");
        d["device"] = "/dev/ttyUSB0";
        d["baud"] = 9600;
        d["slave_id"] = 7;
    }
    j["drivers"]["fixture"]["device"] = "/dev/ttyUSB1";
    l = load_station(j.dump(), "demo");
    ASSERT_FALSE(l.station);
    ASSERT_EQ(l.errors.size(), 1u) << l.errors.front();
    EXPECT_NE(l.errors[0].find("drivers.accelerometer.slave_id: slave_id 7 is drivers.inclinometer's too, on rtu:/dev/ttyUSB0"),
              std::string::npos)
        << l.errors[0];
    j["drivers"]["inclinometer"]["slave_id"] = 80;
    l = load_station(j.dump(), "demo");
    EXPECT_TRUE(l.station) << l.errors.front();
}

// A profile the inclinometer's axis cannot read is refused: the WitMotion's
// pitch covers -90..+90 deg, and the paper's sweep starts at -110.
TEST(StationConfig, AProfileBeyondTheInclinometersAxisIsRefused) {
    auto j = nlohmann::json::parse(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/station-modbus-demo.json"));
    j["presets_dir"] = std::string(TILTBENCH_SOURCE_DIR) + "/config/devices";
    auto l = load_station(j.dump(), "demo");
    ASSERT_TRUE(l.station) << l.errors.front();  // roll covers -180..+180
    EXPECT_EQ(l.station->effective["drivers"]["inclinometer"]["angle_range_deg"], nlohmann::json::array({-180, 180}));
    j["drivers"]["inclinometer"]["preset"] = "witmotion-wt901c-485-pitch";  // the pitch axis: -90..+90 only
    l = load_station(j.dump(), "demo");
    ASSERT_FALSE(l.station);
    ASSERT_EQ(l.errors.size(), 2u);  // both profiles start at -110
    EXPECT_EQ(l.errors[0], "demo: profiles[0]: the profile's angles -110.0 to +90.0 deg leave what the inclinometer's axis reads "
                           "(-90.0 to +90.0 deg, drivers.inclinometer.angle_range_deg): use an axis that covers the sweep, or "
                           "keep the profile within it");
    j["drivers"]["inclinometer"]["angle_range_deg"] = {90, -90};
    l = load_station(j.dump(), "demo");
    ASSERT_FALSE(l.station);
    EXPECT_NE(l.errors[0].find("drivers.inclinometer.angle_range_deg: must be [min, max] in degrees"), std::string::npos)
        << l.errors[0];
}

TEST(StationConfig, InstrumentsAreReadAndTheirDatesChecked) {
    auto j = nlohmann::json::parse(default_station_json());
    j["instruments"] = {{"inclinometer", {{"model", "WitMotion WT901C-485"}, {"serial", "WT-42"}, {"calibration_due", "2027-02-28"}}},
                        {"fixture", {{"serial", "AZ-7"}}}};
    const auto ok = load_station(j.dump(), "c");
    ASSERT_TRUE(ok.station) << ok.errors.front();
    EXPECT_EQ(ok.station->inclinometer_identity.serial, "WT-42");
    EXPECT_EQ(ok.station->inclinometer_identity.calibration_due, "2027-02-28");
    EXPECT_EQ(ok.station->fixture_identity.serial, "AZ-7");
    EXPECT_EQ(ok.station->effective["instruments"]["inclinometer"]["model"], "WitMotion WT901C-485");
    j["instruments"]["inclinometer"]["calibration_due"] = "2027-02-29";  // not a leap year
    j["instruments"]["fixture"]["colour"] = "red";
    const auto bad = load_station(j.dump(), "c");
    ASSERT_FALSE(bad.station);
    ASSERT_EQ(bad.errors.size(), 2u);
    EXPECT_NE(bad.errors[0].find("instruments.inclinometer.calibration_due: '2027-02-29' is not a date YYYY-MM-DD"),
              std::string::npos)
        << bad.errors[0];
    EXPECT_NE(bad.errors[1].find("instruments.fixture"), std::string::npos) << bad.errors[1];
}

TEST(StationConfig, EveryErrorAtOnceWithItsPath) {
    auto j = nlohmann::json::parse(default_station_json());
    j["drivers"]["fixture"]["slew_deg_per_s"] = -3;
    j["drivers"]["inclinometer"]["type"] = "astrolabe";
    j["duts"][1]["channel"] = 7;
    j["duts"][2]["slot"] = "A";
    j["profiles"][0]["ranges"][0]["step_deg"] = 0;
    j["profiles"][1]["samples_per_point"] = "many";
    j["default_profile"] = "fastest";
    j["limits"][0]["estimator"] = "guess";
    j["api"]["port"] = 70000;
    j["colour"] = "blue";
    j["fixture_offset"] = {{"apply", "yes"}, {"max_age_days", -1}, {"use", true}};
    const auto l = load_station(j.dump(), "tiltbench.json");
    EXPECT_FALSE(l.station);
    for (const char* e : {"tiltbench.json: drivers.fixture.slew_deg_per_s: must be between 0.01 and 1000, not -3",
                          "tiltbench.json: drivers.inclinometer.type: unknown inclinometer type 'astrolabe'",
                          "tiltbench.json: duts[1].channel: the accelerometer has 3 channel(s) (0 to 2)",
                          "tiltbench.json: duts[2].slot: slot 'A' is listed twice",
                          "tiltbench.json: profiles[0].ranges[0].step_deg: must be between",
                          "tiltbench.json: profiles[1].samples_per_point: must be a whole number, not string",
                          "tiltbench.json: default_profile: no profile named 'fastest'",
                          "tiltbench.json: limits[0].estimator: must be one of sine_fit, harmonic_fit",
                          "tiltbench.json: api.port: must be between 1 and 65535, not 70000",
                          "tiltbench.json: colour: unknown key",
                          "tiltbench.json: fixture_offset.apply: must be",
                          "tiltbench.json: fixture_offset.max_age_days: must be between 0 and 3650, not -1",
                          "tiltbench.json: fixture_offset.use: unknown key"})
        EXPECT_TRUE(has_error(l.errors, e)) << "missing: " << e;
    EXPECT_GE(l.errors.size(), 13u);
}

// Issue 29: the names a config gives the records (station, fixture, slot,
// part number, profile) keep the records' one text rule, refused at load with
// their paths (a bidi control, a space at an end, a '/', NFD, empty), not at
// the first write of a run; the values are not echoed (they may not print as
// what they are).
TEST(StationConfig, TheNamesItGivesTheRecordsKeepTheirTextRule) {
    auto j = nlohmann::json::parse(default_station_json());
    j["station"] = "sim\u202estation";
    j["fixture_name"] = " plate";
    j["duts"][0]["slot"] = "A/1";
    j["limits"][0]["part_number"] = "MA-100\u2064";
    j["profiles"][1]["name"] = "";
    j["profiles"][2]["name"] = "E\u0301";  // decomposed: not NFC
    const auto l = load_station(j.dump(), "t.json");
    EXPECT_FALSE(l.station);
    for (const char* e : {"t.json: station: contains a bidirectional control (U+202E) at byte 3",
                          "t.json: fixture_name: begins or ends with a space", "t.json: duts[0].slot: ",
                          "t.json: limits[0].part_number: ", "t.json: profiles[1].name: must not be empty",
                          "t.json: profiles[2].name: "})
        EXPECT_TRUE(has_error(l.errors, e)) << "missing: " << e << "\n" << ::testing::PrintToString(l.errors);
    for (const auto& e : l.errors) EXPECT_EQ(e.find("\u202e"), std::string::npos) << e;
    EXPECT_TRUE(load_station(default_station_json(), "ok.json").station);
}

TEST(StationConfig, MalformedAndMissing) {
    EXPECT_TRUE(has_error(load_station("{\"station\": ", "x.json").errors, "x.json: not valid JSON"));
    const auto l = load_station("{}", "x.json");
    EXPECT_TRUE(has_error(l.errors, "x.json: drivers: is required"));
    EXPECT_TRUE(has_error(l.errors, "x.json: duts: is required"));
    EXPECT_TRUE(has_error(l.errors, "x.json: profiles: is required"));
    auto j = nlohmann::json::parse(default_station_json());
    j["profiles"][0]["ranges"] = {{{"from_deg", 0}, {"to_deg", 3}, {"step_deg", 1}}};
    EXPECT_TRUE(has_error(load_station(j.dump(), "x.json").errors, "x.json: profiles[0].ranges: the profile has 4 angle(s); at least 5"));
}

// Found by fuzz_config: a number too large for a double threw out_of_range
// (not parse_error) out of the loader: tiltbenchd --check-config aborted.
TEST(StationConfig, ANumberTooLargeIsAnErrorNotACrash) {
    const auto l = load_station("{\"station\": \"s\", \"drivers\": {\"x\": 5555555E5555555555}}", "big.json");
    EXPECT_FALSE(l.station);
    EXPECT_TRUE(has_error(l.errors, "big.json: not valid JSON")) << l.errors.front();
    EXPECT_TRUE(has_error(l.errors, "number overflow")) << l.errors.front();
}

TEST(StationConfig, AKeyTwiceInOneObjectIsAnErrorWithItsPath) {
    std::string text = default_station_json();
    text.replace(text.rfind("\"duts\": ["), 0, "\"duts\": 7, ");  // the top-level one (the sim accelerometer has its own)
    const auto l = load_station(text, "dup.json");
    EXPECT_FALSE(l.station);
    EXPECT_TRUE(has_error(l.errors, "dup.json: (top level): key 'duts' appears twice"));
    const auto nested = tiltbench::json::duplicate_keys(R"({"a": [{"b": 1}, {"c": {"d": 1, "d": 2}}], "e": {"f": 1}, "e2": {"f": 2}})");
    ASSERT_EQ(nested.size(), 1u);
    EXPECT_EQ(nested[0], "a[1].c: key 'd' appears twice");
}

// "replication" names the lab database by a libpq connection string with
// no password in it (keyword or URI form), and is not part of the
// effective config a run stores (where records are copied to does not
// change them, nor their config_hash).
TEST(StationConfig, ReplicationNamesTheLabDatabaseWithoutAPassword) {
    auto j = nlohmann::json::parse(default_station_json());
    const auto plain = load_station(j.dump(), "c");
    ASSERT_TRUE(plain.station);
    EXPECT_EQ(plain.station->replication.postgresql, "");
    j["replication"] = {{"postgresql", "host=lab-db dbname=tiltbench user=bench-a"}, {"timeout_s", 5}};
    const auto ok = load_station(j.dump(), "c");
    ASSERT_TRUE(ok.station) << ok.errors.front();
    EXPECT_EQ(ok.station->replication.postgresql, "host=lab-db dbname=tiltbench user=bench-a");
    EXPECT_EQ(ok.station->replication.timeout_s, 5);
    EXPECT_EQ(ok.station->replication.batch_rows, 20000);
    EXPECT_EQ(ok.station->effective, plain.station->effective);
    for (const char* with_password : {"host=lab-db password=s3cret dbname=tiltbench", "password = x", "postgresql://bench:s3cret@lab-db/tiltbench",
                                      "postgres://lab-db/tiltbench?user=a&password=x", "postgresql://b:s@lab-db:5432",
                                      "host=h\tpassword\t=x"}) {
        j["replication"] = {{"postgresql", with_password}};
        const auto bad = load_station(j.dump(), "tiltbench.json");
        ASSERT_FALSE(bad.station) << with_password;
        EXPECT_TRUE(has_error(bad.errors, "tiltbench.json: replication.postgresql: holds a password; a config is no place for one"))
            << with_password << ": " << bad.errors.front();
    }
    // A URI with a user but no password, and a key that only ends in "password", are fine.
    for (const char* fine : {"postgresql://bench@lab-db/tiltbench", "host=lab-db passfile=/etc/tiltbench/pgpass",
                             "postgresql://lab-db:5432/tiltbench", "postgresql://bench@lab-db:5432/tiltbench?sslmode=require",
                             "host=lab-db options=-csearch_path=x_password=y"}) {
        j["replication"] = {{"postgresql", fine}};
        const auto l = load_station(j.dump(), "c");
        EXPECT_TRUE(l.station) << fine << ": " << (l.errors.empty() ? "" : l.errors.front());
    }
    // Long ones are checked, not a crash (std::regex recursed per character and overflowed the stack on these).
    for (const std::string& long_one : {"postgres://" + std::string(300000, 'a'), "postgresql://u:" + std::string(300000, 'p') + "@h/db",
                                        std::string(300000, ' ') + "password=x", "host=h " + std::string(300000, 'a')}) {
        j["replication"] = {{"postgresql", long_one}};
        const auto l = load_station(j.dump(), "c");
        EXPECT_EQ(l.station.has_value(), long_one.find("password") == std::string::npos && long_one.find(":p") == std::string::npos)
            << long_one.substr(0, 40);
    }
    j["replication"] = {{"postgresql", ""}, {"timeout_s", 0}, {"batch", 3}};
    const auto bad = load_station(j.dump(), "tiltbench.json");
    for (const char* e : {"tiltbench.json: replication.postgresql: must name the lab database, not be empty",
                          "tiltbench.json: replication.timeout_s: must be between 1 and 300, not 0",
                          "tiltbench.json: replication.batch: unknown key"})
        EXPECT_TRUE(has_error(bad.errors, e)) << "missing: " << e;
    j["replication"] = {{"timeout_s", 3}};
    EXPECT_TRUE(has_error(load_station(j.dump(), "c").errors, "c: replication.postgresql: is required"));
}

// Issue 33: the "publish" block, every mistake at once with its path; a good
// one read into types (events by name, the base URL without its trailing /).
TEST(StationConfig, ThePublishBlockIsCheckedWholeAndRead) {
    auto j = nlohmann::json::parse(default_station_json());
    j["publish"] = {{"retry_min_s", 5},
                    {"retry_max_s", 1},
                    {"base_url", "bench-a:8470"},
                    {"webhooks", {{{"name", "mes"}, {"url", "ftp://mes/hook"}, {"secret_file", "/etc/tiltbench/mes.secret"},
                                   {"events", {"determination", "verdict", "determination"}}},
                                  {{"name", "mes"}, {"url", "https://user:pw@mes/hook"}},
                                  {{"name", "lims"}, {"url", "https://lims/hook"}, {"secret_file", "s"}, {"events", nlohmann::json::array()}}}},
                    {"mqtt", {{"host", "broker"}, {"port", 0}, {"topic_prefix", "plant/#"}, {"password_file", "/p"}, {"colour", 1},
                              {"tls", {{"cert_file", "c.pem"}}}}},
                    {"kafka", true}};
    const auto l = load_station(j.dump(), "t.json");
    EXPECT_FALSE(l.station);
    for (const char* e : {"t.json: publish.retry_max_s: must be at least retry_min_s",
                          "t.json: publish.base_url: must begin with http:// or https://",
                          "t.json: publish.webhooks[0].url: must begin with http:// or https://",
                          "t.json: publish.webhooks[0].events[1]: must be one of determination, signature, lot_release, certificate, run_end, fault, not \"verdict\"",
                          "t.json: publish.webhooks[0].events[2]: \"determination\" is named twice",
                          "t.json: publish.webhooks[1].secret_file: is required",
                          "t.json: publish.webhooks[1].url: must not carry a user or password",
                          "t.json: publish.webhooks[1].name: 'mes' names another publisher too",
                          "t.json: publish.webhooks[2].events: is empty (leave it out for every kind)",
                          "t.json: publish.mqtt.port: must be between 1 and 65535, not 0",
                          "t.json: publish.mqtt.topic_prefix: must be a topic without + or # and not end in /",
                          "t.json: publish.mqtt.password_file: a password needs a username",
                          "t.json: publish.mqtt.colour: unknown key",
                          "t.json: publish.mqtt.tls.cert_file: a client certificate needs both cert_file and key_file",
                          "t.json: publish.kafka: unknown key"})
        EXPECT_TRUE(has_error(l.errors, e)) << "missing: " << e;

    j["publish"] = {{"base_url", "https://bench-a.lab:8470/"},
                    {"webhooks", {{{"name", "mes"}, {"url", "https://mes.lab/hook"}, {"secret_file", "/etc/tiltbench/mes.secret"},
                                   {"events", {"determination", "lot_release"}}, {"ca_file", "/etc/tiltbench/lab-ca.pem"}}}},
                    {"mqtt", {{"host", "broker.lab"}, {"username", "bench-a"}, {"password_file", "/etc/tiltbench/mqtt.pw"}}}};
    const auto ok = load_station(j.dump(), "t.json");
    ASSERT_TRUE(ok.station) << (ok.errors.empty() ? "" : ok.errors[0]);
    const auto& p = ok.station->publish;
    EXPECT_EQ(p.base_url, "https://bench-a.lab:8470");
    ASSERT_EQ(p.webhooks.size(), 1u);
    EXPECT_EQ(p.webhooks[0].events, (std::vector<std::string>{"determination", "lot_release"}));
    EXPECT_EQ(p.webhooks[0].ca_file, "/etc/tiltbench/lab-ca.pem");
    ASSERT_TRUE(p.mqtt);
    EXPECT_EQ(p.mqtt->port, 1883);
    EXPECT_EQ(p.mqtt->topic_prefix, "tiltbench");
    EXPECT_EQ(p.mqtt->name, "mqtt");
    EXPECT_EQ(p.dead_letter_after_s, 86400);
    EXPECT_FALSE(ok.station->effective.contains("publish")) << "where events go is not what a run measured";
}
