#include "link.hpp"

#include <cerrno>
#include <cmath>
#include <cstdio>

#include "tiltbench/drivers/error.hpp"

namespace tiltbench::drv::modbus {

namespace {

std::string hex(int address) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "0x%04X", address);
    return buf;
}

ErrorKind classify(int err) {
    if (err == ETIMEDOUT) return ErrorKind::timeout;
    if (err >= EMBXILFUN && err <= EMBXGTAR) return ErrorKind::device_exception;
    if (err >= EMBBADCRC && err <= EMBBADSLAVE) return ErrorKind::protocol;
    if (err == EINVAL) return ErrorKind::configuration;
    return ErrorKind::disconnected;  // EBADF, EPIPE, ECONNRESET, EIO, ECONNREFUSED, ...
}

void set_timeout(modbus_t* ctx, double seconds, bool response) {
    const double s = std::max(seconds, 0.001);
    const auto sec = static_cast<std::uint32_t>(s);
    const auto usec = static_cast<std::uint32_t>((s - sec) * 1e6);
    if (response) modbus_set_response_timeout(ctx, sec, usec);
    else modbus_set_byte_timeout(ctx, sec, usec);
}

}  // namespace

std::string LinkConfig::key() const { return rtu ? "modbus:rtu:" + device : "modbus:tcp:" + host + ":" + std::to_string(port); }

std::string LinkConfig::address() const {
    if (!rtu) return host + ":" + std::to_string(port);
    return device + " " + std::to_string(baud) + " " + std::to_string(data_bits) + parity + std::to_string(stop_bits);
}

bool LinkConfig::same_line_settings(const LinkConfig& o) const {
    return rtu == o.rtu && baud == o.baud && parity == o.parity && data_bits == o.data_bits && stop_bits == o.stop_bits;
}

Link::~Link() { close(); }

bool Link::is_open() const {
    std::lock_guard<std::mutex> lock(mu_);
    return connected_;
}

void Link::acquire() {
    std::lock_guard<std::mutex> lock(mu_);
    ++users_;
}

void Link::release() {
    std::lock_guard<std::mutex> lock(mu_);
    if (users_ > 0 && --users_ == 0) close_locked();
}

void Link::close() {
    std::lock_guard<std::mutex> lock(mu_);
    close_locked();
}

void Link::close_locked() {
    if (ctx_) {
        modbus_close(ctx_);
        modbus_free(ctx_);
        ctx_ = nullptr;
    }
    connected_ = false;
}

void Link::open(const std::string& who, const Io& io) {
    std::lock_guard<std::mutex> lock(mu_);
    open_locked(who, io);
}

void Link::open_locked(const std::string& who, const Io& io) {
    if (connected_) return;
    // Backoff: a link that failed to connect is not tried again before its time.
    if (io.clock.now_s() < next_attempt_s_) {
        if (next_attempt_s_ > io.deadline_s)
        {
            char buf[64];
            std::snprintf(buf, sizeof buf, "); next try in %.2f s", next_attempt_s_ - io.clock.now_s());
            throw DriverError(ErrorKind::disconnected, who,
                              "not connected to " + c_.address() + " (" + last_connect_error_ + buf);
        }
        if (!io.clock.sleep_until_s(next_attempt_s_, io.cancel)) io.check(who, "connect");
    }
    io.check(who, "connect to " + c_.address());
    close_locked();
    ctx_ = c_.rtu ? modbus_new_rtu(c_.device.c_str(), c_.baud, c_.parity, c_.data_bits, c_.stop_bits)
                  : modbus_new_tcp(c_.host.c_str(), c_.port);
    if (!ctx_)
        throw DriverError(ErrorKind::configuration, who,
                          "cannot make a Modbus context for " + c_.address() + ": " + modbus_strerror(errno));
    modbus_set_error_recovery(ctx_, MODBUS_ERROR_RECOVERY_NONE);
    set_timeout(ctx_, std::min(c_.response_timeout_s, std::max(io.remaining_s(), 0.001)), true);
    set_timeout(ctx_, c_.byte_timeout_s, false);
    if (modbus_connect(ctx_) == -1) {
        const int err = errno;
        last_connect_error_ = modbus_strerror(err);
        modbus_free(ctx_);
        ctx_ = nullptr;
        backoff_s_ = backoff_s_ == 0.0 ? c_.reconnect_min_s : std::min(backoff_s_ * 2.0, c_.reconnect_max_s);
        next_attempt_s_ = io.clock.now_s() + backoff_s_;
        throw DriverError(err == EINVAL ? ErrorKind::configuration : ErrorKind::disconnected, who,
                          "connect to " + c_.address() + ": " + last_connect_error_);
    }
    connected_ = true;
    backoff_s_ = 0.0;
    next_attempt_s_ = 0.0;
}

