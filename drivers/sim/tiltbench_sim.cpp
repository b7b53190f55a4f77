// tiltbench-sim: the simulated bench served as real Modbus devices that
// behave as their vendors document them, at the addresses their presets in
// config/devices/ give (read at start: no address is written twice), so that
// the real Modbus path runs end to end with no hardware.
//
//   Modbus TCP on one port, one unit id per device:
//     80  WitMotion WT901C-485 inclinometer: roll ±180°, pitch folding at ±90°
//      1  Waveshare Analog Input 8CH: data type 2 (0-20 mA, µA) on every
//         channel as shipped, until a data type register is written
//      2  Oriental Motor AZ drive: STOP a level input, IN-POS, an alarm that
//         stays until ALM-RST
//      3  Advantech ADAM-6017: range codes in holding 200-207 (±10 V)
//      4  XY-MD02 temperature/humidity sensor (its address set to 4: the
//         factory's 1 is the analog input's): the room, 0.1 degC and 0.1 %RH
//   Modbus RTU (--rtu): the inclinometer, the analog input and the room sensor on one
//   pseudo-terminal (one RS-485 bus), the drive on another, the ADAM (a TCP
//   device) not at all; the path of each is printed.
//
// Faults (--fault, or "fault SPEC" / "clear" lines on standard input):
//   UNIT:no_reply[*N]      no answer (N times, default forever)
//   UNIT:slow=S[*N]        answer after S seconds
//   UNIT:exception=C[*N]   Modbus exception C
//   UNIT:bad_crc[*N]       RTU: an answer with a wrong CRC
//   UNIT:drop_after=K      TCP: drop the connection at its K-th request (once)
//   UNIT:stuck             the stage never reaches position
// UNIT 0 means every device.
#include <fcntl.h>
#include <modbus/modbus.h>
#include <poll.h>
#include <pty.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "tiltbench/core/json_reader.hpp"
#include "tiltbench/drivers/modbus.hpp"
#include "tiltbench/drivers/sim.hpp"
#include "tiltbench/estimators/model.hpp"
#include "sim_layout.hpp"

using namespace tiltbench;
using namespace tiltbench::drv;
using namespace tiltbench::sim;

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

enum class FaultKind { none, no_reply, slow, exception, bad_crc, drop_after, stuck };

struct Fault {
    int unit = 0;
    FaultKind kind = FaultKind::none;
    double arg = 0.0;
    int remaining = -1;  // -1: until cleared
};

bool parse_fault(const std::string& spec, Fault& f, std::string& error) {
    // UNIT:KIND[=ARG][*COUNT]
    const auto colon = spec.find(':');
    if (colon == std::string::npos) {
        error = "fault '" + spec + "': expected UNIT:KIND[=ARG][*COUNT]";
        return false;
    }
    try {
        f.unit = std::stoi(spec.substr(0, colon));
    } catch (...) {
        error = "fault '" + spec + "': the unit must be a number";
        return false;
    }
    std::string rest = spec.substr(colon + 1);
    if (auto star = rest.find('*'); star != std::string::npos) {
        f.remaining = std::atoi(rest.c_str() + star + 1);
        rest = rest.substr(0, star);
    }
    std::string kind = rest;
    if (auto eq = rest.find('='); eq != std::string::npos) {
        kind = rest.substr(0, eq);
        f.arg = std::atof(rest.c_str() + eq + 1);
    }
    const std::pair<const char*, FaultKind> kinds[] = {
        {"no_reply", FaultKind::no_reply}, {"slow", FaultKind::slow},         {"exception", FaultKind::exception},
        {"bad_crc", FaultKind::bad_crc},   {"drop_after", FaultKind::drop_after}, {"stuck", FaultKind::stuck}};
    for (const auto& [name, k] : kinds)
        if (kind == name) f.kind = k;
    if (f.kind == FaultKind::none) {
        error = "fault '" + spec + "': unknown kind '" + kind + "'";
        return false;
    }
    if (f.kind == FaultKind::drop_after && f.remaining < 0) f.remaining = 1;
    return true;
}

std::uint16_t crc16(const std::uint8_t* p, std::size_t n) {
    std::uint16_t crc = 0xFFFF;
    for (std::size_t i = 0; i < n; ++i) {
        crc ^= p[i];
        for (int b = 0; b < 8; ++b) crc = (crc & 1) ? (crc >> 1) ^ 0xA001 : crc >> 1;
    }
    return crc;
}

