// mcp2221: the MCP2221A protocol, the hidapi transport and the accelerometer
// made of the ADC channels behind it.
#include <hidapi/hidapi.h>

#include <cmath>
#include <cstdio>
#include <cwchar>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "../core/factories.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/drivers/hid.hpp"
#include "tiltbench/core/json_reader.hpp"

namespace tiltbench::drv::hid {

namespace {
constexpr std::uint8_t kStatus = 0x10, kCancel = 0x10, kSetSpeed = 0x20;
constexpr std::uint8_t kWrite = 0x90, kWriteNoStop = 0x94, kRead = 0x91, kReadRepeatedStart = 0x93, kGetData = 0x40;
constexpr std::uint8_t kOk = 0x00, kBusy = 0x01;
constexpr std::uint8_t kStateReadComplete = 0x55, kStateAddressNack = 0x25;
constexpr std::uint8_t kNackBit = 0x40;  // status [20]
constexpr std::uint8_t kReadError = 127;
constexpr int kBusyRetries = 5;
constexpr double kBusyWaitS = 0.001;
constexpr std::size_t kMaxChunk = 60;
constexpr int kBridgeClockHz = 12000000;

std::string hex2(unsigned v) {
    char b[8];
    std::snprintf(b, sizeof b, "0x%02X", v);
    return b;
}
}  // namespace

Report Mcp2221::command(const Report& out, const Io& io) {
    io.check(who_, "HID command " + hex2(out[0]));
    if (!t_.is_open()) t_.open(who_);
    t_.write(who_, out);
    Report in{};
    for (;;) {
        const int ms = static_cast<int>(std::ceil(std::max(0.0, io.remaining_s()) * 1000.0));
        const int n = t_.read(in, std::min(ms, 100));
        if (n < 0) {
            t_.close();  // unplugged: re-opened by the next call
            throw DriverError(ErrorKind::disconnected, who_, "read of the answer to " + hex2(out[0]) + " failed (unplugged?)");
        }
        if (n > 0) break;
        if (io.cancel.cancelled()) throw DriverError(ErrorKind::cancelled, who_, "HID command " + hex2(out[0]) + ": cancelled");
        if (io.expired()) throw DriverError(ErrorKind::timeout, who_, "no answer to HID command " + hex2(out[0]));
    }
    if (in[0] != out[0])
        throw DriverError(ErrorKind::protocol, who_, "answer " + hex2(in[0]) + " to command " + hex2(out[0]));
    return in;
}

Report Mcp2221::command_not_busy(const Report& out, const char* what, const Io& io) {
    for (int attempt = 0;; ++attempt) {
        const Report in = command(out, io);
        if (in[1] == kOk) return in;
        if (in[1] != kBusy)
            throw DriverError(ErrorKind::device_exception, who_, std::string(what) + ": status " + hex2(in[1]));
        if (attempt == kBusyRetries) {
            cancel(io);
            throw DriverError(ErrorKind::device_exception, who_,
                              std::string(what) + ": the I2C engine stayed busy; transfer cancelled");
        }
        io.clock.sleep_until_s(io.clock.now_s() + kBusyWaitS, io.cancel);
    }
}

void Mcp2221::set_i2c_speed(int hz, const Io& io) {
    Report r{};
    r[0] = kStatus;
    r[3] = kSetSpeed;
    r[4] = static_cast<std::uint8_t>(kBridgeClockHz / hz - 3);
    const Report in = command(r, io);
    if (in[3] != kSetSpeed) {  // a transfer in progress refuses the change: cancel it and retry once
        cancel(io);
        if (command(r, io)[3] != kSetSpeed)
            throw DriverError(ErrorKind::device_exception, who_, "the bridge refused the I2C speed " + std::to_string(hz) + " Hz");
    }
}

void Mcp2221::cancel(const Io& io) {
    Report r{};
    r[0] = kStatus;
    r[2] = kCancel;
    command(r, io);
}

void Mcp2221::i2c_write(std::uint8_t address, const std::vector<std::uint8_t>& data, bool stop, const Io& io) {
    const std::string what = "I2C write of " + std::to_string(data.size()) + " byte(s) to " + hex2(address);
    for (std::size_t sent = 0; sent < data.size() || (data.empty() && sent == 0);) {
        Report r{};
        r[0] = stop ? kWrite : kWriteNoStop;
        r[1] = static_cast<std::uint8_t>(data.size() & 0xFF);
        r[2] = static_cast<std::uint8_t>(data.size() >> 8);
        r[3] = static_cast<std::uint8_t>(address << 1);
        const std::size_t chunk = std::min(kMaxChunk, data.size() - sent);
        for (std::size_t i = 0; i < chunk; ++i) r[4 + i] = data[sent + i];
        command_not_busy(r, what.c_str(), io);
        sent += chunk;
        if (data.empty()) break;
    }
    // Did the target acknowledge? The status report says.
    Report s{};
    s[0] = kStatus;
    const Report st = command(s, io);
    if (st[20] & kNackBit) {
        cancel(io);
        throw DriverError(ErrorKind::device_exception, who_, what + ": no acknowledge from the target (NACK)");
    }
}

std::vector<std::uint8_t> Mcp2221::i2c_read(std::uint8_t address, std::size_t count, bool repeated_start, const Io& io) {
    const std::string what = "I2C read of " + std::to_string(count) + " byte(s) from " + hex2(address);
    Report r{};
    r[0] = repeated_start ? kReadRepeatedStart : kRead;
    r[1] = static_cast<std::uint8_t>(count & 0xFF);
    r[2] = static_cast<std::uint8_t>(count >> 8);
    r[3] = static_cast<std::uint8_t>(address << 1);
    command_not_busy(r, what.c_str(), io);
    std::vector<std::uint8_t> out;
    while (out.size() < count) {
        Report g{};
        g[0] = kGetData;
        const Report in = command(g, io);
        if (in[2] == kStateAddressNack) {
            cancel(io);
            throw DriverError(ErrorKind::device_exception, who_, what + ": no acknowledge from the target (NACK)");
        }
        if (in[1] != kOk || in[3] == kReadError) {
            cancel(io);
            throw DriverError(ErrorKind::device_exception, who_, what + ": the bridge reports a read error");
        }
        if (in[2] != kStateReadComplete || in[3] == 0) {  // not there yet
            io.clock.sleep_until_s(io.clock.now_s() + kBusyWaitS, io.cancel);
            io.check(who_, what);
            continue;
        }
        const std::size_t n = std::min<std::size_t>(in[3], kMaxChunk);
        out.insert(out.end(), in.begin() + 4, in.begin() + 4 + static_cast<long>(n));
    }
    out.resize(count);
    return out;
}

std::array<std::uint16_t, 3> Mcp2221::adc(const Io& io) {
    Report r{};
    r[0] = kStatus;
    const Report in = command(r, io);
    if (in[1] != kOk) throw DriverError(ErrorKind::device_exception, who_, "status: " + hex2(in[1]));
    std::array<std::uint16_t, 3> v{};
    for (int c = 0; c < 3; ++c)
        v[static_cast<std::size_t>(c)] = static_cast<std::uint16_t>(in[50 + 2 * c] | (in[51 + 2 * c] << 8));
    return v;
}

// ---- hidapi ---------------------------------------------------------------------

namespace {

std::string narrow(const wchar_t* w) {
    std::string s;
    for (; w && *w; ++w) s += (*w < 128) ? static_cast<char>(*w) : '?';
    return s;
}

class HidapiTransport final : public Transport {
public:
    HidapiTransport(std::uint16_t vid, std::uint16_t pid, std::string serial) : vid_(vid), pid_(pid), serial_(std::move(serial)) {}
    ~HidapiTransport() override { close(); }
    void open(const std::string& who) override {
        if (dev_) return;
        if (hid_init() != 0) throw DriverError(ErrorKind::configuration, who, "hidapi cannot be initialised");
        const auto found = enumerate(vid_, pid_);
        char id[16];
        std::snprintf(id, sizeof id, "%04x:%04x", vid_, pid_);
        for (const auto& d : found) {
            if (!serial_.empty() && d.serial != serial_) continue;
            dev_ = hid_open_path(d.path.c_str());
            if (!dev_)
                throw DriverError(ErrorKind::disconnected, who,
                                  "cannot open " + d.path + " (" + id + "): " + narrow(hid_error(nullptr)) +
                                      " (is the udev rule installed and the user in the plugdev group?)");
            path_ = d.path;
            return;
        }
        const std::string cause = found.empty() ? hidraw_missing_cause("/sys", vid_, pid_) : "";
        throw DriverError(ErrorKind::disconnected, who,
                          cause.empty() ? std::string("no MCP2221A (") + id + (serial_.empty() ? "" : " serial " + serial_) +
                                              ") is connected: " + std::to_string(found.size()) + " device(s) with that id found"
                                        : cause);
    }
    void close() override {
        if (dev_) hid_close(dev_);
        dev_ = nullptr;
    }
    bool is_open() const override { return dev_ != nullptr; }
    void write(const std::string& who, const Report& report) override {
        std::uint8_t buf[kReportSize + 1] = {0};  // report id 0 first
        std::copy(report.begin(), report.end(), buf + 1);
        if (hid_write(dev_, buf, sizeof buf) < 0) {
            const std::string why = narrow(hid_error(dev_));
            close();
            throw DriverError(ErrorKind::disconnected, who, "HID write failed: " + why);
        }
    }
    int read(Report& report, int timeout_ms) override {
        return hid_read_timeout(dev_, report.data(), report.size(), timeout_ms);
    }
    std::string address() const override {
        char id[64];
        std::snprintf(id, sizeof id, "usb %04x:%04x%s%s", vid_, pid_, serial_.empty() ? "" : " serial ", serial_.c_str());
        return id;
    }

private:
    std::uint16_t vid_, pid_;
    std::string serial_, path_;
    hid_device* dev_ = nullptr;
};

}  // namespace

std::vector<HidDeviceInfo> enumerate(std::uint16_t vid, std::uint16_t pid) {
    std::vector<HidDeviceInfo> out;
    if (hid_init() != 0) return out;
    hid_device_info* list = hid_enumerate(vid, pid);
    for (auto* d = list; d; d = d->next)
        out.push_back({d->path ? d->path : "", narrow(d->serial_number), narrow(d->manufacturer_string), narrow(d->product_string)});
    hid_free_enumeration(list);
    return out;
}

namespace {
std::string read_word(const std::filesystem::path& p) {
    std::ifstream in(p);
    std::string w;
    in >> w;
    return w;
}
}  // namespace

std::string hidraw_missing_cause(const std::string& sysfs_root, std::uint16_t vid, std::uint16_t pid) {
    namespace fs = std::filesystem;
    char want_vid[8], want_pid[8];
    std::snprintf(want_vid, sizeof want_vid, "%04x", vid);
    std::snprintf(want_pid, sizeof want_pid, "%04x", pid);
    std::error_code ec;
    const fs::path usb = fs::path(sysfs_root) / "bus/usb/devices";
    for (const auto& d : fs::directory_iterator(usb, ec)) {
        if (read_word(d.path() / "idVendor") != want_vid || read_word(d.path() / "idProduct") != want_pid) continue;
        // Its HID interface: <dev>/<dev>:1.2/<hid-id>/hidraw/hidrawN when hidraw has it, and driver -> .../mcp2221.
        std::string driver;
        bool hidraw = false;
        for (const auto& f : fs::recursive_directory_iterator(d.path(), fs::directory_options::none, ec)) {
            if (f.path().filename() == "hidraw") hidraw = true;
            if (f.path().filename() == "driver" && f.is_symlink(ec) && driver.empty()) {
                const auto target = fs::read_symlink(f.path(), ec).filename().string();
                if (target != "usb" && target != "usbhid") driver = target;
            }
        }
        if (hidraw) return "";
        char buf[64];
        std::snprintf(buf, sizeof buf, "an MCP2221A (%s:%s) is on the USB bus at ", want_vid, want_pid);
        return buf + d.path().filename().string() + " but has no hidraw node for hidapi: " +
               (driver == "mcp2221" ? std::string("the kernel's hid_mcp2221 driver holds it")
                                    : "the HID driver '" + (driver.empty() ? std::string("(none)") : driver) + "' holds it") +
               " (Linux 5.7 and later bind it as an I2C adapter and GPIO chip); install "
               "systemd/modprobe.d/tiltbench-mcp2221.conf as /etc/modprobe.d/tiltbench-mcp2221.conf, run "
               "'modprobe -r hid_mcp2221' and plug the bridge in again";
    }
    return "";
}

std::unique_ptr<Transport> hidapi_transport(std::uint16_t vid, std::uint16_t pid, std::string serial) {
    return std::make_unique<HidapiTransport>(vid, pid, std::move(serial));
}

}  // namespace tiltbench::drv::hid
