// The Modbus drivers against a real tiltbench-sim over loopback TCP and over
// pseudo-terminals (RTU): reads, moves, every injected fault with its typed
// error, and recovery once the fault clears — with no hang.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "errors.hpp"
#include "sim_process.hpp"
#include "temp_dir.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/modbus.hpp"
#include "tiltbench/drivers/registry.hpp"

using namespace tiltbench;
using namespace tiltbench::drv;
using nlohmann::json;
using testing_support::SimProcess;

namespace {

const std::string kPresets = std::string(TILTBENCH_SOURCE_DIR) + "/config/devices";

template <class T>
struct Built {
    SteadyClock clock;
    BuildContext ctx{clock, kPresets, {}, {}, {}};
    std::vector<std::string> errors;
    std::unique_ptr<T> dev;
    Built(Role role, const json& block) {
        dev = build<T>(role, block, "drivers.x", ctx, errors);
        if (!errors.empty()) throw std::runtime_error(errors.front());
    }
    Io io(double timeout_s = 2.0) { return Io::within(clock, timeout_s); }
};

json tcp(const SimProcess& sim, const std::string& preset, json extra = json::object()) {
    json j = {{"type", "modbus_tcp"}, {"host", "127.0.0.1"}, {"port", sim.tcp_port}, {"preset", preset},
              {"response_timeout_s", 0.3}};
    j.update(extra);
    return j;
}

json fast_stage(const SimProcess& sim) {
    // The AZ preset with speed 20000 Hz = 200 deg/s at 100 steps/deg.
    json words = json::array();
    for (double v : {0.0, 1.0}) words.push_back({{"type", "i32"}, {"value", v}});
    words.push_back({{"type", "i32"}, {"target", true}});
    for (double v : {20000.0, 1500.0, 1500.0, 1000.0, 1.0}) words.push_back({{"type", "i32"}, {"value", v}});
    return tcp(sim, "oriental-motor-az", {{"unit_id", 2}, {"steps_per_deg", 100}, {"move", {{"address", 88}, {"words", words}}}});
}

// Run f, expect a DriverError of `kind` whose text has `text`, within `max_s`.
template <class F>
void expect_error(F&& f, ErrorKind kind, const std::string& text, double max_s = 3.0) {
    const auto t0 = std::chrono::steady_clock::now();
    try {
        f();
        ADD_FAILURE() << "no error, expected " << to_string(kind);
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), kind) << e.what();
        EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
    }
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), max_s);
}

}  // namespace

TEST(RegisterMap, DecodesEveryTypeAndWordOrder) {
    using namespace modbus;
    const std::uint16_t neg[1] = {0xFFFE};
    EXPECT_EQ(decode_raw(Type::u16, WordOrder::high_first, neg), 65534.0);
    EXPECT_EQ(decode_raw(Type::i16, WordOrder::high_first, neg), -2.0);
    const std::uint16_t hi_lo[2] = {0x0001, 0x0002};
    EXPECT_EQ(decode_raw(Type::u32, WordOrder::high_first, hi_lo), 65538.0);
    EXPECT_EQ(decode_raw(Type::u32, WordOrder::low_first, hi_lo), 131073.0);
    const std::uint16_t minus_one[2] = {0xFFFF, 0xFFFF};
    EXPECT_EQ(decode_raw(Type::i32, WordOrder::high_first, minus_one), -1.0);
    const std::uint16_t f[2] = {0x3FC0, 0x0000};  // 1.5f
    EXPECT_EQ(decode_raw(Type::f32, WordOrder::high_first, f), 1.5);
    const std::uint16_t f_swapped[2] = {0x0000, 0x3FC0};
    EXPECT_EQ(decode_raw(Type::f32, WordOrder::low_first, f_swapped), 1.5);
    for (auto t : {Type::i16, Type::i32, Type::u32, Type::f32})
        for (auto o : {WordOrder::high_first, WordOrder::low_first}) {
            std::uint16_t r[2];
            encode(t, o, t == Type::u32 ? 123456.0 : -1234.0, r);
            EXPECT_EQ(decode_raw(t, o, r), t == Type::u32 ? 123456.0 : -1234.0);
        }
    Point roll{"roll", Table::holding, 61, Type::i16, WordOrder::high_first, 180.0 / 32768.0, 0.0, "deg"};
    const std::uint16_t ninety[1] = {16384};
    EXPECT_DOUBLE_EQ(decode(roll, ninety), 90.0);
}