struct SimDut {
    est::SensorModel model;
    double noise_v = 0.002;
    // A glitch: the first `glitch_samples` reads within 0.5 deg of glitch_at_deg carry glitch_v more.
    double glitch_at_deg = 0, glitch_v = 0;
    int glitch_samples = 0;
};

// A read request's registers: a glitch counts its samples only in reads of its DUT's input.
struct RegisterRead {
    int first = -1, count = 0;
    bool covers(int reg) const { return reg >= first && reg < first + count; }
};

std::uint16_t as_u16(long v) { return static_cast<std::uint16_t>(static_cast<std::int16_t>(v)); }

class Bench {
public:
    explicit Bench(Layout l) : L(std::move(l)), world_(clock_) {}
    Layout L;
    SteadyClock clock_;
    SimWorld world_;
    std::vector<SimDut> duts;
    double steps_per_deg = 100.0;
    double incl_noise_deg = 0.01;
    double room_c = 22.4, room_rh = 41.5;  // what the XY-MD02 reads, with its noise
    std::vector<Fault> faults;
    std::mt19937_64 rng;  // --seed, else seeded from the clock (printed: "seed N")
    bool stuck_ = false;
    bool alarm_ = false;
    std::uint16_t last_input_ = 0;  // the AZ's driver input command, for ALM-RST's rising edge

    // The fault that applies to this unit now (and use one count of it).
    Fault take(int unit) {
        for (auto& f : faults) {
            if (f.remaining == 0 || (f.unit != 0 && f.unit != unit)) continue;
            if (f.kind == FaultKind::drop_after || f.kind == FaultKind::stuck) continue;  // not per request
            Fault copy = f;
            if (f.remaining > 0) --f.remaining;
            return copy;
        }
        return {};
    }
    bool has(int unit, FaultKind k) const {
        for (const auto& f : faults)
            if (f.kind == k && f.remaining != 0 && (f.unit == 0 || f.unit == unit)) return true;
        return false;
    }

    // The factory state: every Waveshare channel in data type 2 (0-20 mA).
    void factory(modbus_mapping_t* analog, modbus_mapping_t* adam, const std::vector<int>& adam_codes) {
        for (int reg : L.analog_types) analog->tab_registers[reg] = 2;
        for (std::size_t i = 0; i < L.adam_ranges.size(); ++i)
            adam->tab_registers[L.adam_ranges[i]] = static_cast<std::uint16_t>(i < adam_codes.size() ? adam_codes[i] : 0x0143);
    }

    double dut_v(std::size_t i, double angle, std::normal_distribution<double>& z, bool read) {
        if (i >= duts.size()) return 0.0;
        auto& d = duts[i];
        double glitch = 0;
        if (read && d.glitch_samples > 0 && std::fabs(angle - d.glitch_at_deg) < 0.5) {
            glitch = d.glitch_v;
            --d.glitch_samples;
        }
        return est::model_output_v(d.model, angle) + d.noise_v * z(rng) + glitch;
    }

