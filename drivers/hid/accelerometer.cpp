// mcp2221: DUT channels read through an MCP2221A bridge, from an ADS1115 or
// the bridge's own ADC.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "../core/factories.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/hid.hpp"
#include "tiltbench/core/json_reader.hpp"

namespace tiltbench::drv {
namespace hid {

namespace {
constexpr std::uint8_t kAdsConversion = 0x00, kAdsConfig = 0x01;
// Single-shot conversions at 128 SPS take 7.8 ms (datasheet: 1/DR, +10 %
// for the internal oscillator). OS, bit 15 of the config register, reads 0
// while one runs and 1 once it is done: polled every kAdsPollS, given up
// after kAdsMaxConversionS (a chip whose conversion never ends is a fault).
constexpr double kAdsPollS = 0.002, kAdsMaxConversionS = 0.05;
constexpr std::uint8_t kAdsOsBit = 0x80;  // in the config register's upper byte
constexpr double kBridgeAdcCounts = 1023.0;
const double kPgaVolts[] = {6.144, 4.096, 2.048, 1.024, 0.512, 0.256};

class Mcp2221Accelerometer final : public Accelerometer {
public:
    Mcp2221Accelerometer(std::unique_ptr<Transport> t, Mcp2221Config c) : t_(std::move(t)), c_(std::move(c)) {}
    void open(const Io& io) override {
        t_->open(name());
        Mcp2221(*t_, name()).set_i2c_speed(c_.i2c_speed_hz, io);
    }
    void close() override { t_->close(); }
    bool is_open() const override { return t_->is_open(); }
    DeviceInfo describe() const override { return {"mcp2221", "Microchip", "MCP2221A", "", c_.serial, t_->address()}; }
    std::size_t channel_count() const override { return c_.channels.size(); }
    std::vector<std::string> channel_names() const override {
        std::vector<std::string> n;
        for (const auto& ch : c_.channels) n.push_back(ch.name);
        return n;
    }
    AccelSample read(const Io& io) override {
        if (!t_->is_open()) open(io);  // after an unplug
        Mcp2221 bridge(*t_, name());
        AccelSample s;
        for (const auto& ch : c_.channels) {
            if (ch.source == Mcp2221Channel::Source::bridge_adc) {
                s.volts.push_back(bridge.adc(io)[static_cast<std::size_t>(ch.input)] / kBridgeAdcCounts * ch.vref_v);
                continue;
            }
            const std::uint16_t cfg = ads1115_config_word(ch.input, ch.full_scale_v);
            bridge.i2c_write(ch.address, {kAdsConfig, static_cast<std::uint8_t>(cfg >> 8), static_cast<std::uint8_t>(cfg & 0xFF)},
                             true, io);
            wait_conversion(bridge, ch, io);
            bridge.i2c_write(ch.address, {kAdsConversion}, false, io);
            const auto b = bridge.i2c_read(ch.address, 2, true, io);
            const auto raw = static_cast<std::int16_t>((b[0] << 8) | b[1]);
            s.volts.push_back(raw * ch.full_scale_v / 32768.0);
        }
        s.time_s = io.clock.now_s();
        return s;
    }

private:
    void wait_conversion(Mcp2221& bridge, const Mcp2221Channel& ch, const Io& io) {
        const double give_up_s = std::min(io.deadline_s, io.clock.now_s() + kAdsMaxConversionS);
        const double t0 = io.clock.now_s();
        for (int polls = 1;; ++polls) {
            bridge.i2c_write(ch.address, {kAdsConfig}, false, io);
            if (bridge.i2c_read(ch.address, 2, true, io)[0] & kAdsOsBit) return;
            if (io.clock.now_s() + kAdsPollS > give_up_s) {
                char buf[200];
                std::snprintf(buf, sizeof buf,
                              "ADS1115 at 0x%02X input %d: the conversion did not finish (OS, bit 15 of the config "
                              "register, still 0 after %d polls in %.0f ms)",
                              ch.address, ch.input, polls, (io.clock.now_s() - t0) * 1e3);
                throw DriverError(ErrorKind::timeout, name(), buf);
            }
            if (!io.clock.sleep_until_s(io.clock.now_s() + kAdsPollS, io.cancel)) io.check(name(), "conversion");
        }
    }
    std::unique_ptr<Transport> t_;
    Mcp2221Config c_;
};

}  // namespace

std::uint16_t ads1115_config_word(int input, double full_scale_v) {
    int pga = 1;
    for (int i = 0; i < 6; ++i)
        if (std::fabs(kPgaVolts[i] - full_scale_v) < 1e-9) pga = i;
    return static_cast<std::uint16_t>(0x8000 | ((4 + input) << 12) | (pga << 9) | 0x0100 | (4 << 5) | 0x0003);
}

Mcp2221Config parse_mcp2221(const nlohmann::json& j, const std::string& path, std::vector<std::string>& errors) {
    json::ObjectReader r(j, path, errors);
    r.known("type");
    Mcp2221Config c;
    c.serial = r.string("serial", false);
    c.i2c_speed_hz = static_cast<int>(r.integer_in("i2c_speed_hz", false, c.i2c_speed_hz, 47000, 400000));
    const nlohmann::json* chans = r.array("channels", true);
    r.reject_unknown();
    if (chans && (chans->empty() || chans->size() > 8)) r.error(r.path("channels"), "must list 1 to 8 channels");
    for (std::size_t i = 0; chans && i < chans->size(); ++i) {
        json::ObjectReader cr((*chans)[i], r.path("channels") + "[" + std::to_string(i) + "]", errors);
        Mcp2221Channel ch;
        ch.name = cr.string("name", false, "ch" + std::to_string(i));
        const auto src = cr.choice("source", true, "ads1115", {"ads1115", "bridge_adc"});
        ch.source = src == "bridge_adc" ? Mcp2221Channel::Source::bridge_adc : Mcp2221Channel::Source::ads1115;
        if (ch.source == Mcp2221Channel::Source::ads1115) {
            ch.address = static_cast<std::uint8_t>(cr.integer_in("address", false, 0x48, 0x48, 0x4B));
            ch.input = static_cast<int>(cr.integer_in("input", true, 0, 0, 3));
            ch.full_scale_v = cr.number("full_scale_v", false, 4.096);
            bool known = false;
            for (double v : kPgaVolts) known = known || std::fabs(v - ch.full_scale_v) < 1e-9;
            if (!known) cr.error(cr.path("full_scale_v"), "must be one of 6.144, 4.096, 2.048, 1.024, 0.512, 0.256");
        } else {
            ch.input = static_cast<int>(cr.integer_in("input", true, 0, 0, 2));
            ch.vref_v = cr.number_in("vref_v", false, 3.3, 0.5, 5.5);
        }
        cr.reject_unknown();
        c.channels.push_back(ch);
    }
    return c;
}

std::unique_ptr<Accelerometer> mcp2221_accelerometer(std::unique_ptr<Transport> transport, Mcp2221Config config) {
    return std::make_unique<Mcp2221Accelerometer>(std::move(transport), std::move(config));
}

}  // namespace hid

std::unique_ptr<Device> make_mcp2221_accelerometer(const nlohmann::json& j, const std::string& path, BuildContext&,
                                                   std::vector<std::string>& errors) {
    auto c = hid::parse_mcp2221(j, path, errors);
    auto t = hid::hidapi_transport(hid::kMcp2221Vid, hid::kMcp2221Pid, c.serial);
    return hid::mcp2221_accelerometer(std::move(t), std::move(c));
}

}  // namespace tiltbench::drv
