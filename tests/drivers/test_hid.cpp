// The MCP2221A protocol against a scripted transport that checks every byte
// written and answers like the chip (the bytes are written here from the
// datasheet, not from the driver), including NACK, busy, timeout and unplug.
// The hidapi path is exercised for real where it can be: enumeration, and a
// clear error when no bridge is connected.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "temp_dir.hpp"

#include <deque>
#include <nlohmann/json.hpp>

#include "errors.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/hid.hpp"
#include "tiltbench/drivers/registry.hpp"

using namespace tiltbench::drv;
using namespace tiltbench::drv::hid;

namespace {

Report report(std::initializer_list<std::pair<std::size_t, std::uint8_t>> bytes) {
    Report r{};
    for (auto [i, v] : bytes) r[i] = v;
    return r;
}
Report bytes(std::initializer_list<std::uint8_t> b) {
    Report r{};
    std::size_t i = 0;
    for (auto v : b) r[i++] = v;
    return r;
}

struct Step {
    Report expect;
    enum { answer, silence, unplug } what = answer;
    Report reply{};
};

class ScriptedTransport final : public Transport {
public:
    explicit ScriptedTransport(std::deque<Step> script) : script_(std::move(script)) {}
    void open(const std::string& who) override {
        if (absent) throw DriverError(ErrorKind::disconnected, who, "no MCP2221A is connected");
        ++opens;
        open_ = true;
    }
    void close() override { open_ = false; }
    bool is_open() const override { return open_; }
    void write(const std::string&, const Report& r) override {
        ASSERT_FALSE(script_.empty()) << "unexpected report 0x" << std::hex << int(r[0]);
        const Step s = script_.front();
        for (std::size_t i = 0; i < kReportSize; ++i)
            ASSERT_EQ(int(r[i]), int(s.expect[i])) << "byte " << i << " of report 0x" << std::hex << int(s.expect[0]);
        current_ = s;
        script_.pop_front();
        pending_ = true;
    }
    int read(Report& r, int) override {
        if (!pending_) return 0;
        if (current_.what == Step::silence) return 0;
        pending_ = false;
        if (current_.what == Step::unplug) return -1;
        r = current_.reply;
        return static_cast<int>(kReportSize);
    }
    std::string address() const override { return "scripted"; }
    bool done() const { return script_.empty(); }
    int opens = 0;
    bool absent = false;

private:
    std::deque<Step> script_;
    Step current_;
    bool pending_ = false;
    bool open_ = false;
};

// The exchanges of the datasheet, for address 0x48 (0x90 on the wire).
Step set_speed_100k() { return {report({{0, 0x10}, {3, 0x20}, {4, 117}}), Step::answer, report({{0, 0x10}, {3, 0x20}})}; }
Step status_ok() { return {report({{0, 0x10}}), Step::answer, report({{0, 0x10}})}; }
Step status_nack() { return {report({{0, 0x10}}), Step::answer, report({{0, 0x10}, {8, 0x25}, {20, 0x40}})}; }
Step cancel() { return {report({{0, 0x10}, {2, 0x10}}), Step::answer, report({{0, 0x10}, {2, 0x10}})}; }
Step write_config(std::uint8_t hi, std::uint8_t lo, std::uint8_t status = 0) {
    return {bytes({0x90, 3, 0, 0x90, 0x01, hi, lo}), Step::answer, report({{0, 0x90}, {1, status}})};
}
Step write_pointer0() { return {bytes({0x94, 1, 0, 0x90, 0x00}), Step::answer, report({{0, 0x94}})}; }
Step write_pointer1() { return {bytes({0x94, 1, 0, 0x90, 0x01}), Step::answer, report({{0, 0x94}})}; }
Step read2() { return {bytes({0x93, 2, 0, 0x90}), Step::answer, report({{0, 0x93}})}; }
Step get_data(std::uint8_t hi, std::uint8_t lo) {
    return {bytes({0x40}), Step::answer, report({{0, 0x40}, {2, 0x55}, {3, 2}, {4, hi}, {5, lo}})};
}

std::unique_ptr<Accelerometer> bench(ScriptedTransport*& t, std::deque<Step> script, nlohmann::json channels) {
    std::vector<std::string> errors;
    auto cfg = parse_mcp2221({{"type", "mcp2221"}, {"channels", channels}}, "accelerometer", errors);
    EXPECT_TRUE(errors.empty()) << errors.front();
    auto owned = std::make_unique<ScriptedTransport>(std::move(script));
    t = owned.get();
    auto a = mcp2221_accelerometer(std::move(owned), cfg);
    a->set_name("accelerometer (mcp2221 scripted)");
    return a;
}

// One poll of the config register: OS (bit 15) 0 while converting, 1 when done.
std::deque<Step> poll(bool done) {
    return {write_pointer1(), status_ok(), read2(), get_data(done ? 0xC3 : 0x43, 0x83)};
}
std::deque<Step> operator+(std::deque<Step> a, const std::deque<Step>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
}

const nlohmann::json kAin0 = {{{"name", "MA6"}, {"source", "ads1115"}, {"input", 0}, {"full_scale_v", 4.096}}};

}  // namespace

