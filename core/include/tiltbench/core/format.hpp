// printf-style formatting into a std::string: the one way the project builds
// a message from numbers. No fixed buffer to forget to write or to overflow;
// the compiler checks the arguments against the format.
#pragma once

#include <string>

namespace tiltbench {

std::string strformat(const char* format, ...) __attribute__((format(printf, 1, 2)));

// YYYY-MM-DD naming a day of the Gregorian calendar.
bool calendar_date(const std::string& v);

}  // namespace tiltbench
