// modbus_tcp / modbus_rtu: accelerometers, inclinometers and tilt drives
// described by register maps (a config block, or a preset from
// config/devices/ that the block may override).
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <nlohmann/json.hpp>
#include <sstream>

#include "../core/factories.hpp"
#include "checks.hpp"
#include "link.hpp"
#include "tiltbench/drivers/error.hpp"
#include "tiltbench/core/json_reader.hpp"

namespace tiltbench::drv {

using namespace modbus;
using nlohmann::json;

namespace {

const char* const kSerialKeys[] = {"device", "baud", "parity", "data_bits", "stop_bits", "inter_request_gap_s"};

// A preset file, and the preset it names in its own "preset" key under it
// (a model variant: "oriental-motor-az-c" is "oriental-motor-az" with its
// feedback register moved).
std::optional<json> load_preset(const json& name, const std::string& path, const std::string& presets_dir,
                                std::vector<std::string>& errors, int depth = 0) {
    if (!name.is_string()) {
        errors.push_back(path + ".preset: must be a string");
        return std::nullopt;
    }
    // A preset is a file name in presets_dir, never a path out of it.
    const std::string preset_name = name.get<std::string>();
    const bool plain = !preset_name.empty() && preset_name.size() <= 128 && preset_name.front() != '.' &&
                       preset_name.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-") ==
                           std::string::npos;
    if (!plain) {
        errors.push_back(path + ".preset: '" + preset_name.substr(0, 128) +
                         "' is not a preset name (letters, digits, '.', '_', '-'; no '/', not starting with '.')");
        return std::nullopt;
    }
    const std::string file = presets_dir + "/" + preset_name + ".json";
    std::ifstream in(file);
    if (presets_dir.empty() || !in) {
        errors.push_back(path + ".preset: no preset '" + preset_name + "' (" + file + " cannot be read)");
        return std::nullopt;
    }
    std::stringstream ss;
    ss << in.rdbuf();
    json preset;
    try {
        preset = json::parse(ss.str());
    } catch (const json::exception& e) {  // parse_error, and out_of_range for a number too large
        errors.push_back(file + ": not valid JSON: " + e.what());
        return std::nullopt;
    }
    if (!preset.is_object()) {
        errors.push_back(file + ": must be an object");
        return std::nullopt;
    }
    for (const auto& d : tiltbench::json::duplicate_keys(ss.str())) errors.push_back(file + ": " + d);
    for (const char* k : {"description", "source", "notes"}) preset.erase(k);
    if (!preset.contains("preset")) return preset;
    if (depth >= 4) {
        errors.push_back(file + ".preset: presets nest more than 4 deep");
        return std::nullopt;
    }
    auto base = load_preset(preset["preset"], file, presets_dir, errors, depth + 1);
    if (!base) return std::nullopt;
    for (auto it = preset.begin(); it != preset.end(); ++it)
        if (it.key() != "preset") (*base)[it.key()] = it.value();
    return base;
}

// The block with its preset's keys filled in; for TCP the preset's serial
// settings are dropped (a device behind a gateway keeps its map).
json with_preset(const json& block, const std::string& path, BuildContext& ctx, std::vector<std::string>& errors) {
    if (!block.is_object() || !block.contains("preset")) return block;
    auto loaded = load_preset(block["preset"], path, ctx.presets_dir, errors);
    if (!loaded) return block;
    json preset = std::move(*loaded);
    const bool tcp = block.value("type", "") == "modbus_tcp";
    if (tcp)
        for (const char* k : kSerialKeys) preset.erase(k);
    if (tcp && preset.contains("slave_id")) {
        preset["unit_id"] = preset["slave_id"];
        preset.erase("slave_id");
    }
    json merged = preset;
    for (auto it = block.begin(); it != block.end(); ++it)
        if (it.key() != "preset") merged[it.key()] = it.value();
    ctx.expanded[path] = {block["preset"].get<std::string>(), merged.dump()};
    return merged;
}

struct Common {
    std::shared_ptr<Link> link;
    int unit = 1;
    std::string make, model;
    std::vector<Check> checks;
    bool configure = false;  // write the configurable checks' values at open
};

Common parse_common(tiltbench::json::ObjectReader& r, BuildContext& ctx, std::vector<std::string>& errors) {
    Common c;
    r.known("type");
    c.checks = parse_checks(r.array("checks", false), r.path("checks"), errors);
    c.configure = r.boolean("configure", false);
    LinkConfig lc;
    lc.rtu = r.string("type", true) == "modbus_rtu";
    c.make = r.string("make", false);
    c.model = r.string("model", false);
    lc.response_timeout_s = r.number_in("response_timeout_s", false, lc.response_timeout_s, 0.001, 60.0);
    lc.byte_timeout_s = r.number_in("byte_timeout_s", false, lc.byte_timeout_s, 0.0001, 10.0);
    lc.reconnect_max_s = r.number_in("reconnect_max_s", false, lc.reconnect_max_s, 0.01, 600.0);
    if (lc.rtu) {
        lc.device = r.string("device", true);
        lc.baud = static_cast<int>(r.integer_in("baud", false, 9600, 300, 4000000));
        lc.parity = r.choice("parity", false, "N", {"N", "E", "O"})[0];
        lc.data_bits = static_cast<int>(r.integer_in("data_bits", false, 8, 7, 8));
        lc.stop_bits = static_cast<int>(r.integer_in("stop_bits", false, 1, 1, 2));
        lc.inter_request_gap_s = r.number_in("inter_request_gap_s", false, 0.005, 0.0, 10.0);
        c.unit = static_cast<int>(r.integer_in("slave_id", true, 1, 1, 247));
    } else {
        lc.host = r.string("host", true);
        lc.port = static_cast<int>(r.integer_in("port", false, 502, 1, 65535));
        c.unit = static_cast<int>(r.integer_in("unit_id", false, 1, 0, 255));
    }
    // Two devices at one address on one bus (or behind one TCP gateway) both
    // answer every request meant for either: refused, naming the other.
    const char* unit_key = lc.rtu ? "slave_id" : "unit_id";
    auto& taken_slot = ctx.shared[lc.key() + "#units"];
    if (!taken_slot) taken_slot = std::make_shared<std::map<int, std::string>>();
    auto& taken = *std::static_pointer_cast<std::map<int, std::string>>(taken_slot);
    if (const auto it = taken.find(c.unit); it != taken.end())
        r.error(r.path(unit_key), std::string(unit_key) + " " + std::to_string(c.unit) + " is " + it->second + "'s too, on " +
                                      lc.key().substr(7) + ": two devices at one address on a bus answer each other's "
                                      "requests; give each its own (the device's manual says how to set it)");
    else
        taken.emplace(c.unit, r.path(unit_key).substr(0, r.path(unit_key).rfind('.')));
    auto& slot = ctx.shared[lc.key()];
    if (slot) {
        c.link = std::static_pointer_cast<Link>(slot);
        if (!c.link->config().same_line_settings(lc))
            r.error(r.path("type"), "another device on " + lc.key().substr(7) +
                                        " uses other line settings (baud, parity, bits)");
    } else {
        auto& latency = ctx.request_latency[lc.address()];
        if (!latency) latency = std::make_shared<LatencyHistogram>();
        c.link = std::make_shared<Link>(lc, latency);
        slot = c.link;
    }
    return c;
}

// Read every point of a device, adjacent ones in one request.
std::vector<double> read_points(Link& link, const std::string& who, int unit, const std::vector<Point>& points,
                                const std::vector<ReadBlock>& blocks, const Io& io) {
    std::vector<double> values(points.size());
    for (const auto& b : blocks) {
        const auto regs = link.read(who, unit, b.table, b.address, b.count, io);
        for (std::size_t i : b.points) values[i] = decode(points[i], &regs[static_cast<std::size_t>(points[i].address - b.address)]);
    }
    return values;
}

class ModbusDevice {
protected:
    ~ModbusDevice() { close_link(); }
    // Devices on one bus share its link: it closes when the last one does.
    void open_link(const std::string& who, const Io& io) {
        c_.link->open(who, io);
        if (!held_) c_.link->acquire();
        held_ = true;
    }
    void close_link() {
        if (held_ && c_.link) c_.link->release();
        held_ = false;
        checked_ = false;
    }
    // The preset's checks, once per open: a device whose settings are wrong
    // does not open, and says every wrong setting at once. `more` adds the
    // device's own (an input's range codes).
    void ensure_checked(const std::string& who, const std::vector<std::string>& channels, const Io& io,
                        const std::function<void(std::vector<CheckResult>&)>& more = {}) {
        if (checked_) return;
        auto results = run_checks(*c_.link, who, c_.unit, c_.checks, channels, c_.configure, io);
        if (more) more(results);
        {
            std::lock_guard<std::mutex> lock(results_mu_);
            results_ = results;
        }
        try {
            require(who, results);
        } catch (const DriverError&) {
            close_link();  // a device with a wrong setting is not open
            throw;
        }
        checked_ = true;
    }
    std::vector<CheckResult> results() const {
        std::lock_guard<std::mutex> lock(results_mu_);
        return results_;
    }
    Common c_;
    bool held_ = false;
    std::atomic<bool> checked_{false};  // is_open() is asked from other threads
    mutable std::mutex results_mu_;
    std::vector<CheckResult> results_;
    DeviceInfo info(const char* kind) const {
        return {c_.link->config().rtu ? "modbus_rtu" : "modbus_tcp", c_.make, c_.model.empty() ? kind : c_.model, "",
                "", c_.link->config().address() + " unit " + std::to_string(c_.unit)};
    }
};

// ---- accelerometer ----------------------------------------------------------

// A channel whose scale comes from the device's range code (ADAM-6017:
// V = min + (max - min) * raw / raw_span).
struct Ranged {
    std::vector<int> registers;  // per channel, -1: a fixed scale
    std::vector<RangeCode> codes;
    double raw_span = 65535.0;
};

class ModbusAccelerometer final : public Accelerometer, ModbusDevice {
public:
    ModbusAccelerometer(Common c, std::vector<Point> points, std::vector<double> to_volts, Ranged ranged)
        : points_(std::move(points)), to_volts_(std::move(to_volts)), blocks_(plan_reads(points_)), ranged_(std::move(ranged)) {
        c_ = std::move(c);
    }
    void open(const Io& io) override {
        open_link(name(), io);
        checked_open(io);
    }
    void close() override { close_link(); }
    bool is_open() const override { return checked_ && c_.link->is_open(); }
    DeviceInfo describe() const override { return info("analog input"); }
    std::vector<CheckResult> check_results() const override { return results(); }
    std::size_t channel_count() const override { return points_.size(); }
    std::vector<std::string> channel_names() const override {
        std::vector<std::string> n;
        for (const auto& p : points_) n.push_back(p.name);
        return n;
    }
    AccelSample read(const Io& io) override {
        checked_open(io);
        AccelSample s;
        s.volts = read_points(*c_.link, name(), c_.unit, points_, blocks_, io);
        for (std::size_t i = 0; i < s.volts.size(); ++i) s.volts[i] *= to_volts_[i];
        s.time_s = io.clock.now_s();
        return s;
    }

private:
    void checked_open(const Io& io) {
        ensure_checked(name(), channel_names(), io, [&](std::vector<CheckResult>& out) { check_ranges(io, out); });
    }
    // Each ranged channel's code read; a voltage range sets its scale, any
    // other code fails its check.
    void check_ranges(const Io& io, std::vector<CheckResult>& out) {
        for (std::size_t i = 0; i < points_.size(); ++i) {
            if (ranged_.registers[i] < 0) continue;
            const auto regs = c_.link->read(name(), c_.unit, Table::holding, ranged_.registers[i], 1, io);
            const long long code = regs[0];
            CheckResult r{points_[i].name + " input range", false, false, hex(code)};
            const auto it = std::find_if(ranged_.codes.begin(), ranged_.codes.end(),
                                         [&](const RangeCode& c) { return c.code == code; });
            if (it == ranged_.codes.end()) {
                r.detail += " (holding " + hex(ranged_.registers[i]) + "), a code this preset does not know: set a voltage range";
            } else if (it->unit == "mA") {
                r.detail += " (" + it->name + "), a current range (holding " + hex(ranged_.registers[i]) +
                            "): an accelerometer's output is a voltage; set a voltage range";
            } else {
                const double k = it->unit == "mV" ? 1e-3 : 1.0;
                points_[i].scale = (it->max - it->min) * k / ranged_.raw_span;
                points_[i].offset = it->min * k;
                to_volts_[i] = 1.0;
                char buf[96];
                std::snprintf(buf, sizeof buf, " (%s): V = %g + %g * raw / %g", it->name.c_str(), it->min * k,
                              (it->max - it->min) * k, ranged_.raw_span);
                r.detail += buf;
                r.ok = true;
            }
            out.push_back(std::move(r));
        }
    }
    std::vector<Point> points_;
    std::vector<double> to_volts_;
    std::vector<ReadBlock> blocks_;
    Ranged ranged_;
};

// ---- inclinometer -----------------------------------------------------------

class ModbusInclinometer final : public Inclinometer, ModbusDevice {
public:
    ModbusInclinometer(Common c, std::vector<Point> points, double min_interval_s, std::optional<AngleRange> range)
        : points_(std::move(points)), blocks_(plan_reads(points_)), min_interval_s_(min_interval_s), range_(range) {
        c_ = std::move(c);
    }
    std::optional<AngleRange> angle_range() const override { return range_; }
    void open(const Io& io) override {
        open_link(name(), io);
        checked_open(io);
    }
    void close() override { close_link(); }
    bool is_open() const override { return checked_ && c_.link->is_open(); }
    DeviceInfo describe() const override { return info("inclinometer"); }
    std::vector<CheckResult> check_results() const override { return results(); }
    TiltSample read(const Io& io) override {
        checked_open(io);
        // No faster than the instrument updates: a closer reading repeats the last.
        io.next_sample(last_s_, min_interval_s_, name());
        const auto v = read_points(*c_.link, name(), c_.unit, points_, blocks_, io);
        TiltSample s;
        s.angle_deg = v[0];
        if (v.size() > 1) s.temperature_c = v[1];
        s.time_s = io.clock.now_s();
        return s;
    }

private:
    void checked_open(const Io& io) { ensure_checked(name(), {}, io); }
    std::vector<Point> points_;  // angle, then temperature if any
    std::vector<ReadBlock> blocks_;
    double min_interval_s_;
    std::optional<AngleRange> range_;
    double last_s_ = -1e300;
};

// ---- environment sensor ---------------------------------------------------------

// Temperature, then humidity if the map has it (an XY-MD02: input registers 1 and 2, x0.1).
class ModbusEnvironment final : public EnvironmentSensor, ModbusDevice {
public:
    ModbusEnvironment(Common c, std::vector<Point> points) : points_(std::move(points)), blocks_(plan_reads(points_)) {
        c_ = std::move(c);
    }
    void open(const Io& io) override {
        open_link(name(), io);
        ensure_checked(name(), {}, io);
    }
    void close() override { close_link(); }
    bool is_open() const override { return checked_ && c_.link->is_open(); }
    DeviceInfo describe() const override { return info("environment sensor"); }
    std::vector<CheckResult> check_results() const override { return results(); }
    EnvironmentSample read(const Io& io) override {
        ensure_checked(name(), {}, io);
        const auto v = read_points(*c_.link, name(), c_.unit, points_, blocks_, io);
        EnvironmentSample s;
        s.temperature_c = v[0];
        if (v.size() > 1) s.humidity_pct = v[1];
        s.time_s = io.clock.now_s();
        return s;
    }

private:
    std::vector<Point> points_;
    std::vector<ReadBlock> blocks_;
};

// ---- tilt drive ---------------------------------------------------------------

struct MoveWord {
    Type type = Type::i32;
    double value = 0.0;
    bool target = false;  // the target position in steps goes here
};

struct DriveConfig {
    double steps_per_deg = 100.0;
    int move_address = 0;
    std::vector<MoveWord> move_words;
    std::optional<double> speed_steps_per_s;  // the move word named "speed" (the AZ's operating speed, Hz)
    WordOrder word_order = WordOrder::high_first;
    Point status;
    std::uint32_t busy_mask = 0, ready_mask = 0, alarm_mask = 0, in_position_mask = 0;
    std::vector<std::pair<std::string, int>> bits;  // the status word's named bits, for messages
    bool has_position = false;
    Point position;  // feedback, steps
    // Write sequences: a level input (the AZ's STOP) is written on, then off,
    // or the drive stays stopped and refuses the next move.
    std::vector<Write> on_stop, alarm_reset;
    double busy_rise_timeout_s = 0.5, poll_interval_s = 0.02;
    double min_deg = -180.0, max_deg = 180.0;
};

class ModbusFixture final : public Fixture, ModbusDevice {
public:
    ModbusFixture(Common c, DriveConfig d) : d_(std::move(d)) { c_ = std::move(c); }
    void open(const Io& io) override {
        open_link(name(), io);
        checked_open(io);
    }
    void close() override { close_link(); }
    bool is_open() const override { return checked_ && c_.link->is_open(); }
    DeviceInfo describe() const override { return info("tilt drive"); }
    std::vector<CheckResult> check_results() const override { return results(); }