TEST(Mcp2221, Ads1115ConfigWordFollowsTheDatasheet) {
    // OS=1, MUX=100 (AIN0-GND), PGA=001 (±4.096), MODE=1, DR=100, COMP_QUE=11.
    EXPECT_EQ(ads1115_config_word(0, 4.096), 0xC383);
    EXPECT_EQ(ads1115_config_word(3, 2.048), 0xF583);
}

TEST(Mcp2221, ReadsAnAds1115ChannelByteForByte) {
    ScriptedTransport* t = nullptr;
    // 0x4168 = 16744 counts x 4.096/32768 = 2.093 V
    // Converting on the first poll, done on the second: then the conversion register.
    auto a = bench(t, std::deque<Step>{set_speed_100k(), write_config(0xC3, 0x83), status_ok()} + poll(false) + poll(true) +
                          std::deque<Step>{write_pointer0(), status_ok(), read2(), get_data(0x41, 0x68)},
                   kAin0);
    SteadyClock clock;
    a->open(Io::within(clock, 1.0));
    const auto s = a->read(Io::within(clock, 1.0));
    ASSERT_EQ(s.volts.size(), 1u);
    EXPECT_DOUBLE_EQ(s.volts[0], 16744 * 4.096 / 32768.0);
    EXPECT_TRUE(t->done());
}

TEST(Mcp2221, BridgeAdcChannelFromTheStatusReport) {
    ScriptedTransport* t = nullptr;
    Report st = report({{0, 0x10}, {52, 0xFF}, {53, 0x01}});  // ch1 = 511
    auto a = bench(t, {set_speed_100k(), {report({{0, 0x10}}), Step::answer, st}},
                   {{{"source", "bridge_adc"}, {"input", 1}, {"vref_v", 3.3}}});
    SteadyClock clock;
    a->open(Io::within(clock, 1.0));
    EXPECT_DOUBLE_EQ(a->read(Io::within(clock, 1.0)).volts[0], 511 / 1023.0 * 3.3);
}

TEST(Mcp2221, NackIsADeviceExceptionAndTheTransferIsCancelled) {
    ScriptedTransport* t = nullptr;
    auto a = bench(t, {set_speed_100k(), write_config(0xC3, 0x83), status_nack(), cancel()}, kAin0);
    SteadyClock clock;
    a->open(Io::within(clock, 1.0));
    try {
        a->read(Io::within(clock, 1.0));
        FAIL();
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::device_exception);
        EXPECT_NE(std::string(e.what()).find("I2C write of 3 byte(s) to 0x48: no acknowledge from the target (NACK)"),
                  std::string::npos)
            << e.what();
    }
    EXPECT_TRUE(t->done());
}

