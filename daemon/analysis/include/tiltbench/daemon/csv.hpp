// Sweep CSV files: `#` comment lines, one header row, comma-separated
// fields, quoted as RFC 4180 where they hold a comma or a quote (a serial
// may). Every error names the source, the line and the problem.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace tiltbench::daemon {

struct CsvTable {
    std::vector<std::string> header;
    std::size_t header_line = 0;
    std::vector<std::size_t> row_lines;  // 1-based line of each row in the file

    std::size_t row_count() const { return row_lines.size(); }
    // The field of a row, unquoted (valid while the table lives).
    std::string_view cell(std::size_t row, std::size_t column) const {
        const std::size_t k = row * header.size() + column;
        const std::size_t from = k == 0 ? 0 : ends_[k - 1];
        return std::string_view(cells_).substr(from, ends_[k] - from);
    }
    void add_row(const std::vector<std::string>& fields, std::size_t line);
    // Index of a column, or -1.
    long column(std::string_view name) const;

private:
    // Every field of every row, one after another, and where each ends: a few
    // bytes a field beyond its text, so a million-row file stays small.
    std::string cells_;
    std::vector<std::uint32_t> ends_;  // parse_csv refuses a text of 4 GiB or more
};

struct CsvParse {
    std::optional<CsvTable> table;
    std::string error;  // "source:line: problem"
};

// A field as RFC 4180 writes it: in double quotes (its quotes doubled) when
// it holds a comma, a quote, a line break or spaces at its ends; else as is.
// Spreadsheet-safe first (spreadsheet_safe): every CSV we write is.
std::string csv_field(std::string_view value);

// OWASP's rule against CSV injection: a value beginning with =, +, -, @, a
// tab or a CR that is not a number gets a leading ' (a spreadsheet shows
// it as text); numbers, "-0.42" too, stay numbers.
std::string spreadsheet_safe(std::string_view value);
// The same for each comma-separated piece of free text (a "# key: value"
// comment line, which a spreadsheet splits at its commas).
std::string spreadsheet_safe_text(std::string_view value);

CsvParse parse_csv(std::string_view text, const std::string& source);

struct NumericColumn {
    std::vector<double> values;
    std::string error;
};

// The finite numbers of one column; text, empty fields, NaN or Inf are errors.
NumericColumn numeric_column(const CsvTable& table, std::size_t column, const std::string& source);

}  // namespace tiltbench::daemon
