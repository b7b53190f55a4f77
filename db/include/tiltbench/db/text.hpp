// One text rule for every name and note the records keep (issue 29): what a
// person types becomes one name that prints as itself, or a refusal that says
// which character at which byte and why.
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace tiltbench::db {

enum class TextKind {
    name,  // serial, lot, part number, station, fixture, channel: also in a record's address, so no '/'
    text,  // operator, notes, a calibration override, an instrument's model: '/' is fine
};

// What is wrong with `value` under the rule, or nothing. The rule: valid
// UTF-8, in Unicode NFC, no leading or trailing space (so never only
// spaces), and none of: controls (Cc: tab, newline, ESC, NUL...), format
// characters (Cf: soft hyphen, zero-width and bidirectional controls, tags),
// private-use characters and noncharacters, line and paragraph separators,
// spaces other than U+0020, and the characters that print as nothing
// (U+034F, U+115F, U+1160, U+17B4, U+17B5, U+180B..U+180F, U+2800, U+3164,
// U+FE00..U+FE0F, U+FFA0, U+E0100..U+E01EF); for a name, no '/'.
std::optional<std::string> text_problem(std::string_view value, TextKind kind);

// What a caller stores for what a person typed: trimmed of spaces at its ends
// and composed to NFC (so "MA6 " and a decomposed "É" are the names they look
// like). Invalid UTF-8 is returned as it is, for text_problem to refuse.
std::string normalised_text(std::string_view value);

}  // namespace tiltbench::db