TEST(Mcp2221, BusyIsRetriedThenGivenUpWithACancel) {
    ScriptedTransport* t = nullptr;
    auto a = bench(t, std::deque<Step>{set_speed_100k(), write_config(0xC3, 0x83, 0x01), write_config(0xC3, 0x83, 0x01),
                                       write_config(0xC3, 0x83), status_ok()} +
                          poll(true) + std::deque<Step>{write_pointer0(), status_ok(), read2(), get_data(0, 1)},
                   kAin0);
    SteadyClock clock;
    a->open(Io::within(clock, 1.0));
    EXPECT_DOUBLE_EQ(a->read(Io::within(clock, 1.0)).volts[0], 4.096 / 32768.0);
    EXPECT_TRUE(t->done());

    std::deque<Step> stuck = {set_speed_100k()};
    for (int i = 0; i < 6; ++i) stuck.push_back(write_config(0xC3, 0x83, 0x01));
    stuck.push_back(cancel());
    auto b = bench(t, stuck, kAin0);
    b->open(Io::within(clock, 1.0));
    try {
        b->read(Io::within(clock, 1.0));
        FAIL();
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::device_exception);
        EXPECT_NE(std::string(e.what()).find("stayed busy; transfer cancelled"), std::string::npos) << e.what();
    }
    EXPECT_TRUE(t->done());
}

// A conversion that never finishes (OS stays 0) is a timeout naming the
// chip, after kAdsMaxConversionS (50 ms) of polls, in virtual time.
TEST(Mcp2221, AnAds1115ConversionThatNeverFinishesIsATimeout) {
    ScriptedTransport* t = nullptr;
    std::deque<Step> script{set_speed_100k(), write_config(0xC3, 0x83), status_ok()};
    for (int i = 0; i < 100; ++i) script = script + poll(false);
    auto a = bench(t, script, kAin0);
    VirtualClock clock;
    a->open(Io::within(clock, 1.0));
    const double t0 = clock.now_s();
    try {
        a->read(Io::within(clock, 1.0));
        FAIL();
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::timeout);
        EXPECT_NE(std::string(e.what()).find("ADS1115 at 0x48 input 0: the conversion did not finish (OS, bit 15 of the config "
                                             "register, still 0 after 25 polls in 48 ms)"),
                  std::string::npos)
            << e.what();
    }
    EXPECT_NEAR(clock.now_s() - t0, 0.048, 1e-9);
    EXPECT_FALSE(t->done());  // it stopped polling
}

TEST(Mcp2221, SilenceIsATimeoutWithinTheDeadline) {
    ScriptedTransport* t = nullptr;
    auto a = bench(t, {set_speed_100k(), {bytes({0x90, 3, 0, 0x90, 0x01, 0xC3, 0x83}), Step::silence, {}}}, kAin0);
    SteadyClock clock;
    a->open(Io::within(clock, 1.0));
    const double t0 = clock.now_s();
    try {
        a->read(Io::within(clock, 0.3));
        FAIL();
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::timeout);
        EXPECT_NE(std::string(e.what()).find("no answer to HID command 0x90"), std::string::npos) << e.what();
    }
    EXPECT_LT(clock.now_s() - t0, 0.6);
}

TEST(Mcp2221, UnplugIsDisconnectedAndTheNextReadReopens) {
    ScriptedTransport* t = nullptr;
    auto a = bench(t, std::deque<Step>{set_speed_100k(), {bytes({0x90, 3, 0, 0x90, 0x01, 0xC3, 0x83}), Step::unplug, {}},
                                       set_speed_100k(), write_config(0xC3, 0x83), status_ok()} +
                          poll(true) + std::deque<Step>{write_pointer0(), status_ok(), read2(), get_data(0x10, 0x00)},
                   kAin0);
    SteadyClock clock;
    a->open(Io::within(clock, 1.0));
    try {
        a->read(Io::within(clock, 1.0));
        FAIL();
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::disconnected);
    }
    EXPECT_FALSE(a->is_open());
    EXPECT_DOUBLE_EQ(a->read(Io::within(clock, 1.0)).volts[0], 0x1000 * 4.096 / 32768.0);
    EXPECT_EQ(t->opens, 2);
    EXPECT_TRUE(t->done());
}