void Link::prepare(const std::string& who, int unit, const std::string& what, const Io& io) {
    open_locked(who, io);
    if (c_.rtu && c_.inter_request_gap_s > 0.0) {
        const double ready = last_request_end_s_ + c_.inter_request_gap_s;
        if (ready > io.clock.now_s() && !io.clock.sleep_until_s(ready, io.cancel)) io.check(who, what);
    }
    if (flush_before_next_) {
        const double quiet = io.clock.now_s() + std::max(c_.inter_request_gap_s, c_.byte_timeout_s);
        if (!io.clock.sleep_until_s(std::min(quiet, io.deadline_s), io.cancel)) io.check(who, what);
        modbus_flush(ctx_);
        flush_before_next_ = false;
    }
    io.check(who, what);
    set_timeout(ctx_, std::min(c_.response_timeout_s, io.remaining_s()), true);
    modbus_set_slave(ctx_, unit);
}

void Link::gap_after(const Io& io) { last_request_end_s_ = io.clock.now_s(); }

void Link::fail(const std::string& who, const std::string& what, int err) {
    const ErrorKind kind = classify(err);
    const std::string text = what + ": " + modbus_strerror(err);
    if (kind == ErrorKind::disconnected || (kind == ErrorKind::timeout && !c_.rtu)) {
        // Re-opened, with backoff, by the next call. After a TCP timeout too:
        // a late answer on the old connection would otherwise be taken for
        // the answer to the next request.
        close_locked();
    } else if (ctx_) {
        modbus_flush(ctx_);
        // On a serial line a late answer can still come: flush again before
        // the next request.
        if (kind == ErrorKind::timeout) flush_before_next_ = true;
    }
    throw DriverError(kind, who, text);
}

void Link::timed(const Io& io, double began_s, bool ok) {
    if (latency_) latency_->observe(io.clock.now_s() - began_s, ok);
}

std::vector<std::uint16_t> Link::read(const std::string& who, int unit, Table table, int address, int count,
                                      const Io& io) {
    std::lock_guard<std::mutex> lock(mu_);
    const std::string what = "read " + std::to_string(count) + " " + to_string(table) + (count == 1 ? "" : "s") +
                             " at " + hex(address) + " (unit " + std::to_string(unit) + ")";
    prepare(who, unit, what, io);
    std::vector<std::uint16_t> out(static_cast<std::size_t>(count));
    const double began_s = io.clock.now_s();
    int rc = -1;
    if (table == Table::holding) rc = modbus_read_registers(ctx_, address, count, out.data());
    else if (table == Table::input) rc = modbus_read_input_registers(ctx_, address, count, out.data());
    else {
        std::vector<std::uint8_t> bits(static_cast<std::size_t>(count));
        rc = table == Table::coil ? modbus_read_bits(ctx_, address, count, bits.data())
                                  : modbus_read_input_bits(ctx_, address, count, bits.data());
        for (int i = 0; i < count && rc != -1; ++i) out[static_cast<std::size_t>(i)] = bits[static_cast<std::size_t>(i)];
    }
    const int err = errno;
    timed(io, began_s, rc != -1);
    gap_after(io);
    if (rc == -1) fail(who, what, err);
    if (rc != count) throw DriverError(ErrorKind::protocol, who, what + ": " + std::to_string(rc) + " values in the answer");
    return out;
}

void Link::write_registers(const std::string& who, int unit, int address, const std::vector<std::uint16_t>& values,
                           const Io& io) {
    std::lock_guard<std::mutex> lock(mu_);
    const std::string what = "write " + std::to_string(values.size()) + " holding registers at " + hex(address) +
                             " (unit " + std::to_string(unit) + ")";
    prepare(who, unit, what, io);
    const double began_s = io.clock.now_s();
    const int rc = modbus_write_registers(ctx_, address, static_cast<int>(values.size()), values.data());
    const int err = errno;
    timed(io, began_s, rc != -1);
    gap_after(io);
    if (rc == -1) fail(who, what, err);
}

void Link::write_register(const std::string& who, int unit, int address, std::uint16_t value, const Io& io) {
    std::lock_guard<std::mutex> lock(mu_);
    const std::string what = "write holding register " + hex(address) + " (unit " + std::to_string(unit) + ")";
    prepare(who, unit, what, io);
    const double began_s = io.clock.now_s();
    const int rc = modbus_write_register(ctx_, address, value);
    const int err = errno;
    timed(io, began_s, rc != -1);
    gap_after(io);
    if (rc == -1) fail(who, what, err);
}

}  // namespace tiltbench::drv::modbus