    void refresh(int unit, modbus_mapping_t* m, RegisterRead read = {}) {
        std::normal_distribution<double> z(0.0, 1.0);
        const double angle = world_.angle_deg();
        if (unit == kInclinometerUnit) {
            const double a = std::remainder(angle + incl_noise_deg * z(rng), 360.0);
            // Pitch is an arcsine: beyond ±90° it folds back (100° reads 80°).
            const double pitch = a > 90.0 ? 180.0 - a : a < -90.0 ? -180.0 - a : a;
            m->tab_registers[L.roll] = as_u16(std::clamp(std::lround(a / L.angle_scale), -32768L, 32767L));
            m->tab_registers[L.pitch] = as_u16(std::clamp(std::lround(pitch / L.angle_scale), -32768L, 32767L));
            m->tab_registers[L.temperature] = as_u16(std::lround(25.0 / L.temperature_scale));
        } else if (unit == kEnvironmentUnit) {
            m->tab_input_registers[L.room_temperature] = as_u16(std::lround((room_c + 0.03 * z(rng)) / L.room_temperature_scale));
            m->tab_input_registers[L.room_humidity] =
                static_cast<std::uint16_t>(std::clamp(std::lround((room_rh + 0.2 * z(rng)) / L.room_humidity_scale), 0L, 1000L));
        } else if (unit == kAnalogUnit) {
            // What each data type makes of a voltage on the input (the current
            // types see it across the 249 ohm shunt).
            for (std::size_t i = 0; i < L.analog_inputs.size(); ++i) {
                const double v = dut_v(i, angle, z, read.covers(L.analog_inputs[i]));
                long raw = 0;
                switch (m->tab_registers[L.analog_types[i]]) {
                    case 0: raw = std::clamp(std::lround(v * 1e3), 0L, 5000L); break;
                    case 1: raw = std::clamp(std::lround(v * 1e3), 1000L, 5000L); break;
                    case 2: raw = std::clamp(std::lround(v / kShuntOhm * 1e6), 0L, 20000L); break;
                    case 3: raw = std::clamp(std::lround(v / kShuntOhm * 1e6), 4000L, 20000L); break;
                    default: raw = std::clamp(std::lround(v / 5.0 * 4095.0), 0L, 4095L); break;
                }
                m->tab_input_registers[L.analog_inputs[i]] = static_cast<std::uint16_t>(raw);
            }
        } else if (unit == kAdamUnit) {
            for (std::size_t i = 0; i < L.adam_inputs.size(); ++i) {
                const auto code = m->tab_registers[L.adam_ranges[i]];
                const auto it = std::find_if(L.adam_codes.begin(), L.adam_codes.end(),
                                             [&](const modbus::RangeCode& c) { return c.code == code; });
                double x = dut_v(i, angle, z, read.covers(L.adam_inputs[i]));  // in the range's unit
                if (it == L.adam_codes.end()) x = 0.0;
                else if (it->unit == "mV") x *= 1e3;
                else if (it->unit == "mA") x = 0.0;  // no current flows from a voltage output into an open input
                const double lo = it == L.adam_codes.end() ? 0.0 : it->min, hi = it == L.adam_codes.end() ? 1.0 : it->max;
                m->tab_registers[L.adam_inputs[i]] = static_cast<std::uint16_t>(
                    std::clamp(std::lround((x - lo) / (hi - lo) * L.adam_span), 0L, static_cast<long>(L.adam_span)));
            }
        } else if (unit == kStageUnit) {
            // SYS-BSY and MOVE while the profile runs; IN-POS only once the
            // plate has stopped ringing (within in_position_deg), later.
            const bool moving = stuck_ || clock_.now_s() < world_.arrives_at_s();
            const bool in_pos = !stuck_ && !world_.moving();
            const bool stop_on = (m->tab_registers[L.az_input] & L.az_stop) != 0;
            std::uint32_t st = 0;
            if (moving) st |= L.az_busy | L.az_move;
            if (alarm_) st |= L.az_alarm;
            if (!moving && !alarm_ && !stop_on) st |= L.az_ready;
            if (in_pos && !alarm_) st |= L.az_in_pos;
            modbus::encode(modbus::Type::u32, modbus::WordOrder::high_first, st, &m->tab_registers[L.az_status]);
            modbus::encode(modbus::Type::i32, modbus::WordOrder::high_first, std::round(angle * steps_per_deg),
                           &m->tab_registers[L.az_feedback]);
        }
    }

    // After a write to the stage: STOP held stops it; ALM-RST's rising edge
    // clears an alarm; a trigger starts a move unless STOP is on or the
    // drive is in alarm (a move it cannot make raises one).
    void after_write(int unit, modbus_mapping_t* m) {
        if (unit != kStageUnit) return;
        using modbus::Type;
        using modbus::WordOrder;
        std::uint16_t* r = m->tab_registers;
        const std::uint16_t input = r[L.az_input];
        const bool stop_on = (input & L.az_stop) != 0;
        if ((input & L.az_alarm_reset) && !(last_input_ & L.az_alarm_reset)) alarm_ = false;
        last_input_ = input;
        if (stop_on) {  // stops the stage, and holds it
            world_.stop();
            stuck_ = false;
        }
        if (modbus::decode_raw(Type::i32, WordOrder::high_first, &r[L.az_trigger]) == 0.0) return;
        modbus::encode(Type::i32, WordOrder::high_first, 0, &r[L.az_trigger]);
        if (stop_on || alarm_) return;  // no operation starts while STOP is on, or in alarm
        const double op = modbus::decode_raw(Type::i32, WordOrder::high_first, &r[L.az_method]);
        const double steps = modbus::decode_raw(Type::i32, WordOrder::high_first, &r[L.az_position]);
        const double speed_hz = modbus::decode_raw(Type::i32, WordOrder::high_first, &r[L.az_speed]);
        const double target = steps / steps_per_deg;
        const auto motion = world_.motion();
        if (op != 1.0 || target < motion.min_deg || target > motion.max_deg || speed_hz <= 0.0) {
            alarm_ = true;
            return;
        }
        if (has(kStageUnit, FaultKind::stuck)) {
            stuck_ = true;
            return;
        }
        stuck_ = false;
        auto mo = world_.motion();
        mo.slew_deg_per_s = speed_hz / steps_per_deg;
        world_.set_motion(mo);
        world_.move_to(target);
    }
};