    void move_to(double angle_deg, const Io& io) override {
        if (angle_deg < d_.min_deg || angle_deg > d_.max_deg) {
            char buf[160];
            std::snprintf(buf, sizeof buf, "move to %+.3f deg is outside the travel %+.1f..%+.1f deg", angle_deg,
                          d_.min_deg, d_.max_deg);
            throw DriverError(ErrorKind::configuration, name(), buf);
        }
        checked_open(io);
        const auto st = read_status(io);
        if (st & d_.alarm_mask) throw alarm(st);
        std::vector<std::uint16_t> regs;
        for (const auto& w : d_.move_words) {
            std::uint16_t r[2];
            const double raw = w.target ? std::round(angle_deg * d_.steps_per_deg) : w.value;
            encode(w.type, d_.word_order, raw, r);
            regs.insert(regs.end(), r, r + register_count(w.type));
        }
        c_.link->write_registers(name(), c_.unit, d_.move_address, regs, io);
        target_deg_ = angle_deg;
        move_started_s_ = io.clock.now_s();
    }

    // First busy must rise (the drive took the move), then fall with READY
    // (and IN-POS, where the drive has it) set. A deadline that passes while
    // a status read is under way (a loaded machine wakes the poll late) is
    // the same "not in position" as one that passes between reads.
    void wait_in_position(const Io& io) override {
        bool seen_busy = false;
        std::optional<std::uint32_t> last;
        for (;;) {
            std::uint32_t st = 0;
            try {
                st = read_status(io);
            } catch (const DriverError& e) {
                if (e.kind() != ErrorKind::timeout || !io.expired()) throw;
                throw not_in_position(last, std::string(" (") + e.what() + ")");
            }
            last = st;
            if (st & d_.alarm_mask) throw alarm(st);
            const bool busy = (st & d_.busy_mask) != 0;
            const bool ready = (st & d_.ready_mask) == d_.ready_mask && (st & d_.in_position_mask) == d_.in_position_mask;
            if (busy) seen_busy = true;
            if (!busy && ready && (seen_busy || io.clock.now_s() - move_started_s_ >= d_.busy_rise_timeout_s)) return;
            const double next = io.clock.now_s() + d_.poll_interval_s;
            if (next > io.deadline_s) throw not_in_position(last, "");
            if (!io.clock.sleep_until_s(next, io.cancel)) io.check(name(), "wait in position");
        }
    }

