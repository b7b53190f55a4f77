// The JSON writer behind the hot answers: every value reads back as written
// (nlohmann::json parses the text), strings are escaped, bytes that are not
// UTF-8 become U+FFFD, NaN is null; and a device history written straight
// out holds what the store gave.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>

#include "json_writer.hpp"
#include "mappers.hpp"

using nlohmann::json;
using tiltbench::daemon::JsonWriter;

TEST(JsonWriter, ValuesReadBackExactly) {
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> u(-1e3, 1e3);
    std::vector<double> values = {0.0, -0.0, 1.0, 0.1, 1e-300, 5e-324, 1.7976931348623157e308, 123456789012345678.0, -2.5e-7};
    for (int i = 0; i < 2000; ++i) values.push_back(u(rng) * std::pow(10.0, static_cast<double>(i % 40) - 20));
    JsonWriter w;
    w.begin_array();
    for (double v : values) w.value(v);
    w.value(std::numeric_limits<double>::quiet_NaN()).value(std::numeric_limits<double>::infinity());
    w.value(std::int64_t{-9007199254740993}).value(true).value(false).null().value(std::optional<double>{});
    w.end_array();
    const auto text = w.take();
    const auto j = json::parse(text);
    for (std::size_t i = 0; i < values.size(); ++i) {
        ASSERT_TRUE(j[i].is_number_float()) << i << ": " << j[i];  // a double stays a double, "1.0" not "1"
        EXPECT_EQ(j[i].get<double>(), values[i]) << i;
    }
    const auto n = values.size();
    EXPECT_TRUE(j[n].is_null());
    EXPECT_TRUE(j[n + 1].is_null());
    EXPECT_EQ(j[n + 2].get<std::int64_t>(), -9007199254740993);
    EXPECT_EQ(j[n + 3], true);
    EXPECT_EQ(j[n + 4], false);
    EXPECT_TRUE(j[n + 5].is_null() && j[n + 6].is_null());
}

TEST(JsonWriter, StringsAreEscapedAndKeptUtf8) {
    std::string all;
    for (int c = 1; c < 128; ++c) all += static_cast<char>(c);
    const std::string greek = "\xCE\xB1\xCE\xB2 \xE2\x82\xAC \xF0\x9F\x98\x80";  // αβ € 😀
    JsonWriter w;
    w.begin_object().field("ascii", all).field("greek", greek).field("bad", std::string("a\xFF" "b\xC0\xAF" "c\xED\xA0\x80"))
        .field("cut", std::string("x\xE2\x82")).key("nested").begin_array().begin_object().end_object().begin_array().end_array()
        .end_array().end_object();
    const auto text = w.take();
    const auto j = json::parse(text);  // throws on invalid UTF-8 or a bad escape
    EXPECT_EQ(j["ascii"], all);
    EXPECT_EQ(j["greek"], greek);
    const std::string fffd = "\xEF\xBF\xBD";
    EXPECT_EQ(j["bad"], "a" + fffd + "b" + fffd + fffd + "c" + fffd + fffd + fffd);  // overlong, surrogate: one each byte
    EXPECT_EQ(j["cut"], "x" + fffd + fffd);
    EXPECT_EQ(j["nested"].dump(), "[{},[]]");
}

TEST(JsonWriter, ADeviceHistoryHoldsWhatTheStoreGave) {
    tiltbench::db::HistoryEntry a, b;
    a.sweep.id = 12;
    a.sweep.run_id = 4;
    a.sweep.status = tiltbench::db::SweepStatus::completed;
    a.sweep.started_utc = "2026-12-15T08:00:00.000Z";
    a.sweep.station = "st\"1";
    a.sweep.orientation_deg = 180;
    a.sweep.lot = "L-1";
    a.sweep.profile = "paper";
    a.sweep.operator_name = "alice";
    a.estimates = {{"differential", false, std::nullopt, std::nullopt, "", std::nullopt, std::nullopt},
                   {"sine_fit", true, 0.42, 0.01, "", 2.09, 0.1}};  // shown in the paper's order: sine_fit first
    a.estimates[1].informative = true;
    a.estimates[1].flags = "uninformative pair_inconsistent";  // not a real pair: the writer's list of them
    a.estimates[1].fixture_offset_id = 3;
    a.estimates[1].fixture_offset_deg = -0.15;
    a.verdict = tiltbench::db::Verdict{true, 1.0, "sine_fit", 0.42};
    b.sweep.id = 7;
    b.sweep.status = tiltbench::db::SweepStatus::interrupted;
    const auto j = json::parse(tiltbench::daemon::mappers::device_history("A\n1", {2, 3}, {a, b}));
    EXPECT_EQ(j["serial"], "A\n1");
    EXPECT_EQ(j["limit"], 2);
    EXPECT_EQ(j["offset"], 3);
    ASSERT_EQ(j["sweeps"].size(), 2u);
    const auto& s = j["sweeps"][0];
    EXPECT_EQ(s["sweep_id"], 12);
    EXPECT_EQ(s["run_id"], 4);
    EXPECT_EQ(s["station"], "st\"1");
    EXPECT_EQ(s["orientation_deg"], 180);
    EXPECT_EQ(s["lot"], "L-1");
    EXPECT_EQ(s["profile"], "paper");
    EXPECT_EQ(s["operator"], "alice");
    EXPECT_EQ(s["estimates"][0], (json{{"estimator", "sine_fit"}, {"ok", true}, {"misalignment_deg", 0.42}, {"uncertainty_deg", 0.01},
                                       {"offset_v", 2.09}, {"sensitivity_v_per_g", 0.1}, {"informative", true},
                                       {"flags", {"uninformative", "pair_inconsistent"}}, {"fixture_offset_applied_deg", -0.15},
                                       {"fixture_offset_id", 3}}));
    // As a run shows one (mappers::estimate), less its result.
    auto shown = tiltbench::daemon::mappers::estimate(a.estimates[1]);
    shown.erase("result");
    EXPECT_EQ(s["estimates"][0], shown);
    EXPECT_TRUE(s["estimates"][1]["misalignment_deg"].is_null());
    EXPECT_TRUE(s["estimates"][1]["informative"].is_null());
    EXPECT_EQ(s["verdict"], (json{{"pass", true}, {"limit_deg", 1.0}, {"estimator", "sine_fit"}, {"misalignment_deg", 0.42},
                                  {"reason", ""}, {"rule", "simple"}, {"expanded_uncertainty_deg", nullptr}}));
    EXPECT_EQ(s["verdict"], tiltbench::daemon::mappers::verdict(a.verdict));  // as a run shows it
    EXPECT_EQ(j["sweeps"][1]["lot"], "");
    EXPECT_TRUE(j["sweeps"][1]["verdict"].is_null());
    EXPECT_TRUE(j["sweeps"][1]["estimates"].empty());
}