// One served endpoint: a TCP client socket or an RTU pty (a bus with one or
// more devices on it).
struct Endpoint {
    modbus_t* ctx = nullptr;
    int fd = -1;
    bool rtu = false;
    std::vector<int> units;  // RTU: the devices on this line
    std::string path;        // RTU: the pty
    int requests = 0;
};

struct Maps {
    explicit Maps(const Layout& l) {
        const auto top = [](const std::vector<int>& regs, int at_least) {
            int m = at_least;
            for (int r : regs) m = std::max(m, r + 2);
            return m;
        };
        incl = modbus_mapping_new(0, 0, top({l.roll, l.pitch, l.temperature}, 0), 0);
        analog = modbus_mapping_new(0, 0, top(l.analog_types, 0), top(l.analog_inputs, 0));
        adam = modbus_mapping_new(0, 0, top(l.adam_ranges, top(l.adam_inputs, 0)), 0);
        stage = modbus_mapping_new(0, 0, top({l.az_trigger, l.az_status, l.az_feedback, l.az_input}, 0), 0);
        room = modbus_mapping_new(0, 0, 0, top({l.room_temperature, l.room_humidity}, 0));
    }
    ~Maps() {
        for (auto* m : {incl, analog, adam, stage, room}) modbus_mapping_free(m);
    }
    Maps(const Maps&) = delete;
    Maps& operator=(const Maps&) = delete;
    modbus_mapping_t *incl, *analog, *adam, *stage, *room;
    modbus_mapping_t* of(int unit) {
        return unit == kInclinometerUnit ? incl
               : unit == kAnalogUnit     ? analog
               : unit == kStageUnit      ? stage
               : unit == kAdamUnit       ? adam
               : unit == kEnvironmentUnit ? room
                                         : nullptr;
    }
};

// A hand-built RTU answer with its CRC spoiled.
void send_bad_crc(int fd, const std::uint8_t* req, modbus_mapping_t* m) {
    std::vector<std::uint8_t> out = {req[0], req[1]};
    const int fc = req[1];
    const int addr = (req[2] << 8) | req[3], qty = (req[4] << 8) | req[5];
    if ((fc == 3 || fc == 4) && m) {
        out.push_back(static_cast<std::uint8_t>(2 * qty));
        const std::uint16_t* regs = fc == 3 ? m->tab_registers : m->tab_input_registers;
        const int n = fc == 3 ? m->nb_registers : m->nb_input_registers;
        for (int i = 0; i < qty && addr + i < n; ++i) {
            out.push_back(static_cast<std::uint8_t>(regs[addr + i] >> 8));
            out.push_back(static_cast<std::uint8_t>(regs[addr + i] & 0xFF));
        }
    } else {
        out.insert(out.end(), req + 2, req + 6);
    }
    const std::uint16_t crc = crc16(out.data(), out.size()) ^ 0xFFFF;
    out.push_back(static_cast<std::uint8_t>(crc & 0xFF));
    out.push_back(static_cast<std::uint8_t>(crc >> 8));
    if (::write(fd, out.data(), out.size()) < 0) std::perror("tiltbench-sim: write");
}

// The length of an RTU request from its function code (the ones tiltbench
// sends), 0 when it is not one of them.
int rtu_frame_length(const std::uint8_t* q) {
    switch (q[1]) {
        case 1: case 2: case 3: case 4: case 5: case 6: return 8;
        case 15: case 16: return 9 + q[6];
        default: return 0;
    }
}