TEST(RegisterMap, AdjacentPointsAreReadTogether) {
    using namespace modbus;
    std::vector<Point> pts = {
        {"t", Table::holding, 64, Type::i16, WordOrder::high_first, 1, 0, ""},
        {"roll", Table::holding, 61, Type::i16, WordOrder::high_first, 1, 0, ""},
        {"far", Table::holding, 200, Type::u32, WordOrder::high_first, 1, 0, ""},
        {"in", Table::input, 0, Type::u16, WordOrder::high_first, 1, 0, ""},
        {"in2", Table::input, 1, Type::u16, WordOrder::high_first, 1, 0, ""},
    };
    const auto blocks = plan_reads(pts);
    ASSERT_EQ(blocks.size(), 3u);
    EXPECT_EQ(blocks[0].table, Table::holding);
    EXPECT_EQ(blocks[0].address, 61);
    EXPECT_EQ(blocks[0].count, 4);  // 0x3D..0x40 in one request
    EXPECT_EQ(blocks[1].address, 200);
    EXPECT_EQ(blocks[1].count, 2);
    EXPECT_EQ(blocks[2].table, Table::input);
    EXPECT_EQ(blocks[2].count, 2);
    // Never more than 125 registers in one request.
    std::vector<Point> many;
    for (int a = 0; a < 300; ++a) many.push_back({"", Table::input, a, Type::u16, WordOrder::high_first, 1, 0, ""});
    for (const auto& b : plan_reads(many)) EXPECT_LE(b.count, 125);
}

TEST(RegisterMap, PointErrorsNameTheirPath) {
    std::vector<std::string> errors;
    modbus::parse_point(json{{"table", "holdin"}, {"address", 70000}, {"type", "u64"}, {"scale", 0}, {"x", 1}}, "p",
                        errors);
    auto has = [&](const std::string& t) { return testing_support::has_error(errors, t); };
    EXPECT_TRUE(has("p.table: must be one of coil, discrete_input, holding, input, not 'holdin'"));
    EXPECT_TRUE(has("p.address: must be between 0 and 65535, not 70000"));
    EXPECT_TRUE(has("p.type: must be one of"));
    EXPECT_TRUE(has("p.scale: must be a non-zero number"));
    EXPECT_TRUE(has("p.x: unknown key"));
}

TEST(ModbusConfig, PresetsAndBlocksAreValidated) {
    SteadyClock clock;
    BuildContext ctx{clock, kPresets, {}, {}, {}};
    std::vector<std::string> errors;
    EXPECT_EQ(build_device(Role::inclinometer, {{"type", "modbus_rtu"}, {"preset", "nonesuch"}, {"device", "/dev/null"}},
                           "drivers.inclinometer", ctx, errors),
              nullptr);
    ASSERT_FALSE(errors.empty());
    EXPECT_NE(errors[0].find("drivers.inclinometer.preset: no preset 'nonesuch'"), std::string::npos) << errors[0];
    errors.clear();
    // The AZ preset leaves steps_per_deg to the station.
    EXPECT_EQ(build_device(Role::fixture, {{"type", "modbus_rtu"}, {"preset", "oriental-motor-az"}, {"device", "/dev/ttyUSB9"}},
                           "drivers.fixture", ctx, errors),
              nullptr);
    ASSERT_FALSE(errors.empty());
    EXPECT_NE(errors[0].find("drivers.fixture.steps_per_deg: is required"), std::string::npos) << errors[0];
    errors.clear();
    EXPECT_EQ(build_device(Role::accelerometer,
                           {{"type", "modbus_rtu"}, {"device", "/dev/ttyUSB0"}, {"slave_id", 300}, {"parity", "X"},
                            {"channels", {{{"table", "input"}, {"address", 0}, {"unit", "A"}}}}},
                           "a", ctx, errors),
              nullptr);
    auto has = [&](const std::string& t) { return testing_support::has_error(errors, t); };
    EXPECT_TRUE(has("a.slave_id: must be between 1 and 247, not 300"));
    EXPECT_TRUE(has("a.parity: must be one of N, E, O, not 'X'"));
    EXPECT_TRUE(has("a.channels[0].unit: must be V or mV, not 'A'"));
    // Every shipped preset builds (with the station's own settings added),
    // over RTU and behind a TCP gateway.
    errors.clear();
    int n = 0;
    for (const auto& f : std::filesystem::directory_iterator(kPresets)) {
        const std::string p = f.path().stem().string();
        json preset;
        ASSERT_TRUE(modbus::read_preset(kPresets, p, preset, errors)) << errors.front();
        const Role role = preset.contains("move")          ? Role::fixture
                          : preset.contains("angle")       ? Role::inclinometer
                          : preset.contains("temperature") ? Role::environment
                                                           : Role::accelerometer;
        json extra = role == Role::fixture ? json{{"steps_per_deg", 100}} : json::object();
        json rtu = {{"type", "modbus_rtu"}, {"preset", p}, {"device", "/dev/x" + p}, {"slave_id", 10 + n}};
        json tcp = {{"type", "modbus_tcp"}, {"preset", p}, {"host", "10.0.0.9"}, {"unit_id", 10 + n}};
        rtu.update(extra);
        tcp.update(extra);
        if (!preset.contains("port")) {  // a TCP-only device (ADAM-6017) has no serial line
            EXPECT_NE(build_device(role, rtu, p, ctx, errors), nullptr) << p;
        }
        EXPECT_NE(build_device(role, tcp, p, ctx, errors), nullptr) << p;
        ++n;
    }
    EXPECT_EQ(n, 8);
    EXPECT_TRUE(errors.empty()) << errors.front();
    // A preset that names itself under it is refused, not followed forever.
    testing_support::TempDir dir;
    std::ofstream(dir.path() / "loop.json") << R"({"preset": "loop"})";
    BuildContext loop_ctx{clock, dir.path().string(), {}, {}, {}};
    errors.clear();
    build_device(Role::inclinometer, {{"type", "modbus_tcp"}, {"preset", "loop"}, {"host", "h"}}, "i", loop_ctx, errors);
    EXPECT_TRUE(testing_support::has_error(errors, "presets nest more than 4 deep")) << errors.front();
}

