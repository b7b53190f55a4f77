#include "checks.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "tiltbench/drivers/error.hpp"
#include "tiltbench/core/json_reader.hpp"

namespace tiltbench::drv::modbus {

using nlohmann::json;

std::string hex(long long value, int digits) {
    char buf[24];
    std::snprintf(buf, sizeof buf, "0x%0*llX", digits, value);
    return buf;
}

namespace {

// A point block without the keys that are not the point's own.
json point_part(const json& j, std::initializer_list<const char*> drop) {
    json p = j.is_object() ? j : json::object();
    for (const char* k : drop) p.erase(k);
    return p;
}

std::string with_meaning(const Check& c, long long v) {
    const auto it = c.meanings.find(v);
    return std::to_string(v) + (it == c.meanings.end() ? std::string() : " (" + it->second + ")");
}

}  // namespace

std::vector<Check> parse_checks(const json* arr, const std::string& path, std::vector<std::string>& errors) {
    std::vector<Check> out;
    for (std::size_t i = 0; arr && i < arr->size(); ++i) {
        const std::string at = path + "[" + std::to_string(i) + "]";
        const json& j = (*arr)[i];
        tiltbench::json::ObjectReader r(j, at, errors);
        Check c;
        c.name = r.string("name", true);
        c.expect = r.integer_in("expect", true, 0, -2147483648LL, 4294967295LL);
        c.hint = r.string("hint", false);
        c.channel = r.string("channel", false);
        c.configurable = r.boolean("configurable", false);
        if (const json* v = r.object("values", false))
            for (auto it = v->begin(); it != v->end(); ++it) {
                long long key = 0;
                try {
                    std::size_t used = 0;
                    key = std::stoll(it.key(), &used, 0);
                    if (used != it.key().size()) throw std::invalid_argument("trailing");
                } catch (const std::exception&) {
                    r.error(r.path("values") + "." + it.key(), "a key must be a register value (a number)");
                    continue;
                }
                if (!it.value().is_string()) r.error(r.path("values") + "." + it.key(), "must be a string");
                else c.meanings[key] = it.value().get<std::string>();
            }
        for (const char* k : {"table", "address", "type", "word_order"}) r.known(k);
        r.reject_unknown();
        c.reg = parse_point(point_part(j, {"name", "expect", "hint", "channel", "configurable", "values"}), at, errors);
        c.reg.name = c.name;
        if (c.configurable && c.reg.table != Table::holding)
            r.error(r.path("configurable"), "only a holding register can be written");
        out.push_back(std::move(c));
    }
    return out;
}

std::vector<Write> parse_writes(const json* arr, const std::string& path, std::vector<std::string>& errors) {
    std::vector<Write> out;
    for (std::size_t i = 0; arr && i < arr->size(); ++i) {
        tiltbench::json::ObjectReader r((*arr)[i], path + "[" + std::to_string(i) + "]", errors);
        Write w;
        w.address = static_cast<int>(r.integer_in("address", true, 0, 0, 65535));
        w.value = static_cast<std::uint16_t>(r.integer_in("value", true, 0, 0, 65535));
        r.reject_unknown();
        out.push_back(w);
    }
    if (arr && arr->empty()) errors.push_back(path + ": must list at least one write (or leave it out)");
    return out;
}

std::vector<RangeCode> parse_range_codes(const json* arr, const std::string& path, std::vector<std::string>& errors) {
    std::vector<RangeCode> out;
    for (std::size_t i = 0; arr && i < arr->size(); ++i) {
        tiltbench::json::ObjectReader r((*arr)[i], path + "[" + std::to_string(i) + "]", errors);
        RangeCode c;
        c.code = r.integer_in("code", true, 0, 0, 65535);
        c.name = r.string("name", true);
        c.unit = r.choice("unit", true, "V", {"V", "mV", "mA"});
        c.min = r.number("min", true);
        c.max = r.number("max", true);
        r.reject_unknown();
        if (!(c.max > c.min)) r.error(r.path("max"), "must be above min");
        out.push_back(c);
    }
    return out;
}

std::vector<CheckResult> run_checks(Link& link, const std::string& who, int unit, const std::vector<Check>& checks,
                                    const std::vector<std::string>& channels, bool configure, const Io& io) {
    std::vector<const Check*> used;
    std::vector<Point> points;
    for (const auto& c : checks) {
        if (!c.channel.empty() && std::find(channels.begin(), channels.end(), c.channel) == channels.end()) continue;
        used.push_back(&c);
        points.push_back(c.reg);
    }
    const auto read_all = [&] {
        std::vector<long long> v(points.size());
        for (const auto& b : plan_reads(points)) {
            const auto regs = link.read(who, unit, b.table, b.address, b.count, io);
            for (std::size_t i : b.points)
                v[i] = std::llround(decode_raw(points[i].type, points[i].word_order,
                                               &regs[static_cast<std::size_t>(points[i].address - b.address)]));
        }
        return v;
    };
    const auto values = read_all();
    std::vector<CheckResult> out;
    bool wrote = false;
    for (std::size_t i = 0; i < used.size(); ++i) {
        const Check& c = *used[i];
        CheckResult r{c.name, values[i] == c.expect, false, with_meaning(c, values[i])};
        if (!r.ok && configure && c.configurable) {
            link.write_register(who, unit, c.reg.address, static_cast<std::uint16_t>(c.expect), io);
            wrote = r.configured = true;
        }
        out.push_back(std::move(r));
    }
    if (wrote) {  // read back what was written
        const auto again = read_all();
        for (std::size_t i = 0; i < used.size(); ++i) {
            if (!out[i].configured) continue;
            out[i].ok = again[i] == used[i]->expect;
            out[i].detail = "was " + out[i].detail + "; written " + with_meaning(*used[i], used[i]->expect) +
                            (out[i].ok ? ", read back" : ", but reads back " + with_meaning(*used[i], again[i]));
        }
    }
    for (std::size_t i = 0; i < used.size(); ++i) {
        if (out[i].ok || out[i].configured) continue;
        const Check& c = *used[i];
        out[i].detail += ", not " + with_meaning(c, c.expect) + " (" + to_string(c.reg.table) + " " + hex(c.reg.address) +
                         ")" + (c.hint.empty() ? "" : ": " + c.hint) +
                         (c.configurable ? std::string(", or set \"configure\": true in the station config") : "");
    }
    return out;
}

void run_writes(Link& link, const std::string& who, int unit, const std::vector<Write>& writes, const Io& io) {
    for (const auto& w : writes) link.write_register(who, unit, w.address, w.value, io);
}

void require(const std::string& who, const std::vector<CheckResult>& results) {
    std::string failed;
    int n = 0;
    for (const auto& r : results)
        if (!r.ok) {
            failed += (n++ ? "; " : "") + r.name + ": " + r.detail;
        }
    if (n == 0) return;
    throw DriverError(ErrorKind::configuration, who,
                      std::to_string(n) + " of " + std::to_string(results.size()) + " check" +
                          (results.size() == 1 ? "" : "s") + " failed: " + failed);
}

}  // namespace tiltbench::drv::modbus