// Serve one request on an endpoint; false when the endpoint is to be closed.
bool serve(Endpoint& ep, Bench& bench, Maps& maps) {
    std::uint8_t query[MODBUS_TCP_MAX_ADU_LENGTH];
    modbus_set_socket(ep.ctx, ep.fd);
    if (ep.rtu) modbus_set_slave(ep.ctx, ep.units.front());
    int rc = modbus_receive(ep.ctx, query);
    if (rc == 0 && ep.rtu) {
        // libmodbus serves one slave per context, leaves a frame for another
        // in the buffer, and takes the next frame for that slave's answer (it
        // drops it). There is no other slave here: a fresh context reads the
        // next request, and one of this bus's other devices answers this one.
        modbus_free(ep.ctx);
        ep.ctx = modbus_new_rtu(ep.path.c_str(), 9600, 'N', 8, 1);
        modbus_set_socket(ep.ctx, ep.fd);
        rc = rtu_frame_length(query);
        if (rc <= 0 || std::find(ep.units.begin(), ep.units.end(), query[0]) == ep.units.end()) return true;
        const std::uint16_t crc = crc16(query, static_cast<std::size_t>(rc - 2));
        if (query[rc - 2] != (crc & 0xFF) || query[rc - 1] != (crc >> 8)) return true;  // garbled: no answer
        modbus_set_slave(ep.ctx, query[0]);
    }
    if (rc < 0) return ep.rtu;  // TCP: the client went away; RTU: a garbled frame
    if (rc == 0) return true;
    const int header = modbus_get_header_length(ep.ctx);
    const int unit = query[header - 1];
    const int fc = query[header];
    ++ep.requests;
    modbus_mapping_t* m = maps.of(unit);
    if (!ep.rtu) {
        for (auto& f : bench.faults) {
            if (f.kind != FaultKind::drop_after || f.remaining == 0 || (f.unit != 0 && f.unit != unit)) continue;
            if (ep.requests >= static_cast<int>(f.arg)) {
                f.remaining = 0;  // once
                std::fprintf(stderr, "fault: dropping the connection at its request %d\n", ep.requests);
                return false;
            }
        }
    }
    if (!m) {
        modbus_reply_exception(ep.ctx, query, MODBUS_EXCEPTION_GATEWAY_TARGET);
        return true;
    }
    const Fault f = bench.take(unit);
    switch (f.kind) {
        case FaultKind::no_reply: return true;
        case FaultKind::slow: ::usleep(static_cast<useconds_t>(f.arg * 1e6)); break;
        case FaultKind::exception:
            modbus_reply_exception(ep.ctx, query, static_cast<unsigned>(f.arg));
            return true;
        case FaultKind::bad_crc:
            if (ep.rtu) {
                bench.refresh(unit, m);
                send_bad_crc(ep.fd, query + header - 1, m);
                return true;
            }
            break;
        default: break;
    }
    RegisterRead read;
    if (fc == 3 || fc == 4) read = {(query[header + 1] << 8) | query[header + 2], (query[header + 3] << 8) | query[header + 4]};
    bench.refresh(unit, m, read);
    modbus_reply(ep.ctx, query, rc, m);
    if (fc == 6 || fc == 16) bench.after_write(unit, m);
    return true;
}

// What the config says of the devices' settings as found on the bench
// (the factory state where it says nothing).
struct Settings {
    std::vector<int> analog_data_types;  // per channel
    std::vector<int> adam_range_codes;
};