class ModbusTcp : public ::testing::Test {
protected:
    SimProcess sim{TILTBENCH_SIM, {"--tcp-port", "0"}};
};

TEST_F(ModbusTcp, ReadsTheInclinometerAndAllChannels) {
    Built<Inclinometer> incl(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"));
    Built<Accelerometer> accel(Role::accelerometer, tcp(sim, "waveshare-modbus-rtu-analog-input-8ch", {{"configure", true}}));
    incl.dev->open(incl.io());
    const auto t = incl.dev->read(incl.io());
    EXPECT_NEAR(t.angle_deg, 0.0, 0.1);
    ASSERT_TRUE(t.temperature_c);
    EXPECT_DOUBLE_EQ(*t.temperature_c, 25.0);
    EXPECT_EQ(incl.dev->describe().make, "WitMotion");
    EXPECT_NE(incl.dev->describe().address.find("unit 80"), std::string::npos);
    const auto s = accel.dev->read(accel.io());
    ASSERT_EQ(s.volts.size(), 8u);
    EXPECT_NEAR(s.volts[0], 2.09 + 0.1 * std::sin(0.42 * 3.14159265 / 180), 0.01);  // MA6 at 0 deg
    EXPECT_NEAR(s.volts[2], 2.25, 0.01);
    EXPECT_EQ(s.volts[7], 0.0);
}

TEST_F(ModbusTcp, DevicesOnOneLinkShareItUntilTheLastCloses) {
    SteadyClock clock;
    BuildContext ctx{clock, kPresets, {}, {}, {}};
    std::vector<std::string> errors;
    auto incl = build<Inclinometer>(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"), "i", ctx, errors);
    auto accel = build<Accelerometer>(Role::accelerometer, tcp(sim, "waveshare-modbus-rtu-analog-input-8ch", {{"configure", true}}),
                                      "a", ctx, errors);
    ASSERT_TRUE(errors.empty()) << errors.front();
    incl->open(Io::within(clock, 2.0));
    accel->open(Io::within(clock, 2.0));
    incl->close();
    EXPECT_TRUE(accel->is_open());
    EXPECT_EQ(accel->read(Io::within(clock, 2.0)).volts.size(), 8u);
    accel->close();
    EXPECT_FALSE(accel->is_open());
    EXPECT_FALSE(incl->is_open());
}

// The AZ's MOVE and SYS-BSY go off when its profile ends; the plate still
// rings, and IN-POS comes on only once it is within the in-position band:
// in position is IN-POS, so the feedback is on target, not mid-ring.
TEST_F(ModbusTcp, InPositionWaitsForInPosAfterTheMoveNotJustTheEndOfTheProfile) {
    Built<Fixture> stage(Role::fixture, fast_stage(sim));
    for (double target : {-60.0, 30.0}) {
        stage.dev->move_to(target, stage.io());
        stage.dev->wait_in_position(stage.io(10.0));
        const auto st = stage.dev->status(stage.io());
        EXPECT_NE(st.detail.find("IN-POS"), std::string::npos) << st.detail;
        EXPECT_NEAR(*st.position_deg, target, 0.005 + 0.01);  // the band and one step
    }
}

TEST_F(ModbusTcp, MovesTheStageAndWaitsInPosition) {
    Built<Fixture> stage(Role::fixture, fast_stage(sim));
    Built<Inclinometer> incl(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"));
    for (double target : {-30.0, 12.5}) {
        stage.dev->move_to(target, stage.io());
        EXPECT_TRUE(stage.dev->status(stage.io()).moving);
        stage.dev->wait_in_position(stage.io(10.0));
        const auto st = stage.dev->status(stage.io());
        EXPECT_TRUE(st.in_position);
        ASSERT_TRUE(st.position_deg);
        EXPECT_NEAR(*st.position_deg, target, 0.02);
        EXPECT_NEAR(incl.dev->read(incl.io()).angle_deg, target, 0.1);
    }
    expect_error([&] { stage.dev->move_to(200.0, stage.io()); }, ErrorKind::configuration, "outside the travel");
}

// STOP is a level input on the AZ (the sim holds it as the manual says): a
// stop writes it on, then off, so the next move starts. A stop that leaves it
// on (the preset before release_value) stops every later sweep.
TEST_F(ModbusTcp, AStopReleasesTheAzStopInputSoTheNextMoveStarts) {
    auto held = fast_stage(sim);
    held["on_stop"] = json::array({{{"address", 125}, {"value", 32}}});  // STOP on, never off
    Built<Fixture> old(Role::fixture, held);
    old.dev->move_to(60.0, old.io());
    old.dev->stop(old.io());
    old.dev->move_to(20.0, old.io());
    expect_error([&] { old.dev->wait_in_position(old.io(1.0)); }, ErrorKind::timeout, "not in position at +20.000 deg");
    Built<Fixture> stage(Role::fixture, fast_stage(sim));  // the shipped preset: a pulse
    stage.dev->stop(stage.io());
    stage.dev->move_to(-10.0, stage.io());
    stage.dev->wait_in_position(stage.io(10.0));
    EXPECT_NEAR(*stage.dev->status(stage.io()).position_deg, -10.0, 0.02);
    stage.dev->move_to(40.0, stage.io());
    stage.dev->stop(stage.io());  // mid-move: it stops short, and the next move starts
    stage.dev->move_to(5.0, stage.io());
    stage.dev->wait_in_position(stage.io(10.0));
    EXPECT_NEAR(*stage.dev->status(stage.io()).position_deg, 5.0, 0.02);
}

// The Waveshare unit as shipped (the sim's factory state): data type 2,
// 0-20 mA in uA, on every channel. Read as mV it would be 4x too high
// (2.09 V across 249 ohm reads 8394 "mV"); it is refused, every channel at
// once, before a value is taken.
TEST_F(ModbusTcp, AWaveshareUnitAsShippedIsRefusedNamingEveryChannelInCurrentMode) {
    Built<Accelerometer> accel(Role::accelerometer, tcp(sim, "waveshare-modbus-rtu-analog-input-8ch"));
    expect_error([&] { accel.dev->read(accel.io()); }, ErrorKind::configuration,
                 "8 of 8 checks failed: ain1 data type: 2 (0-20 mA, values in uA: the factory setting), not 0 (0-5 V, "
                 "values in mV) (holding register 0x1000): the preset reads 0-5 V in mV: set holding 0x1000 = 0");
    const auto results = accel.dev->check_results();
    ASSERT_EQ(results.size(), 8u);
    for (std::size_t i = 0; i < 8; ++i) {
        EXPECT_EQ(results[i].name, "ain" + std::to_string(i + 1) + " data type");
        EXPECT_FALSE(results[i].ok);
        EXPECT_FALSE(results[i].configured);
    }
    EXPECT_FALSE(accel.dev->is_open());
    // A station that reads three channels is checked on those three only.
    json three = json::array();
    for (int i = 0; i < 3; ++i)
        three.push_back({{"name", "ain" + std::to_string(i + 1)}, {"table", "input"}, {"address", i}, {"unit", "mV"}});
    Built<Accelerometer> a3(Role::accelerometer, tcp(sim, "waveshare-modbus-rtu-analog-input-8ch", {{"channels", three}}));
    expect_error([&] { a3.dev->open(a3.io()); }, ErrorKind::configuration, "3 of 3 checks failed");
}

// "configure": true writes data type 0 to each channel read, reads it back,
// and the values are the DUTs' voltages; the setting stays in the device.
TEST_F(ModbusTcp, ConfigureSetsTheDataTypeReadsItBackAndTheVoltsAreRight) {
    Built<Accelerometer> accel(Role::accelerometer, tcp(sim, "waveshare-modbus-rtu-analog-input-8ch", {{"configure", true}}));
    const auto s = accel.dev->read(accel.io());
    EXPECT_NEAR(s.volts[0], 2.09 + 0.1 * std::sin(0.42 * 3.14159265 / 180), 0.01);
    EXPECT_NEAR(s.volts[1], 2.15, 0.01);
    const auto results = accel.dev->check_results();
    ASSERT_EQ(results.size(), 8u);
    for (const auto& r : results) {
        EXPECT_TRUE(r.ok) << r.detail;
        EXPECT_TRUE(r.configured);
        EXPECT_EQ(r.detail, "was 2 (0-20 mA, values in uA: the factory setting); written 0 (0-5 V, values in mV), read back");
    }
    accel.dev->close();
    Built<Accelerometer> again(Role::accelerometer, tcp(sim, "waveshare-modbus-rtu-analog-input-8ch"));
    again.dev->open(again.io());
    for (const auto& r : again.dev->check_results()) {
        EXPECT_TRUE(r.ok);
        EXPECT_FALSE(r.configured);
        EXPECT_EQ(r.detail, "0 (0-5 V, values in mV)");
    }
}

// The XY-MD02 room sensor by its vendor's map (FC04 input registers 1 and 2,
// x0.1): a temperature below zero is a signed register (0xFF33 = -20.5 degC);
// the humidity is read with it in one request. Unit 4 on the simulated bus.
TEST(ModbusRoom, TheXyMd02ReadsTemperatureSignedAndHumidity) {
    testing_support::TempDir dir;
    const auto cfg = dir.path() / "sim.json";
    std::ofstream(cfg) << R"({"room_temperature_c": -12.3, "room_humidity_pct": 38.2})";
    SimProcess sim{TILTBENCH_SIM, {"--tcp-port", "0", "--config", cfg.string()}};
    Built<EnvironmentSensor> room(Role::environment, tcp(sim, "xy-md02", {{"unit_id", 4}}));
    EXPECT_EQ(room.dev->describe().model, "XY-MD02");
    double t_sum = 0, h_sum = 0;
    for (int i = 0; i < 20; ++i) {
        const auto s = room.dev->read(room.io());
        ASSERT_TRUE(s.humidity_pct);
        EXPECT_NEAR(s.temperature_c, -12.3, 0.2);  // 5 sigma of the sim's 0.03 degC noise and the 0.05 rounding
        EXPECT_NEAR(*s.humidity_pct, 38.2, 1.1);
        t_sum += s.temperature_c;
        h_sum += *s.humidity_pct;
    }
    EXPECT_NEAR(t_sum / 20, -12.3, 0.05);
    EXPECT_NEAR(h_sum / 20, 38.2, 0.2);
    // A map without the degC unit is refused by name.
    std::vector<std::string> errors;
    BuildContext ctx{room.clock, kPresets, {}, {}, {}};
    EXPECT_EQ(build_device(Role::environment,
                           tcp(sim, "xy-md02", {{"temperature", {{"table", "input"}, {"address", 1}, {"type", "i16"}, {"unit", "F"}}}}),
                           "drivers.environment", ctx, errors),
              nullptr);
    EXPECT_TRUE(testing_support::has_error(errors, "drivers.environment.temperature.unit: must be C (degrees Celsius)"))
        << (errors.empty() ? "" : errors.front());
}

// The ADAM-6017's range codes (holding 200-207) set each channel's scale;
// a current range is refused by name.
TEST(ModbusAdam, TheRangeCodeOfEachChannelSetsItsScaleAndACurrentRangeIsRefused) {
    testing_support::TempDir dir;
    const auto cfg = dir.path() / "sim.json";
    std::ofstream(cfg) << R"({"adam_range_codes": [323, 322, 327, 323, 384, 323, 323, 323]})";
    SimProcess sim{TILTBENCH_SIM, {"--tcp-port", "0", "--config", cfg.string()}};
    json first4 = json::array();
    for (int i = 0; i < 4; ++i)
        first4.push_back({{"name", "ai" + std::to_string(i)}, {"table", "holding"}, {"address", i}, {"unit", "V"},
                          {"range_register", 200 + i}});
    Built<Accelerometer> adam(Role::accelerometer, tcp(sim, "advantech-adam-6017", {{"unit_id", 3}, {"channels", first4}}));
    const auto s = adam.dev->read(adam.io());
    ASSERT_EQ(s.volts.size(), 4u);
    EXPECT_NEAR(s.volts[0], 2.09 + 0.1 * std::sin(0.42 * 3.14159265 / 180), 0.01);  // +/-10 V
    EXPECT_NEAR(s.volts[1], 2.15, 0.01);                                            // +/-5 V
    EXPECT_NEAR(s.volts[2], 2.25, 0.01);                                            // 0-5 V
    EXPECT_NEAR(s.volts[3], 0.0, 0.001);  // no DUT: 0 V, the middle of +/-10 V
    const auto r = adam.dev->check_results();
    ASSERT_EQ(r.size(), 4u);
    EXPECT_EQ(r[1].detail, "0x0142 (+/-5 V): V = -5 + 10 * raw / 65535");
    EXPECT_EQ(r[2].detail, "0x0147 (0-5 V): V = 0 + 5 * raw / 65535");
    Built<Accelerometer> all8(Role::accelerometer, tcp(sim, "advantech-adam-6017", {{"unit_id", 3}}));
    expect_error([&] { all8.dev->read(all8.io()); }, ErrorKind::configuration,
                 "1 of 8 checks failed: ai4 input range: 0x0180 (4-20 mA), a current range (holding 0x00CC): an "
                 "accelerometer's output is a voltage; set a voltage range");
}

// An alarm on the AZ stays until ALM-RST: the next move is refused naming
// the bits; reset_alarm (a run's start or resume) clears it, and it moves.
TEST_F(ModbusTcp, AnAzAlarmStaysUntilItsAlarmResetThenTheDriveMoves) {
    auto block = fast_stage(sim);
    block["max_deg"] = 300;  // beyond the sim's travel of +-180: the drive alarms
    Built<Fixture> stage(Role::fixture, block);
    stage.dev->move_to(250.0, stage.io());
    expect_error([&] { stage.dev->wait_in_position(stage.io(2.0)); }, ErrorKind::device_exception,
                 "the drive is in alarm (status 0x00000080: ALM-A): the next start or resume resets it");
    expect_error([&] { stage.dev->move_to(10.0, stage.io()); }, ErrorKind::device_exception, "ALM-A");
    EXPECT_TRUE(stage.dev->status(stage.io()).alarm);
    stage.dev->reset_alarm(stage.io());
    const auto st = stage.dev->status(stage.io());
    EXPECT_FALSE(st.alarm);
    EXPECT_EQ(st.detail, "status 0x00004020: READY IN-POS");
    stage.dev->move_to(10.0, stage.io());
    stage.dev->wait_in_position(stage.io(10.0));
    EXPECT_NEAR(*stage.dev->status(stage.io()).position_deg, 10.0, 0.02);
}

// The AZD-C/CX keeps its feedback position at 0x0120: its preset variant
// reads it there, from a sim that is that model.
TEST(ModbusAzVariant, TheAzdCPresetReadsTheFeedbackWhereThatModelKeepsIt) {
    SimProcess sim{TILTBENCH_SIM, {"--tcp-port", "0", "--stage-preset", "oriental-motor-az-c"}};
    auto block = fast_stage(sim);
    block["preset"] = "oriental-motor-az-c";
    Built<Fixture> stage(Role::fixture, block);
    EXPECT_EQ(stage.dev->describe().model, "AZ series (AZD-C/CX)");
    stage.dev->move_to(-20.0, stage.io());
    stage.dev->wait_in_position(stage.io(10.0));
    EXPECT_NEAR(*stage.dev->status(stage.io()).position_deg, -20.0, 0.02);
    auto ad = fast_stage(sim);  // the AZD-AD/KD map reads 0x00CC, which this model leaves at 0
    Built<Fixture> wrong(Role::fixture, ad);
    EXPECT_NEAR(*wrong.dev->status(wrong.io()).position_deg, 0.0, 1e-9);
}

// Pitch (0x3E) is an arcsine: beyond +-90 deg it folds back; roll does not.
TEST_F(ModbusTcp, WitmotionPitchFoldsBackBeyond90DegreesAndRollDoesNot) {
    Built<Fixture> stage(Role::fixture, fast_stage(sim));
    Built<Inclinometer> roll(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"));
    Built<Inclinometer> pitch(Role::inclinometer, tcp(sim, "witmotion-wt901c-485-pitch"));
    ASSERT_TRUE(pitch.dev->angle_range());
    EXPECT_EQ(pitch.dev->angle_range()->min_deg, -90.0);
    stage.dev->move_to(-110.0, stage.io());
    stage.dev->wait_in_position(stage.io(10.0));
    EXPECT_NEAR(roll.dev->read(roll.io()).angle_deg, -110.0, 0.1);
    EXPECT_NEAR(pitch.dev->read(pitch.io()).angle_deg, -70.0, 0.1);
}

TEST_F(ModbusTcp, NoReplyIsATimeoutThenItRecovers) {
    Built<Inclinometer> incl(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"));
    incl.dev->read(incl.io());
    sim.send("fault 80:no_reply*1");
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::timeout,
                 "inclinometer (modbus_tcp 127.0.0.1:" + std::to_string(sim.tcp_port) +
                     " unit 80): read 4 holding registers at 0x003D (unit 80): Connection timed out");
    EXPECT_NEAR(incl.dev->read(incl.io()).angle_deg, 0.0, 0.1);
}

TEST_F(ModbusTcp, SlowReplyTimesOutAndTheLateAnswerIsNotTakenForTheNext) {
    Built<Inclinometer> incl(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"));
    // tcp() waits 0.3 s for an answer; this one comes at 0.45 s. The sim
    // answers one request at a time, so the late answer also holds the next
    // request until 0.45 s: half way through that read's own 0.3 s, not at
    // its very end (0.6 s here was exactly two timeouts: under load the next
    // answer came a millisecond after its timeout, 1 run in 4).
    sim.send("fault 80:slow=0.45*1");
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::timeout, "Connection timed out");
    // The late answer lands on the closed connection; the next read is clean.
    const auto t = incl.dev->read(incl.io());
    EXPECT_NEAR(t.angle_deg, 0.0, 0.1);
    EXPECT_DOUBLE_EQ(*t.temperature_c, 25.0);
}

TEST_F(ModbusTcp, ExceptionIsADeviceException) {
    Built<Accelerometer> accel(Role::accelerometer, tcp(sim, "waveshare-modbus-rtu-analog-input-8ch", {{"configure", true}}));
    accel.dev->open(accel.io());
    sim.send("fault 1:exception=2*1");
    expect_error([&] { accel.dev->read(accel.io()); }, ErrorKind::device_exception, "Illegal data address");
    EXPECT_EQ(accel.dev->read(accel.io()).volts.size(), 8u);
}

TEST_F(ModbusTcp, DroppedConnectionIsDisconnectedThenReconnects) {
    Built<Inclinometer> incl(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"));
    sim.send("fault 80:drop_after=2");
    incl.dev->read(incl.io());
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::disconnected, "read 4 holding registers");
    EXPECT_FALSE(incl.dev->is_open());
    EXPECT_NEAR(incl.dev->read(incl.io()).angle_deg, 0.0, 0.1);  // re-opened by itself
    EXPECT_TRUE(incl.dev->is_open());
}

TEST_F(ModbusTcp, StuckStageTimesOutWithItsStatusThenMovesAgain) {
    Built<Fixture> stage(Role::fixture, fast_stage(sim));
    sim.send("fault 2:stuck");
    stage.dev->move_to(20.0, stage.io());
    expect_error([&] { stage.dev->wait_in_position(stage.io(1.0)); }, ErrorKind::timeout,
                 "not in position at +20.000 deg before the deadline (status 0x00002100: SYS-BSY MOVE)");
    sim.send("clear");
    stage.dev->move_to(-5.0, stage.io());
    stage.dev->wait_in_position(stage.io(10.0));
    EXPECT_NEAR(*stage.dev->status(stage.io()).position_deg, -5.0, 0.02);
}

TEST_F(ModbusTcp, DeviceThatVanishesIsDisconnectedWithBackoffNotAHang) {
    Built<Inclinometer> incl(Role::inclinometer, tcp(sim, "witmotion-wt901c-485"));
    incl.dev->read(incl.io());
    sim.kill_now();
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::disconnected, "");
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::disconnected, "Connection refused");
    // Within the backoff the next try is not made at all, and says when it will be.
    expect_error([&] { incl.dev->read(Io::within(incl.clock, 0.01)); }, ErrorKind::disconnected, "next try in");
}

TEST(ModbusTcpUnreachable, ConnectFailsClearly) {
    SteadyClock clock;
    BuildContext ctx{clock, kPresets, {}, {}, {}};
    std::vector<std::string> errors;
    auto incl = build<Inclinometer>(Role::inclinometer,
                                    {{"type", "modbus_tcp"}, {"host", "127.0.0.1"}, {"port", 1}, {"preset", "witmotion-wt901c-485"}},
                                    "i", ctx, errors);
    ASSERT_TRUE(incl);
    expect_error([&] { incl->open(Io::within(clock, 1.0)); }, ErrorKind::disconnected,
                 "connect to 127.0.0.1:1: Connection refused");
}

class ModbusRtu : public ::testing::Test {
protected:
    SimProcess sim{TILTBENCH_SIM, {"--tcp-port", "-1", "--rtu"}};
    json rtu(const std::string& label, const std::string& preset, json extra = json::object()) {
        json j = {{"type", "modbus_rtu"}, {"device", sim.rtu.at(label)}, {"preset", preset}, {"response_timeout_s", 0.3}};
        j.update(extra);
        return j;
    }
};

TEST_F(ModbusRtu, ReadsAndMovesOverPseudoTerminals) {
    ASSERT_EQ(sim.rtu.size(), 4u);
    EXPECT_EQ(sim.rtu.at("room"), sim.rtu.at("inclinometer")) << "the room sensor shares the inclinometer's bus";
    Built<Inclinometer> incl(Role::inclinometer, rtu("inclinometer", "witmotion-wt901c-485"));
    Built<Accelerometer> accel(Role::accelerometer, rtu("analog", "waveshare-modbus-rtu-analog-input-8ch", {{"configure", true}}));
    Built<EnvironmentSensor> room(Role::environment, rtu("room", "xy-md02", {{"slave_id", 4}}));
    EXPECT_NEAR(incl.dev->read(incl.io()).angle_deg, 0.0, 0.1);
    EXPECT_NEAR(accel.dev->read(accel.io()).volts[1], 2.15, 0.01);
    EXPECT_NEAR(room.dev->read(room.io()).temperature_c, 22.4, 0.2);  // the sim's room
    json words = json::array();
    for (double v : {0.0, 1.0}) words.push_back({{"type", "i32"}, {"value", v}});
    words.push_back({{"type", "i32"}, {"target", true}});
    for (double v : {20000.0, 1500.0, 1500.0, 1000.0, 1.0}) words.push_back({{"type", "i32"}, {"value", v}});
    Built<Fixture> stage(Role::fixture, rtu("stage", "oriental-motor-az",
                                            {{"slave_id", 2}, {"steps_per_deg", 100}, {"move", {{"address", 88}, {"words", words}}}}));
    stage.dev->move_to(-45.0, stage.io());
    stage.dev->wait_in_position(stage.io(10.0));
    EXPECT_NEAR(incl.dev->read(incl.io()).angle_deg, -45.0, 0.1);
}

TEST_F(ModbusRtu, BadCrcIsAProtocolErrorThenItRecovers) {
    Built<Inclinometer> incl(Role::inclinometer, rtu("inclinometer", "witmotion-wt901c-485"));
    incl.dev->read(incl.io());
    sim.send("fault 80:bad_crc*1");
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::protocol, "Invalid CRC");
    EXPECT_NEAR(incl.dev->read(incl.io()).angle_deg, 0.0, 0.1);
}

TEST_F(ModbusRtu, NoReplyOnTheLineIsATimeoutThenItRecovers) {
    Built<Inclinometer> incl(Role::inclinometer, rtu("inclinometer", "witmotion-wt901c-485"));
    sim.send("fault 80:no_reply*2");
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::timeout, "Connection timed out");
    expect_error([&] { incl.dev->read(incl.io()); }, ErrorKind::timeout, "Connection timed out");
    EXPECT_NEAR(incl.dev->read(incl.io()).angle_deg, 0.0, 0.1);
}