TEST(Mcp2221, ConfigIsValidated) {
    std::vector<std::string> errors;
    parse_mcp2221({{"type", "mcp2221"}, {"i2c_speed_hz", 1000000},
                   {"channels", {{{"source", "ads1115"}, {"input", 5}, {"full_scale_v", 3.0}}, {{"source", "spi"}}}}},
                  "a", errors);
    auto has = [&](const std::string& s) { return tiltbench::testing_support::has_error(errors, s); };
    EXPECT_TRUE(has("a.i2c_speed_hz: must be between 47000 and 400000"));
    EXPECT_TRUE(has("a.channels[0].input: must be between 0 and 3, not 5"));
    EXPECT_TRUE(has("a.channels[0].full_scale_v: must be one of 6.144"));
    EXPECT_TRUE(has("a.channels[1].source: must be one of ads1115, bridge_adc, not 'spi'"));
}

TEST(HidapiTransport, EnumeratesAndSaysClearlyWhenNoBridgeIsThere) {
    // This machine has no MCP2221A: the real hidapi path must say so, not hang.
    const auto found = enumerate(kMcp2221Vid, kMcp2221Pid);
    SteadyClock clock;
    BuildContext ctx{clock, "", {}, {}, {}};
    std::vector<std::string> errors;
    auto a = build<Accelerometer>(Role::accelerometer,
                                  {{"type", "mcp2221"}, {"channels", {{{"source", "bridge_adc"}, {"input", 0}}}}},
                                  "drivers.accelerometer", ctx, errors);
    ASSERT_TRUE(a) << errors.front();
    if (!found.empty()) GTEST_SKIP() << "a real MCP2221A is connected";
    try {
        a->open(Io::within(clock, 1.0));
        FAIL();
    } catch (const DriverError& e) {
        EXPECT_EQ(e.kind(), ErrorKind::disconnected);
        EXPECT_NE(std::string(e.what()).find("no MCP2221A (04d8:00dd) is connected"), std::string::npos) << e.what();
    }
}

// The kernel's hid_mcp2221 driver holds the bridge: sysfs lists 04d8:00dd on
// the USB bus, no hidraw node. The error says so and what to do (a sysfs
// tree of the test's own: this machine has no USB).
TEST(HidapiTransport, ABridgeHeldByTheKernelDriverIsNamedAsTheCause) {
    namespace fs = std::filesystem;
    tiltbench::testing_support::TempDir dir;
    const fs::path root = dir.path();
    const auto usb_device = [&](const std::string& name, const char* vid, const char* pid) {
        const fs::path d = root / "bus/usb/devices" / name;
        fs::create_directories(d);
        std::ofstream(d / "idVendor") << vid << "\n";
        std::ofstream(d / "idProduct") << pid << "\n";
        return d;
    };
    EXPECT_EQ(hidraw_missing_cause(root.string(), kMcp2221Vid, kMcp2221Pid), "");  // no USB bus at all
    usb_device("1-1", "1d6b", "0002");
    EXPECT_EQ(hidraw_missing_cause(root.string(), kMcp2221Vid, kMcp2221Pid), "");  // no bridge on it
    const fs::path bridge = usb_device("1-1.2", "04d8", "00dd");
    const fs::path hid = bridge / "1-1.2:1.2" / "0003:04D8:00DD.0001";
    fs::create_directories(hid);
    fs::create_directories(root / "bus/hid/drivers/mcp2221");
    fs::create_directory_symlink(root / "bus/hid/drivers/mcp2221", hid / "driver");
    const auto cause = hidraw_missing_cause(root.string(), kMcp2221Vid, kMcp2221Pid);
    EXPECT_EQ(cause.rfind("an MCP2221A (04d8:00dd) is on the USB bus at 1-1.2 but has no hidraw node for hidapi: the "
                          "kernel's hid_mcp2221 driver holds it",
                          0),
              0u)
        << cause;
    EXPECT_NE(cause.find("modprobe -r hid_mcp2221"), std::string::npos);
    // Bound to hid-generic, it has its hidraw node: nothing to explain.
    fs::remove(hid / "driver");
    fs::create_directories(hid / "hidraw/hidraw0");
    EXPECT_EQ(hidraw_missing_cause(root.string(), kMcp2221Vid, kMcp2221Pid), "");
}