void load_config(const std::string& path, Bench& bench, Settings& settings) {
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot read " + path + ": " + std::strerror(errno));
    std::stringstream ss;
    ss << in.rdbuf();
    const auto j = nlohmann::json::parse(ss.str());
    std::vector<std::string> errors;
    json::ObjectReader r(j, "", errors);
    bench.steps_per_deg = r.number_in("steps_per_deg", false, bench.steps_per_deg, 1e-3, 1e7);
    bench.incl_noise_deg = r.number_in("inclinometer_noise_deg", false, bench.incl_noise_deg, 0.0, 10.0);
    bench.room_c = r.number_in("room_temperature_c", false, bench.room_c, -40.0, 60.0);
    bench.room_rh = r.number_in("room_humidity_pct", false, bench.room_rh, 0.0, 100.0);
    if (const auto* duts = r.array("duts", false)) {
        bench.duts.clear();
        for (std::size_t i = 0; i < duts->size() && i < kAnalogChannels; ++i) {
            json::ObjectReader d((*duts)[i], "duts[" + std::to_string(i) + "]", errors);
            SimDut s;
            d.string("name", false);
            s.model.offset_v = d.number_in("offset_v", false, 2.5, 0.0, 5.0);
            s.model.sensitivity_v_per_g = d.number_in("sensitivity_v_per_g", false, 0.1, 1e-6, 2.5);
            s.model.misalignment_deg = d.number_in("misalignment_deg", false, 0.0, -45.0, 45.0);
            s.model.nominal_phase_deg = d.number_in("nominal_phase_deg", false, 0.0, -360.0, 360.0);
            s.model.k2_per_g = d.number_in("k2_per_g", false, 0.0, -1.0, 1.0);
            s.noise_v = d.number_in("noise_v", false, s.noise_v, 0.0, 1.0);
            if (const nlohmann::json* g = d.object("glitch", false)) {
                json::ObjectReader gr(*g, "duts[" + std::to_string(i) + "].glitch", errors);
                s.glitch_at_deg = gr.number_in("at_deg", true, 0.0, -360.0, 360.0);
                s.glitch_v = gr.number_in("v", true, 0.0, -5.0, 5.0);
                s.glitch_samples = static_cast<int>(gr.number_in("samples", false, 1.0, 1.0, 1e6));
                gr.reject_unknown();
            }
            d.reject_unknown();
            bench.duts.push_back(s);
        }
    }
    const auto ints = [&](const char* key, long long lo, long long hi, std::vector<int>& out) {
        const auto* a = r.array(key, false);
        for (std::size_t i = 0; a && i < a->size(); ++i) {
            const auto& v = (*a)[i];
            if (!v.is_number_integer() || v.get<long long>() < lo || v.get<long long>() > hi)
                r.error(r.path(key) + "[" + std::to_string(i) + "]", "must be a whole number " + std::to_string(lo) + " to " + std::to_string(hi));
            else
                out.push_back(v.get<int>());
        }
    };
    ints("analog_data_types", 0, 4, settings.analog_data_types);
    ints("adam_range_codes", 0, 65535, settings.adam_range_codes);
    r.reject_unknown();
    if (!errors.empty()) {
        std::string all;
        for (const auto& e : errors) all += "\n  " + path + ": " + e;
        throw std::runtime_error("invalid config:" + all);
    }
}

// One pseudo-terminal: one RS-485 bus with these devices on it.
Endpoint open_rtu(const std::vector<std::pair<int, const char*>>& devices) {
    int master = -1, slave = -1;
    char name[128];
    if (openpty(&master, &slave, name, nullptr, nullptr) == -1)
        throw std::runtime_error(std::string("openpty: ") + std::strerror(errno));
    termios t{};
    tcgetattr(slave, &t);
    cfmakeraw(&t);
    tcsetattr(slave, TCSANOW, &t);
    // The slave fd stays open here so the master never sees a hang-up
    // between clients.
    Endpoint ep;
    ep.rtu = true;
    ep.fd = master;
    ep.path = name;
    ep.ctx = modbus_new_rtu(name, 9600, 'N', 8, 1);
    for (const auto& [unit, label] : devices) {
        ep.units.push_back(unit);
        std::printf("rtu %s %s slave %d\n", label, name, unit);
    }
    return ep;
}

}  // namespace

// A line on standard input: "clear", "fault SPEC", "angle".
void run_command(const std::string& cmd, Bench& bench) {
    if (cmd == "clear") {
        bench.faults.clear();
        bench.stuck_ = false;
        std::printf("faults cleared\n");
    } else if (cmd.rfind("fault ", 0) == 0) {
        Fault f;
        std::string error;
        if (parse_fault(cmd.substr(6), f, error)) {
            bench.faults.push_back(f);
            std::printf("fault added: %s\n", cmd.substr(6).c_str());
        } else {
            std::printf("error: %s\n", error.c_str());
        }
    } else if (cmd == "angle") {
        std::printf("angle %.4f\n", bench.world_.angle_deg());
    }
}