// tiltbench-sim injects a glitch (issue 28): the first `samples` reads of a DUT within 0.5 deg of at_deg carry v
// more, then it reads true again; the other channels never do.
TEST(ModbusSimGlitch, TheFirstReadsAtTheAngleCarryTheGlitchThenItIsGone) {
    testing_support::TempDir dir;
    const auto cfg = dir.path() / "sim.json";
    std::ofstream(cfg) << R"({"duts": [{"offset_v": 2.0, "sensitivity_v_per_g": 0.1, "noise_v": 0,
                                         "glitch": {"at_deg": 0, "v": 0.5, "samples": 2}},
                                        {"offset_v": 2.5, "sensitivity_v_per_g": 0.1, "noise_v": 0}]})";
    SimProcess sim{TILTBENCH_SIM, {"--tcp-port", "0", "--config", cfg.string()}};
    json first2 = json::array();
    for (int i = 0; i < 2; ++i)
        first2.push_back({{"name", "ai" + std::to_string(i)}, {"table", "holding"}, {"address", i}, {"unit", "V"}, {"range_register", 200 + i}});
    Built<Accelerometer> adam(Role::accelerometer, tcp(sim, "advantech-adam-6017", {{"unit_id", 3}, {"channels", first2}}));
    std::vector<double> ch0, ch1;
    for (int k = 0; k < 4; ++k) {
        const auto s = adam.dev->read(adam.io());
        ASSERT_EQ(s.volts.size(), 2u);
        ch0.push_back(s.volts[0]);
        ch1.push_back(s.volts[1]);
    }
    EXPECT_NEAR(ch0[0], 2.5, 0.01);  // 2.0 + 0.5 at 0 deg
    EXPECT_NEAR(ch0[1], 2.5, 0.01);
    EXPECT_NEAR(ch0[2], 2.0, 0.01);
    EXPECT_NEAR(ch0[3], 2.0, 0.01);
    for (double v : ch1) EXPECT_NEAR(v, 2.5, 0.01);
}
