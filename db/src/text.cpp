#include "tiltbench/db/text.hpp"

#include <unicode/uchar.h>
#include <unicode/unorm2.h>
#include <unicode/ustring.h>

#include <cstdint>
#include <cstdio>
#include <vector>

namespace tiltbench::db {
namespace {

// UTF-8 to UTF-16 for ICU; nothing for invalid UTF-8 (checked before).
std::optional<std::vector<UChar>> utf16(std::string_view v) {
    UErrorCode err = U_ZERO_ERROR;
    int32_t n = 0;
    u_strFromUTF8(nullptr, 0, &n, v.data(), static_cast<int32_t>(v.size()), &err);
    if (err != U_BUFFER_OVERFLOW_ERROR && U_FAILURE(err)) return std::nullopt;
    std::vector<UChar> out(static_cast<std::size_t>(n) + 1);
    err = U_ZERO_ERROR;
    u_strFromUTF8(out.data(), n + 1, &n, v.data(), static_cast<int32_t>(v.size()), &err);
    if (U_FAILURE(err)) return std::nullopt;
    out.resize(static_cast<std::size_t>(n));
    return out;
}

std::string hex(std::uint32_t cp) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "U+%04X", static_cast<unsigned>(cp));
    return buf;
}

// The characters that print as nothing though Unicode does not call them
// format characters (fillers, joiners of graphemes, variation selectors).
bool prints_as_nothing(std::uint32_t cp) {
    return cp == 0x034F || cp == 0x115F || cp == 0x1160 || cp == 0x17B4 || cp == 0x17B5 || (cp >= 0x180B && cp <= 0x180F) ||
           cp == 0x2800 || cp == 0x3164 || (cp >= 0xFE00 && cp <= 0xFE0F) || cp == 0xFFA0 || (cp >= 0xE0100 && cp <= 0xE01EF);
}

// The kind of a character the rule refuses, or nullptr.
const char* refused_kind(std::uint32_t cp, TextKind kind) {
    if (cp == '/' && kind == TextKind::name) return "a '/' (a name is part of its record's address, where '/' separates)";
    switch (u_charType(static_cast<UChar32>(cp))) {
        case U_CONTROL_CHAR: return "a control character";
        case U_FORMAT_CHAR:
            return cp == 0x061C || cp == 0x200E || cp == 0x200F || (cp >= 0x202A && cp <= 0x202E) || (cp >= 0x2066 && cp <= 0x2069)
                       ? "a bidirectional control"
                       : "an invisible format character";
        case U_PRIVATE_USE_CHAR: return "a private-use character";
        case U_LINE_SEPARATOR: case U_PARAGRAPH_SEPARATOR: return "a line separator";
        case U_SPACE_SEPARATOR:
            if (cp != ' ') return "a space other than U+0020";
            break;
        default: break;
    }
    if (u_hasBinaryProperty(static_cast<UChar32>(cp), UCHAR_NONCHARACTER_CODE_POINT)) return "a noncharacter";
    if (prints_as_nothing(cp)) return "a character that prints as nothing";
    return nullptr;
}

}  // namespace

std::optional<std::string> text_problem(std::string_view v, TextKind kind) {
    for (std::size_t i = 0; i < v.size();) {
        const auto c = static_cast<unsigned char>(v[i]);
        const std::size_t len = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
        const auto bad = [&] { return "is not valid UTF-8 (byte " + std::to_string(i) + ")"; };
        if (len == 0 || i + len > v.size()) return bad();
        std::uint32_t cp = len == 1 ? c : len == 2 ? (c & 0x1Fu) : len == 3 ? (c & 0x0Fu) : (c & 0x07u);
        for (std::size_t k = 1; k < len; ++k) {
            const auto cc = static_cast<unsigned char>(v[i + k]);
            if ((cc >> 6) != 0x2) return bad();
            cp = (cp << 6) | (cc & 0x3Fu);
        }
        static constexpr std::uint32_t kLeast[] = {0, 0, 0x80, 0x800, 0x10000};
        if (cp < kLeast[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return bad();
        if (const char* what = refused_kind(cp, kind)) return std::string("contains ") + what + " (" + hex(cp) + ") at byte " + std::to_string(i);
        i += len;
    }
    if (!v.empty() && (v.front() == ' ' || v.back() == ' ')) return std::string("begins or ends with a space");
    const auto u = utf16(v);
    if (!u) return std::string("is not valid UTF-8");
    UErrorCode err = U_ZERO_ERROR;
    const UNormalizer2* nfc = unorm2_getNFCInstance(&err);
    if (U_FAILURE(err)) return std::string("cannot be checked: no Unicode normaliser");
    if (!unorm2_isNormalized(nfc, u->data(), static_cast<int32_t>(u->size()), &err) || U_FAILURE(err))
        return std::string("is not in Unicode NFC (a decomposed form of a name that prints the same)");
    return std::nullopt;
}

std::string normalised_text(std::string_view v) {
    while (!v.empty() && v.front() == ' ') v.remove_prefix(1);
    while (!v.empty() && v.back() == ' ') v.remove_suffix(1);
    const auto u = utf16(v);
    if (!u) return std::string(v);
    UErrorCode err = U_ZERO_ERROR;
    const UNormalizer2* nfc = unorm2_getNFCInstance(&err);
    if (U_FAILURE(err)) return std::string(v);
    std::vector<UChar> out(u->size() * 3 + 4);
    const int32_t n = unorm2_normalize(nfc, u->data(), static_cast<int32_t>(u->size()), out.data(),
                                       static_cast<int32_t>(out.size()), &err);
    if (U_FAILURE(err)) return std::string(v);
    std::string utf8(static_cast<std::size_t>(n) * 3 + 4, '\0');
    int32_t m = 0;
    u_strToUTF8(utf8.data(), static_cast<int32_t>(utf8.size()), &m, out.data(), n, &err);
    if (U_FAILURE(err)) return std::string(v);
    utf8.resize(static_cast<std::size_t>(m));
    return utf8;
}

}  // namespace tiltbench::db
