// Internal: one Modbus link (a TCP connection or a serial line) over
// libmodbus, shared by the devices on it. A mutex makes each transaction
// whole: set the unit, send, receive. Errors are typed and name the device,
// the request and modbus_strerror(errno). After a failed transaction the
// link is flushed; on EBADF/EPIPE/ECONNRESET/EIO it is closed and re-opened
// with backoff on the next call (libmodbus's own recovery stays off).
#pragma once

#include <modbus/modbus.h>

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "tiltbench/drivers/io.hpp"
#include "tiltbench/drivers/modbus.hpp"

namespace tiltbench::drv::modbus {

struct LinkConfig {
    bool rtu = false;
    std::string host = "127.0.0.1";
    int port = 502;
    std::string device;  // RTU serial device
    int baud = 9600;
    char parity = 'N';
    int data_bits = 8, stop_bits = 1;
    double response_timeout_s = 0.5;
    double byte_timeout_s = 0.05;
    double inter_request_gap_s = 0.0;  // RTU: silence between requests
    double reconnect_min_s = 0.05, reconnect_max_s = 2.0;

    std::string key() const;      // what identifies the bus
    std::string address() const;  // host:port or device@baud parity
    bool same_line_settings(const LinkConfig& o) const;
};

class Link {
public:
    // `latency` receives every transaction's time (BuildContext::request_latency).
    Link(LinkConfig c, std::shared_ptr<LatencyHistogram> latency) : c_(std::move(c)), latency_(std::move(latency)) {}
    ~Link();
    Link(const Link&) = delete;
    Link& operator=(const Link&) = delete;

    const LinkConfig& config() const { return c_; }
    // `who` names the device in errors; `unit` is its slave / unit id.
    void open(const std::string& who, const Io& io);
    void close();
    bool is_open() const;
    // The devices holding the link open; release() by the last one closes it.
    void acquire();
    void release();
    // Registers as read; for coils and discrete inputs one 0/1 per bit.
    std::vector<std::uint16_t> read(const std::string& who, int unit, Table table, int address, int count, const Io& io);
    void write_registers(const std::string& who, int unit, int address, const std::vector<std::uint16_t>& values,
                         const Io& io);
    void write_register(const std::string& who, int unit, int address, std::uint16_t value, const Io& io);

private:
    void open_locked(const std::string& who, const Io& io);
    void close_locked();
    void prepare(const std::string& who, int unit, const std::string& what, const Io& io);
    [[noreturn]] void fail(const std::string& who, const std::string& what, int err);
    void gap_after(const Io& io);
    void timed(const Io& io, double began_s, bool ok);  // errno untouched

    LinkConfig c_;
    std::shared_ptr<LatencyHistogram> latency_;
    mutable std::mutex mu_;
    modbus_t* ctx_ = nullptr;
    bool connected_ = false;
    double next_attempt_s_ = 0.0;
    double backoff_s_ = 0.0;
    double last_request_end_s_ = -1e300;
    bool flush_before_next_ = false;
    int users_ = 0;
    std::string last_connect_error_;
};

}  // namespace tiltbench::drv::modbus