    void stop(const Io& io) override { run_writes(*c_.link, name(), c_.unit, d_.on_stop, io); }
    std::optional<double> speed_deg_per_s() const override {
        if (!d_.speed_steps_per_s) return std::nullopt;
        return *d_.speed_steps_per_s / d_.steps_per_deg;
    }

    void reset_alarm(const Io& io) override {
        checked_open(io);
        const auto st = read_status(io);
        if (!(st & d_.alarm_mask)) return;
        if (d_.alarm_reset.empty()) throw alarm(st);
        run_writes(*c_.link, name(), c_.unit, d_.alarm_reset, io);
        if (const auto after = read_status(io); after & d_.alarm_mask)
            throw DriverError(ErrorKind::device_exception, name(),
                              "the drive stays in alarm after its alarm reset (" + bits_text(after) +
                                  "): the cause is still there; the drive's alarm code and manual say what it is");
    }

    FixtureStatus status(const Io& io) override {
        FixtureStatus s;
        const auto st = read_status(io);
        s.moving = (st & d_.busy_mask) != 0;
        s.alarm = (st & d_.alarm_mask) != 0;
        s.in_position = !s.moving && (st & d_.ready_mask) == d_.ready_mask && (st & d_.in_position_mask) == d_.in_position_mask;
        if (d_.has_position) {
            const auto r = c_.link->read(name(), c_.unit, d_.position.table, d_.position.address,
                                         register_count(d_.position.type), io);
            s.position_deg = decode(d_.position, r.data()) / d_.steps_per_deg;
        }
        s.detail = bits_text(st);
        return s;
    }

private:
    void checked_open(const Io& io) { ensure_checked(name(), {}, io); }
    std::uint32_t read_status(const Io& io) {
        const auto r = c_.link->read(name(), c_.unit, d_.status.table, d_.status.address, register_count(d_.status.type), io);
        return static_cast<std::uint32_t>(decode_raw(d_.status.type, d_.status.word_order, r.data()));
    }
    // "status 0x00002120: READY SYS-BSY MOVE" (the bits the preset names that are on).
    std::string bits_text(std::uint32_t st) const {
        std::string out = "status " + hex(st, 8);
        std::string on;
        for (const auto& [bit_name, bit] : d_.bits)
            if (st & (1u << bit)) on += (on.empty() ? "" : " ") + bit_name;
        if (!d_.bits.empty()) out += on.empty() ? ": none of its named bits on" : ": " + on;
        return out;
    }
    DriverError not_in_position(std::optional<std::uint32_t> st, const std::string& why) const {
        char buf[80];
        std::snprintf(buf, sizeof buf, "not in position at %+.3f deg before the deadline", target_deg_);
        return DriverError(ErrorKind::timeout, name(),
                           buf + (st ? " (" + bits_text(*st) + ")" : std::string(" (no status read)")) + why);
    }
    DriverError alarm(std::uint32_t st) const {
        return DriverError(ErrorKind::device_exception, name(),
                           "the drive is in alarm (" + bits_text(st) + ")" +
                               (d_.alarm_reset.empty() ? "" : ": the next start or resume resets it"));
    }
    DriveConfig d_;
    double target_deg_ = 0.0;
    double move_started_s_ = 0.0;
};

}  // namespace

bool modbus::read_preset(const std::string& presets_dir, const std::string& name, json& out,
                         std::vector<std::string>& errors) {
    auto p = load_preset(json(name), "preset", presets_dir, errors);
    if (p) out = std::move(*p);
    return p.has_value();
}

std::unique_ptr<Device> make_modbus_accelerometer(const json& raw, const std::string& path, BuildContext& ctx,
                                                  std::vector<std::string>& errors) {
    const json j = with_preset(raw, path, ctx, errors);
    tiltbench::json::ObjectReader r(j, path, errors);
    Common c = parse_common(r, ctx, errors);
    const json* arr = r.array("channels", true);
    Ranged ranged;
    ranged.codes = parse_range_codes(r.array("range_codes", false), r.path("range_codes"), errors);
    ranged.raw_span = r.number_in("raw_span", false, ranged.raw_span, 1.0, 4294967295.0);
    r.reject_unknown();
    // A channel's "range_register" is not part of its point.
    std::vector<Point> points;
    for (std::size_t i = 0; arr && i < arr->size(); ++i) {
        const std::string at = r.path("channels") + "[" + std::to_string(i) + "]";
        json point = (*arr)[i];
        int reg = -1;
        if (point.is_object() && point.contains("range_register")) {
            tiltbench::json::ObjectReader pr(point, at, errors);
            reg = static_cast<int>(pr.integer_in("range_register", true, 0, 0, 65535));
            point.erase("range_register");
            if (ranged.codes.empty()) pr.error(pr.path("range_register"), "needs the device's \"range_codes\"");
        }
        ranged.registers.push_back(reg);
        points.push_back(parse_point(point, at, errors));
    }
    if (arr && (points.empty() || points.size() > 16)) r.error(r.path("channels"), "must list 1 to 16 channels");
    std::vector<double> to_volts;
    for (std::size_t i = 0; i < points.size(); ++i) {
        const auto& u = points[i].unit;
        if (u == "V" || u.empty()) to_volts.push_back(1.0);
        else if (u == "mV") to_volts.push_back(1e-3);
        else r.error(r.path("channels") + "[" + std::to_string(i) + "].unit", "must be V or mV, not '" + u + "'");
        if (points[i].name.empty()) points[i].name = "ch" + std::to_string(i);
    }
    return std::make_unique<ModbusAccelerometer>(std::move(c), std::move(points), std::move(to_volts), std::move(ranged));
}

std::unique_ptr<Device> make_modbus_inclinometer(const json& raw, const std::string& path, BuildContext& ctx,
                                                 std::vector<std::string>& errors) {
    const json j = with_preset(raw, path, ctx, errors);
    tiltbench::json::ObjectReader r(j, path, errors);
    Common c = parse_common(r, ctx, errors);
    std::vector<Point> points;
    if (const json* a = r.object("angle", true)) {
        points.push_back(parse_point(*a, r.path("angle"), errors));
        if (points.back().unit != "deg") r.error(r.path("angle.unit"), "must be deg");
    }
    if (const json* t = r.object("temperature", false)) points.push_back(parse_point(*t, r.path("temperature"), errors));
    const double interval = r.number_in("min_interval_s", false, 0.01, 0.0, 10.0);
    // "angle_range_deg": [min, max]: what the axis read can measure (a preset states it).
    std::optional<AngleRange> range;
    if (const json* ar = r.array("angle_range_deg", false)) {
        if (ar->size() != 2 || !(*ar)[0].is_number() || !(*ar)[1].is_number() ||
            !((*ar)[0].get<double>() < (*ar)[1].get<double>()))
            r.error(r.path("angle_range_deg"), "must be [min, max] in degrees, min below max");
        else
            range = AngleRange{(*ar)[0].get<double>(), (*ar)[1].get<double>()};
    }
    r.reject_unknown();
    if (points.empty()) return nullptr;
    return std::make_unique<ModbusInclinometer>(std::move(c), std::move(points), interval, range);
}

std::unique_ptr<Device> make_modbus_environment(const json& raw, const std::string& path, BuildContext& ctx,
                                                std::vector<std::string>& errors) {
    const json j = with_preset(raw, path, ctx, errors);
    tiltbench::json::ObjectReader r(j, path, errors);
    Common c = parse_common(r, ctx, errors);
    std::vector<Point> points;
    if (const json* t = r.object("temperature", true)) {
        points.push_back(parse_point(*t, r.path("temperature"), errors));
        if (points.back().unit != "C") r.error(r.path("temperature.unit"), "must be C (degrees Celsius)");
    }
    if (const json* h = r.object("humidity", false)) {
        points.push_back(parse_point(*h, r.path("humidity"), errors));
        if (points.back().unit != "%RH") r.error(r.path("humidity.unit"), "must be %RH");
    }
    r.reject_unknown();
    if (points.empty()) return nullptr;
    return std::make_unique<ModbusEnvironment>(std::move(c), std::move(points));
}

std::unique_ptr<Device> make_modbus_fixture(const json& raw, const std::string& path, BuildContext& ctx,
                                            std::vector<std::string>& errors) {
    const json j = with_preset(raw, path, ctx, errors);
    tiltbench::json::ObjectReader r(j, path, errors);
    Common c = parse_common(r, ctx, errors);
    DriveConfig d;
    d.steps_per_deg = r.number_in("steps_per_deg", true, 100.0, 1e-3, 1e7);
    d.busy_rise_timeout_s = r.number_in("busy_rise_timeout_s", false, d.busy_rise_timeout_s, 0.0, 60.0);
    d.poll_interval_s = r.number_in("poll_interval_s", false, d.poll_interval_s, 0.001, 10.0);
    d.min_deg = r.number_in("min_deg", false, d.min_deg, -360.0, 360.0);
    d.max_deg = r.number_in("max_deg", false, d.max_deg, -360.0, 360.0);
    d.word_order = r.choice("word_order", false, "high_first", {"high_first", "low_first"}) == "low_first"
                       ? WordOrder::low_first
                       : WordOrder::high_first;
    if (const json* m = r.object("move", true)) {
        tiltbench::json::ObjectReader mr(*m, r.path("move"), errors);
        d.move_address = static_cast<int>(mr.integer_in("address", true, 0, 0, 65535));
        const json* words = mr.array("words", true);
        mr.reject_unknown();
        int targets = 0;
        for (std::size_t i = 0; words && i < words->size(); ++i) {
            tiltbench::json::ObjectReader wr((*words)[i], mr.path("words") + "[" + std::to_string(i) + "]", errors);
            MoveWord w;
            const auto t = wr.choice("type", false, "i32", {"u16", "i16", "u32", "i32"});
            w.type = t == "u16" ? Type::u16 : t == "i16" ? Type::i16 : t == "u32" ? Type::u32 : Type::i32;
            // What the word is (the simulator finds its slots by name); "speed" is
            // the move's speed in steps per second, whence the engine's motion timeout.
            const auto name = wr.string("name", false);
            w.target = wr.boolean("target", false);
            w.value = wr.number("value", !w.target, 0.0);
            if (name == "speed" && !w.target && w.value > 0) d.speed_steps_per_s = w.value;
            wr.reject_unknown();
            targets += w.target ? 1 : 0;
            d.move_words.push_back(w);
        }
        if (words && targets != 1) mr.error(mr.path("words"), "exactly one word must be the target");
    }
    if (const json* st = r.object("status", true)) {
        // A point (where the status word is) plus the meaning of its bits.
        tiltbench::json::ObjectReader sr(*st, r.path("status"), errors);
        d.busy_mask = static_cast<std::uint32_t>(sr.integer_in("busy_mask", true, 0, 1, 0xFFFFFFFFLL));
        d.ready_mask = static_cast<std::uint32_t>(sr.integer_in("ready_mask", false, 0, 0, 0xFFFFFFFFLL));
        d.alarm_mask = static_cast<std::uint32_t>(sr.integer_in("alarm_mask", false, 0, 0, 0xFFFFFFFFLL));
        d.in_position_mask = static_cast<std::uint32_t>(sr.integer_in("in_position_mask", false, 0, 0, 0xFFFFFFFFLL));
        if (const json* bits = sr.object("bits", false))
            for (auto it = bits->begin(); it != bits->end(); ++it) {
                if (!it.value().is_number_integer() || it.value().get<long long>() < 0 || it.value().get<long long>() > 31)
                    sr.error(sr.path("bits") + "." + it.key(), "must be a bit number 0 to 31");
                else
                    d.bits.emplace_back(it.key(), it.value().get<int>());
            }
        std::sort(d.bits.begin(), d.bits.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
        json point = st->is_object() ? *st : json::object();
        for (const char* k : {"busy_mask", "ready_mask", "alarm_mask", "in_position_mask", "bits"}) point.erase(k);
        d.status = parse_point(point, r.path("status"), errors);
    }
    if (const json* p = r.object("position", false)) {
        d.position = parse_point(*p, r.path("position"), errors);
        d.has_position = true;
    }
    if (j.is_object() && j.contains("stop"))
        r.error(r.path("stop"), "is now \"on_stop\": a list of writes, [{\"address\": A, \"value\": V}, ...], "
                                "done in order (a level input such as the AZ's STOP is written on, then off)");
    r.known("stop");
    d.on_stop = parse_writes(r.array("on_stop", false), r.path("on_stop"), errors);
    d.alarm_reset = parse_writes(r.array("alarm_reset", false), r.path("alarm_reset"), errors);
    r.reject_unknown();
    if (d.max_deg <= d.min_deg) r.error(r.path("max_deg"), "must be above min_deg");
    return std::make_unique<ModbusFixture>(std::move(c), std::move(d));
}

}  // namespace tiltbench::drv
