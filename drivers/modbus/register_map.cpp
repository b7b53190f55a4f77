#include <algorithm>
#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>

#include "tiltbench/core/json_reader.hpp"
#include "tiltbench/drivers/modbus.hpp"

namespace tiltbench::drv::modbus {

namespace {
constexpr int kMaxReadRegisters = 125;  // Modbus: one FC03/FC04 request
constexpr int kMaxReadBits = 2000;      // one FC01/FC02 request
constexpr int kMaxAddress = 65535;

bool is_bits(Table t) { return t == Table::coil || t == Table::discrete_input; }

std::uint32_t join(WordOrder order, const std::uint16_t* r) {
    return order == WordOrder::high_first ? (std::uint32_t{r[0]} << 16) | r[1] : (std::uint32_t{r[1]} << 16) | r[0];
}
}  // namespace

int register_count(Type type) { return (type == Type::u16 || type == Type::i16) ? 1 : 2; }

const char* to_string(Table t) {
    switch (t) {
        case Table::coil: return "coil";
        case Table::discrete_input: return "discrete input";
        case Table::holding: return "holding register";
        case Table::input: return "input register";
    }
    return "?";
}

double decode_raw(Type type, WordOrder order, const std::uint16_t* r) {
    switch (type) {
        case Type::u16: return r[0];
        case Type::i16: return static_cast<std::int16_t>(r[0]);
        case Type::u32: return join(order, r);
        case Type::i32: return static_cast<std::int32_t>(join(order, r));
        case Type::f32: {
            const std::uint32_t bits = join(order, r);
            float f;
            std::memcpy(&f, &bits, sizeof f);
            return f;
        }
    }
    return 0.0;
}

double decode(const Point& p, const std::uint16_t* regs) {
    return decode_raw(p.type, p.word_order, regs) * p.scale + p.offset;
}

void encode(Type type, WordOrder order, double raw, std::uint16_t* r) {
    std::uint32_t bits = 0;
    switch (type) {
        case Type::u16: r[0] = static_cast<std::uint16_t>(std::lround(raw)); return;
        case Type::i16: r[0] = static_cast<std::uint16_t>(static_cast<std::int16_t>(std::lround(raw))); return;
        case Type::u32: bits = static_cast<std::uint32_t>(std::llround(raw)); break;
        case Type::i32: bits = static_cast<std::uint32_t>(static_cast<std::int32_t>(std::llround(raw))); break;
        case Type::f32: {
            const float f = static_cast<float>(raw);
            std::memcpy(&bits, &f, sizeof bits);
            break;
        }
    }
    const auto hi = static_cast<std::uint16_t>(bits >> 16), lo = static_cast<std::uint16_t>(bits & 0xFFFF);
    r[0] = order == WordOrder::high_first ? hi : lo;
    r[1] = order == WordOrder::high_first ? lo : hi;
}

std::vector<ReadBlock> plan_reads(const std::vector<Point>& points) {
    std::vector<std::size_t> order(points.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
        if (points[a].table != points[b].table) return points[a].table < points[b].table;
        return points[a].address < points[b].address;
    });
    std::vector<ReadBlock> blocks;
    for (std::size_t i : order) {
        const Point& p = points[i];
        const int width = is_bits(p.table) ? 1 : register_count(p.type);
        const int limit = is_bits(p.table) ? kMaxReadBits : kMaxReadRegisters;
        if (!blocks.empty()) {
            ReadBlock& b = blocks.back();
            const int end = b.address + b.count;
            const int new_end = std::max(end, p.address + width);
            if (b.table == p.table && p.address <= end + kMaxMergeGap && new_end - b.address <= limit) {
                b.count = new_end - b.address;
                b.points.push_back(i);
                continue;
            }
        }
        blocks.push_back({p.table, p.address, width, {i}});
    }
    return blocks;
}

Point parse_point(const nlohmann::json& j, const std::string& path, std::vector<std::string>& errors) {
    json::ObjectReader r(j, path, errors);
    Point p;
    p.name = r.string("name", false);
    const auto table = r.choice("table", true, "holding", {"coil", "discrete_input", "holding", "input"});
    p.table = table == "coil" ? Table::coil
              : table == "discrete_input" ? Table::discrete_input
              : table == "input" ? Table::input
                                 : Table::holding;
    p.address = static_cast<int>(r.integer_in("address", true, 0, 0, kMaxAddress));
    const auto type = r.choice("type", false, "u16", {"u16", "i16", "u32", "i32", "f32"});
    p.type = type == "i16" ? Type::i16 : type == "u32" ? Type::u32 : type == "i32" ? Type::i32
             : type == "f32" ? Type::f32 : Type::u16;
    p.word_order = r.choice("word_order", false, "high_first", {"high_first", "low_first"}) == "low_first"
                       ? WordOrder::low_first
                       : WordOrder::high_first;
    p.scale = r.number("scale", false, 1.0);
    p.offset = r.number("offset", false, 0.0);
    p.unit = r.string("unit", false);
    r.reject_unknown();
    if (r.valid() && (p.scale == 0.0 || !std::isfinite(p.scale))) r.error(r.path("scale"), "must be a non-zero number");
    if (r.valid() && p.address + register_count(p.type) - 1 > kMaxAddress)
        r.error(r.path("address"), "the point runs past register 65535");
    if (r.valid() && is_bits(p.table) && p.type != Type::u16)
        r.error(r.path("type"), "a coil or discrete input is one bit: leave the type out (u16)");
    return p;
}

}  // namespace tiltbench::drv::modbus