// Until SIGTERM or SIGINT: accept TCP clients, answer every endpoint's
// requests, and take commands from standard input. 1 on a poll failure.
int serve_loop(Bench& bench, Maps& maps, const std::string& host, int port, int listen_fd, std::vector<Endpoint>& endpoints) {
    bool stdin_open = true;
    std::string line_buf;
    while (!g_stop) {
        std::vector<pollfd> fds;
        if (listen_fd >= 0) fds.push_back({listen_fd, POLLIN, 0});
        if (stdin_open) fds.push_back({STDIN_FILENO, POLLIN, 0});
        const std::size_t first_ep = fds.size();
        for (const auto& ep : endpoints) fds.push_back({ep.fd, POLLIN, 0});
        const int n = ::poll(fds.data(), fds.size(), 200);
        if (n < 0) {
            if (errno == EINTR) continue;
            std::perror("tiltbench-sim: poll");
            return 1;
        }
        std::size_t k = 0;
        if (listen_fd >= 0) {
            if (fds[k].revents & POLLIN) {
                const int s = ::accept(listen_fd, nullptr, nullptr);
                if (s >= 0) {
                    Endpoint ep;
                    ep.fd = s;
                    ep.ctx = modbus_new_tcp(host.c_str(), port);
                    endpoints.push_back(ep);
                }
            }
            ++k;
        }
        if (stdin_open) {
            if (fds[k].revents & (POLLIN | POLLHUP)) {
                char buf[512];
                const ssize_t got = ::read(STDIN_FILENO, buf, sizeof buf);
                if (got <= 0) stdin_open = false;
                else line_buf.append(buf, static_cast<std::size_t>(got));
                for (auto nl = line_buf.find('\n'); nl != std::string::npos; nl = line_buf.find('\n')) {
                    const std::string cmd = line_buf.substr(0, nl);
                    line_buf.erase(0, nl + 1);
                    run_command(cmd, bench);
                }
            }
            ++k;
        }
        for (std::size_t i = 0; i < endpoints.size() && first_ep + i < fds.size(); ++i) {
            if (!(fds[first_ep + i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
            Endpoint& ep = endpoints[i];
            if (!serve(ep, bench, maps) && !ep.rtu) {
                ::close(ep.fd);
                modbus_free(ep.ctx);
                ep.fd = -1;
            }
        }
        std::erase_if(endpoints, [](const Endpoint& ep) { return ep.fd < 0; });
    }
    return 0;
}

// Modbus TCP on host:port (0: any free one), the port it got printed: the
// listening socket, or -1 with the reason on stderr.
int listen_tcp(const std::string& host, int port, modbus_t*& ctx) {
    ctx = modbus_new_tcp(host.c_str(), port);
    const int fd = modbus_tcp_listen(ctx, 8);
    if (fd == -1) {
        std::fprintf(stderr, "tiltbench-sim: listen on %s:%d: %s\n", host.c_str(), port, modbus_strerror(errno));
        return -1;
    }
    sockaddr_storage addr{};
    socklen_t len = sizeof addr;
    getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
    const int actual = ntohs(reinterpret_cast<sockaddr_in*>(&addr)->sin_port);
    std::printf("tcp %s:%d inclinometer=%d analog=%d stage=%d adam=%d room=%d\n", host.c_str(), actual, kInclinometerUnit, kAnalogUnit,
                kStageUnit, kAdamUnit, kEnvironmentUnit);
    return fd;
}

int main(int argc, char** argv) {
    CLI::App app{"tiltbench-sim: the simulated bench as Modbus TCP and RTU devices"};
    app.set_version_flag("--version", std::string("tiltbench-sim ") + TILTBENCH_VERSION);  // project(VERSION)
    std::string host = "127.0.0.1", config, stage_preset = "oriental-motor-az";
#ifdef TILTBENCH_PRESETS_SOURCE_DIR
    std::string presets = std::filesystem::exists("/usr/share/tiltbench/devices") ? "/usr/share/tiltbench/devices"
                                                                                   : TILTBENCH_PRESETS_SOURCE_DIR;
#else
    std::string presets = "/usr/share/tiltbench/devices";
#endif
    int port = 1502;
    bool rtu = false;
    std::vector<std::string> fault_specs;
    app.add_option("--tcp-host", host, "Address to listen on")->capture_default_str();
    app.add_option("--tcp-port", port, "Modbus TCP port (0: any free port; -1: no TCP)")->capture_default_str();
    app.add_flag("--rtu", rtu,
                 "Also serve Modbus RTU on pseudo-terminals: the inclinometer, the analog input and the room sensor on one bus, "
                 "the drive on another");
    app.add_option("--config", config,
                   "JSON: duts [...], steps_per_deg, inclinometer_noise_deg, room_temperature_c, room_humidity_pct, "
                   "analog_data_types [8], adam_range_codes [8]");
    app.add_option("--presets", presets, "The register maps: the presets directory")->capture_default_str();
    app.add_option("--stage-preset", stage_preset, "The drive's preset (its model variant)")->capture_default_str();
    app.add_option("--fault", fault_specs, "Inject a fault: UNIT:KIND[=ARG][*COUNT] (see the source header)");
    std::optional<std::uint64_t> seed;
    app.add_option("--seed", seed, "The noise's seed (default: from the clock, so each start draws new noise; the seed is "
                                   "printed, and --seed N repeats it)");
    CLI11_PARSE(app, argc, argv);

    Layout layout;
    try {
        layout = load_layout(presets, stage_preset);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "tiltbench-sim: the register maps in %s: %s\n", presets.c_str(), e.what());
        return 1;
    }
    Bench bench(layout);
    if (!seed) seed = static_cast<std::uint64_t>(std::chrono::system_clock::now().time_since_epoch().count()) ^
                      (static_cast<std::uint64_t>(getpid()) << 40);
    bench.rng.seed(*seed);
    Settings settings;
    bench.duts = {{{2.09, 0.1, 0.42, 0.0, 0.0, 0.0}, 0.002},
                  {{2.15, 0.1, 0.74, 0.0, 0.0, 0.0}, 0.002},
                  {{2.25, 0.1, 0.46, 0.0, 0.0, 0.0}, 0.002}};
    try {
        if (!config.empty()) load_config(config, bench, settings);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "tiltbench-sim: %s: %s\n", config.c_str(), e.what());
        return 1;
    }
    for (const auto& spec : fault_specs) {
        Fault f;
        std::string error;
        if (!parse_fault(spec, f, error)) {
            std::fprintf(stderr, "tiltbench-sim: %s\n", error.c_str());
            return 2;
        }
        bench.faults.push_back(f);
    }
    SimMotion motion;
    motion.min_deg = -180.0;
    motion.max_deg = 180.0;
    bench.world_.set_motion(motion);
    bench.world_.place(0.0);

    std::signal(SIGTERM, on_signal);
    std::signal(SIGINT, on_signal);
    std::signal(SIGPIPE, SIG_IGN);
    setvbuf(stdout, nullptr, _IOLBF, 0);

    Maps maps(bench.L);
    bench.factory(maps.analog, maps.adam, settings.adam_range_codes);
    for (std::size_t i = 0; i < settings.analog_data_types.size() && i < bench.L.analog_types.size(); ++i)
        maps.analog->tab_registers[bench.L.analog_types[i]] = static_cast<std::uint16_t>(settings.analog_data_types[i]);
    modbus_t* listener_ctx = nullptr;
    const int listen_fd = port >= 0 ? listen_tcp(host, port, listener_ctx) : -1;
    if (port >= 0 && listen_fd == -1) return 1;
    std::vector<Endpoint> endpoints;
    if (rtu) {
        try {
            endpoints.push_back(open_rtu({{kInclinometerUnit, "inclinometer"}, {kAnalogUnit, "analog"}, {kEnvironmentUnit, "room"}}));
            endpoints.push_back(open_rtu({{kStageUnit, "stage"}}));
        } catch (const std::exception& e) {
            std::fprintf(stderr, "tiltbench-sim: %s\n", e.what());
            return 1;
        }
    }
    std::printf("seed %llu\n", static_cast<unsigned long long>(*seed));
    std::printf("ready\n");

    const int rc = serve_loop(bench, maps, host, port, listen_fd, endpoints);
    for (auto& ep : endpoints) {
        ::close(ep.fd);
        modbus_free(ep.ctx);
    }
    if (listen_fd >= 0) ::close(listen_fd);
    if (listener_ctx) modbus_free(listener_ctx);
    return rc;
}
