#include "tiltbench/daemon/csv.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <set>

namespace tiltbench::daemon {
namespace {

std::string_view trim(std::string_view s) {
    while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
    while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
    return s;
}

// One line's fields, RFC 4180: a field in double quotes may hold commas and
// doubled quotes (""); spaces around a field are dropped. A quote left open
// at the end of the line is an error (fields never span lines here).
std::optional<std::vector<std::string>> split(std::string_view line, std::string& error) {
    std::vector<std::string> out;
    std::size_t i = 0;
    for (;;) {
        while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
        std::string field;
        if (i < line.size() && line[i] == '"') {
            const std::size_t open = i++;
            for (;;) {
                if (i >= line.size()) {
                    error = "the quote opened at character " + std::to_string(open + 1) + " is not closed on its line";
                    return std::nullopt;
                }
                if (line[i] == '"') {
                    if (i + 1 < line.size() && line[i + 1] == '"') {
                        field += '"';
                        i += 2;
                        continue;
                    }
                    ++i;
                    break;
                }
                field += line[i++];
            }
            while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
            if (i < line.size() && line[i] != ',') {
                error = "character " + std::to_string(i + 1) + " follows a quoted field but is not a comma";
                return std::nullopt;
            }
        } else {
            const std::size_t comma = std::min(line.find(',', i), line.size());
            field = std::string(trim(line.substr(i, comma - i)));
            i = comma;
        }
        out.push_back(std::move(field));
        if (i >= line.size()) break;
        ++i;  // the comma
    }
    return out;
}

std::string where(const std::string& source, std::size_t line) { return source + ":" + std::to_string(line) + ": "; }

}  // namespace

namespace {

// A cell a spreadsheet would run as a formula (OWASP's CSV injection rule):
// one that begins with =, +, -, @, a tab or a CR, and is not a number.
bool formula_like(std::string_view v) {
    if (v.empty() || std::string_view("=+-@\t\r").find(v.front()) == std::string_view::npos) return false;
    std::string_view digits = v;
    if (digits.front() == '+' || digits.front() == '-') digits.remove_prefix(1);
    if (digits.empty() || digits.front() == '+' || digits.front() == '-') return true;
    double x = 0.0;
    const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), x);
    return ec != std::errc() || ptr != digits.data() + digits.size();  // a number stays a number
}

}  // namespace

std::string spreadsheet_safe(std::string_view v) {
    return formula_like(v) ? "'" + std::string(v) : std::string(v);
}

std::string spreadsheet_safe_text(std::string_view v) {
    std::string out;
    std::size_t from = 0;
    for (;;) {
        const std::size_t comma = std::min(v.find(',', from), v.size());
        std::string_view piece = v.substr(from, comma - from);
        std::size_t lead = 0;
        while (lead < piece.size() && piece[lead] == ' ') ++lead;
        out += piece.substr(0, lead);
        out += spreadsheet_safe(piece.substr(lead));
        if (comma >= v.size()) break;
        out += ',';
        from = comma + 1;
    }
    return out;
}

std::string csv_field(std::string_view raw) {
    const std::string safe = spreadsheet_safe(raw);
    const std::string_view v = safe;
    const bool plain = v.find_first_of(",\"\r\n") == std::string_view::npos &&
                       (v.empty() || (v.front() != ' ' && v.back() != ' ' && v.front() != '\t' && v.back() != '\t'));
    if (plain) return std::string(v);
    std::string out = "\"";
    for (char c : v) {
        if (c == '"') out += '"';
        out += c;
    }
    return out + "\"";
}

void CsvTable::add_row(const std::vector<std::string>& fields, std::size_t line) {
    for (const auto& f : fields) {
        cells_ += f;
        ends_.push_back(static_cast<std::uint32_t>(cells_.size()));
    }
    row_lines.push_back(line);
}

long CsvTable::column(std::string_view name) const {
    for (std::size_t i = 0; i < header.size(); ++i)
        if (header[i] == name) return static_cast<long>(i);
    return -1;
}

CsvParse parse_csv(std::string_view text, const std::string& source) {
    CsvParse out;
    CsvTable t;
    bool have_header = false;
    std::size_t line_no = 0;
    std::size_t pos = 0;
    if (text.size() >= std::size_t{1} << 32) {
        out.error = source + ": " + std::to_string(text.size()) + " bytes: larger than the 4 GiB a sweep file may be";
        return out;
    }
    if (text.find('\0') != std::string_view::npos) {
        out.error = source + ": not a text file (contains NUL bytes)";
        return out;
    }
    while (pos <= text.size()) {
        const std::size_t nl = text.find('\n', pos);
        std::string_view line = text.substr(pos, nl == std::string_view::npos ? std::string_view::npos : nl - pos);
        pos = nl == std::string_view::npos ? text.size() + 1 : nl + 1;
        ++line_no;
        const std::string_view body = trim(line);
        if (body.empty() || body.front() == '#') continue;
        std::string problem;
        auto split_fields = split(body, problem);
        if (!split_fields) {
            out.error = where(source, line_no) + problem;
            return out;
        }
        auto& fields = *split_fields;
        if (!have_header) {
            std::set<std::string> seen;
            for (std::size_t i = 0; i < fields.size(); ++i) {
                if (fields[i].empty()) {
                    out.error = where(source, line_no) + "header field " + std::to_string(i + 1) + " is empty";
                    return out;
                }
                if (!seen.insert(fields[i]).second) {
                    out.error = where(source, line_no) + "column '" + fields[i] + "' appears twice in the header";
                    return out;
                }
            }
            t.header = std::move(fields);
            t.header_line = line_no;
            have_header = true;
            continue;
        }
        if (fields.size() != t.header.size()) {
            out.error = where(source, line_no) + "ragged row: " + std::to_string(fields.size()) +
                        " field(s), the header has " + std::to_string(t.header.size());
            return out;
        }
        t.add_row(fields, line_no);
    }
    if (!have_header) {
        out.error = source + ": no header row (the file is empty or only comments)";
        return out;
    }
    out.table = std::move(t);
    return out;
}

NumericColumn numeric_column(const CsvTable& t, std::size_t col, const std::string& source) {
    NumericColumn out;
    out.values.reserve(t.row_count());
    for (std::size_t r = 0; r < t.row_count(); ++r) {
        const std::string_view f = t.cell(r, col);
        double v = 0.0;
        const char* b = f.data();
        const char* e = f.data() + f.size();
        if (!f.empty() && *b == '+') ++b;  // from_chars takes no leading '+'
        const auto [ptr, ec] = std::from_chars(b, e, v);
        std::string problem;
        if (f.empty()) problem = "is empty";
        else if (ec != std::errc() || ptr != e) problem = "'" + std::string(f) + "' is not a number";
        else if (!std::isfinite(v)) problem = "'" + std::string(f) + "' is not a finite number";
        if (!problem.empty()) {
            out.error = where(source, t.row_lines[r]) + "column " + t.header[col] + ": " + problem;
            out.values.clear();
            return out;
        }
        out.values.push_back(v);
    }
    return out;
}

}  // namespace tiltbench::daemon
