// JSON text written straight into one string, for the answers that are large
// and asked for often (a device's history): no tree is built to be
// serialised again. Values are written as nlohmann::json's dump writes them: numbers in the shortest form that reads back exactly (integral
// doubles as "1.0"), NaN and infinities as null, strings escaped, bytes that
// are not UTF-8 replaced by U+FFFD; keys in the order they are written.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace tiltbench::daemon {

class JsonWriter {
public:
    explicit JsonWriter(std::size_t reserve = 4096) { out_.reserve(reserve); }
    JsonWriter& begin_object();
    JsonWriter& end_object();
    JsonWriter& begin_array();
    JsonWriter& end_array();
    JsonWriter& key(std::string_view k);
    JsonWriter& value(std::string_view s);
    JsonWriter& value(const char* s) { return value(std::string_view(s)); }
    JsonWriter& value(const std::string& s) { return value(std::string_view(s)); }
    JsonWriter& value(double v);
    JsonWriter& value(std::int64_t v);
    JsonWriter& value(int v) { return value(static_cast<std::int64_t>(v)); }
    JsonWriter& value(bool v);
    JsonWriter& value(const std::optional<double>& v) { return v ? value(*v) : null(); }
    JsonWriter& value(const std::optional<std::string>& v) { return v ? value(*v) : null(); }
    JsonWriter& value(const std::optional<bool>& v) { return v ? value(*v) : null(); }
    JsonWriter& value(const std::optional<std::int64_t>& v) { return v ? value(*v) : null(); }
    JsonWriter& null();
    // A value already written as JSON text (by this writer or nlohmann's dump), as it is.
    JsonWriter& raw(std::string_view json_text) {
        separate();
        out_ += json_text;
        return *this;
    }
    // key(k).value(v)
    template <class T>
    JsonWriter& field(std::string_view k, const T& v) {
        return key(k).value(v);
    }
    std::string take() { return std::move(out_); }

private:
    void separate();
    std::string out_;
    std::vector<char> first_;  // per open container: nothing written in it yet
    bool after_key_ = false;
};

}  // namespace tiltbench::daemon
